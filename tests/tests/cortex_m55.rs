//! cat-int8's kernels on a Cortex-M55: builds `cat-int8/m55` and runs it in QEMU
//! (`mps3-an547`, `-icount shift=0`). On the target it checks the Helium backend's inline
//! assembly against its portable definitions, every optimised backend against the
//! reference on random layers and on the shipped micro model (bytes and saturation
//! counts), and counts the instructions of each layer of one micro inference per backend
//! and the stack it used; this test requires every check to pass and prints the
//! instruction counts by layer type (`tests::cortex_m`).
//!
//! Needs `qemu-system-arm` (with the `mps3-an547` machine, QEMU 7 or later) and the
//! `thumbv8m.main-none-eabihf` target (`scripts/test-all.sh` installs both).

use tests::cortex_m::{build_and_run, report};
use tests::qemu::available;

#[test]
fn helium_kernels_on_cortex_m55_match_the_reference() {
    if !available() {
        return;
    }
    let out = build_and_run(
        "m55",
        "thumbv8m.main-none-eabihf",
        &["-machine", "mps3-an547"],
    );
    let totals = report(
        &out,
        "Cortex-M55",
        &["fast", "dsp", "mve"],
        &["reference", "fast", "dsp", "mve"],
    );
    let ((mve, macs), (reference, _)) = (totals["mve"], totals["reference"]);
    println!(
        "mve: {:.2} M instructions per frame ({:.2} per MAC, {:.2} MACs per instruction), \
         {:.1}x fewer than reference",
        mve / 1e6,
        mve / macs,
        macs / mve,
        reference / mve
    );
}
