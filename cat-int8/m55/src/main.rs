//! cat-int8's kernels on a Cortex-M55 (QEMU `mps3-an547`, `-icount shift=0`).
//!
//! The Helium backend's inline assembly only runs on an Armv8.1-M core with
//! MVE, so this program checks it there: its register block against the
//! portable definition, random layers and the shipped micro model through
//! every backend, compared byte for byte (and saturation count for
//! saturation count) with the reference, then the per-layer instruction
//! counts of one inference of the micro model per backend.
//! `tests/tests/cortex_m55.rs` runs it in QEMU and reads the lines below;
//! the checks and the output are the Cortex-M7 program's (`cat-int8/m7`,
//! whose `harness.rs` and `layers.rs` this program compiles as its own).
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

#[path = "../../m7/src/harness.rs"]
mod harness;
mod instructions;
#[path = "../../m7/src/layers.rs"]
mod layers;

use cat_int8::kernels::{dsp::Dsp, fast::Fast, generic::Reference, mve::Mve};
use cortex_m_rt::entry;

/// The micro CAT's bytes.
const BLOB: &[u8] = include_bytes!("../../../models/micro/model.cat8");

/// The shipped micro CAT, in the SRAM section `.blobs` (`memory.x`: the
/// image's code fills the ITCM).
#[link_section = ".blobs"]
static MODEL: [u8; BLOB.len()] = *include_bytes!("../../../models/micro/model.cat8");

#[entry]
fn main() -> ! {
    harness::run(
        instructions::check(),
        &[("fast", &Fast), ("dsp", &Dsp), ("mve", &Mve)],
        &[
            ("reference", &Reference),
            ("fast", &Fast),
            ("dsp", &Dsp),
            ("mve", &Mve),
        ],
        &MODEL,
    )
}
