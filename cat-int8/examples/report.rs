//! Prints the flash and RAM footprint of the paper and micro configurations,
//! then quantizes a seeded random micro model and times its int8 inference.
//!
//! `cargo run --release -p cat-int8 --example report`

use cat_int8::bench::smooth_frame;
use cat_int8::float::FloatModel;
use cat_int8::plan::MemoryReport;
use cat_int8::quant::{quantize, QuantOptions};
use cat_int8::{run, Model, UNetConfig};
use std::time::Instant;

fn main() {
    for (name, config) in [
        ("paper", UNetConfig::paper()),
        ("micro", UNetConfig::micro()),
    ] {
        match MemoryReport::new(&config) {
            Ok(r) => println!("{name}: {r}"),
            Err(e) => println!("{name}: {e}"),
        }
    }
    let config = UNetConfig::micro();
    let float = FloatModel::random(config, 1).expect("valid configuration");
    let calib: Vec<Vec<f32>> = (0..8).map(|s| smooth_frame(&config, s)).collect();
    let t = Instant::now();
    let q = quantize(&float, &calib, &QuantOptions::default()).expect("quantization");
    println!("quantized micro in {:.2?}\n{}", t.elapsed(), q.report);
    let model = Model::parse(&q.blob).expect("valid blob");
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut output = vec![0u8; config.output_len()];
    let test = smooth_frame(&config, 1000);
    let input: Vec<u8> = test.iter().map(|&v| (v * 255.0).round() as u8).collect();
    let runs = 20;
    let t = Instant::now();
    let mut stats = Default::default();
    for _ in 0..runs {
        stats = run(&model, &input, &mut output, &mut arena).expect("buffers sized by the model");
    }
    let per_run = t.elapsed() / runs;
    let reference = float.forward(&test).expect("input length");
    let mse = output
        .iter()
        .zip(&reference)
        .map(|(&a, &b)| (a as f64 / 255.0 - b as f64).powi(2))
        .sum::<f64>()
        / output.len() as f64;
    println!(
        "micro int8 inference: {per_run:.2?} per frame ({:.0} M MAC/s), {} MACs, {} saturated; \
         PSNR vs float {:.1} dB",
        stats.macs as f64 / per_run.as_secs_f64() / 1e6,
        stats.macs,
        stats.saturated,
        10.0 * (1.0 / mse).log10()
    );
}
