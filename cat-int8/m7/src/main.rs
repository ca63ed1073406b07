//! cat-int8's kernels on a Cortex-M7 (QEMU `mps2-an500`, `-icount shift=0`).
//!
//! The DSP backend's inline assembly only runs on the microcontroller, so this
//! program checks it there: each instruction and block loop against its
//! portable definition, random layers and the shipped micro model through
//! every backend, compared byte for byte (and saturation count for saturation
//! count) with the reference, then the per-layer instruction counts of one
//! inference of the micro model per backend. `tests/tests/cortex_m7.rs` runs
//! it in QEMU and reads the lines below.
//!
//! Output lines (semihosting stdout):
//! * `calibrate <instructions> instructions <ticks> ticks`;
//! * `instructions <comparisons> ok` (or `mismatch ...` and a failure exit);
//! * `conformance <backend> <layers> layers ok` (or `mismatch ...` and a failure exit);
//! * `model <backend> <crc32 hex> ok` (the micro model on a test frame);
//! * `stage <backend> <s> <kind> ... macs <n> norm <instructions> conv <instructions>`;
//! * `total <backend> <instructions> instructions <macs> macs`;
//! * `stack <backend> <bytes>`: the most stack the inference used (to within 256 bytes);
//! * `done`.
#![no_std]
#![no_main]

mod harness;
mod instructions;
mod layers;

use cat_int8::kernels::{dsp::Dsp, fast::Fast, generic::Reference};
use cortex_m_rt::entry;

/// The shipped micro CAT.
static MODEL: &[u8] = include_bytes!("../../../models/micro/model.cat8");

#[entry]
fn main() -> ! {
    harness::run(
        instructions::check(),
        &[("fast", &Fast), ("dsp", &Dsp)],
        &[("reference", &Reference), ("fast", &Fast), ("dsp", &Dsp)],
        MODEL,
    )
}
