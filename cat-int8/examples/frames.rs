//! Runs a backend on an int8 model blob a given number of times (for instruction counts
//! under QEMU, where wall time means nothing: `scripts/insn-count/aarch64.sh` runs it
//! under `qemu-aarch64` with the counting plugin for two counts and takes the difference).
//!
//! `frames BLOB BACKEND N`: BACKEND is `reference`, `fast`, `baseline`, `dsp` or `mve`
//! (the last two their portable definitions off their cores). Prints the output's CRC-32.

use cat_int8::bench::smooth_frame;
use cat_int8::float::output_to_u8;
use cat_int8::kernels::fast::{Baseline, Fast};
use cat_int8::kernels::{dsp::Dsp, generic::Reference, mve::Mve, Kernels};
use cat_int8::{run_with, Model};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, blob, backend, n] = &args[..] else {
        eprintln!("usage: frames BLOB reference|fast|baseline|dsp|mve N");
        std::process::exit(2);
    };
    let bytes = std::fs::read(blob).unwrap_or_else(|e| panic!("{blob}: {e}"));
    let model = Model::parse(&bytes).unwrap_or_else(|e| panic!("{blob}: {e}"));
    let kernels: &dyn Kernels = match backend.as_str() {
        "reference" => &Reference,
        "fast" => &Fast,
        "baseline" => &Baseline,
        "dsp" => &Dsp,
        "mve" => &Mve,
        other => panic!("unknown backend {other}"),
    };
    let n: usize = n.parse().expect("N is a number");
    let config = model.config();
    let input = output_to_u8(&smooth_frame(&config, 1));
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut output = vec![0u8; config.output_len()];
    for _ in 0..n {
        run_with(kernels, &model, &input, &mut output, &mut arena).expect("buffers are sized");
    }
    println!("{backend} {n} {:08x}", cat_int8::crc32(&output));
}
