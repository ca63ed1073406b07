//! cat-int8's kernels on a Cortex-M7: builds `cat-int8/m7` and runs it in QEMU
//! (`mps2-an500`, `-icount shift=0`). On the target it checks the DSP backend's inline
//! assembly against the instructions' portable definitions, every optimised backend against
//! the reference on random layers and on the shipped micro model (bytes and saturation
//! counts), and counts the instructions of each layer of one micro inference per backend
//! and the stack it used; this test requires every check to pass and prints the instruction
//! counts by layer type (`tests::cortex_m`).
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target, like `firmware.rs`.

use tests::cortex_m::{build_and_run, report};
use tests::qemu::available;

#[test]
fn dsp_kernels_on_cortex_m7_match_the_reference() {
    if !available() {
        return;
    }
    let out = build_and_run(
        "m7",
        "thumbv7em-none-eabihf",
        &["-machine", "mps2-an500", "-cpu", "cortex-m7"],
    );
    let totals = report(
        &out,
        "Cortex-M7",
        &["fast", "dsp"],
        &["reference", "fast", "dsp"],
    );
    let ((dsp, macs), (reference, _)) = (totals["dsp"], totals["reference"]);
    println!(
        "dsp: {:.2} M instructions per frame ({:.2} per MAC), {:.1}x fewer than reference, \
         {:.1} CAT frames/s at 480 MHz and 1 instruction/cycle",
        dsp / 1e6,
        dsp / macs,
        reference / dsp,
        480e6 / dsp
    );
}
