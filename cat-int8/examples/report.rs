//! Prints the flash and RAM footprint of the paper and micro configurations,
//! then quantizes a seeded random micro model and times its int8 inference.
//!
//! `cargo run --release -p cat-int8 --example report`

use cat_int8::float::FloatModel;
use cat_int8::plan::MemoryReport;
use cat_int8::quant::{quantize, QuantOptions};
use cat_int8::rng::SplitMix64;
use cat_int8::{run, Model, UNetConfig};
use std::time::Instant;

/// A smooth random gray frame in [0, 1] (a bilinear 16-pixel random grid).
fn frame(config: &UNetConfig, seed: u64) -> Vec<f32> {
    let (h, w) = (config.height as usize, config.width as usize);
    let (gh, gw) = (h / 16 + 2, w / 16 + 2);
    let mut rng = SplitMix64::new(seed);
    let grid: Vec<f64> = (0..gh * gw).map(|_| rng.uniform()).collect();
    let mut out = Vec::with_capacity(config.input_len());
    for _ in 0..config.in_channels {
        for y in 0..h {
            for x in 0..w {
                let (fy, fx) = (y as f64 / 16.0, x as f64 / 16.0);
                let (y0, x0) = (fy as usize, fx as usize);
                let (ty, tx) = (fy - y0 as f64, fx - x0 as f64);
                let v = grid[y0 * gw + x0] * (1.0 - ty) * (1.0 - tx)
                    + grid[y0 * gw + x0 + 1] * (1.0 - ty) * tx
                    + grid[(y0 + 1) * gw + x0] * ty * (1.0 - tx)
                    + grid[(y0 + 1) * gw + x0 + 1] * ty * tx;
                out.push(((v * 255.0).round() / 255.0) as f32);
            }
        }
    }
    out
}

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
    let calib: Vec<Vec<f32>> = (0..8).map(|s| frame(&config, s)).collect();
    let t = Instant::now();
    let q = quantize(&float, &calib, &QuantOptions::default()).expect("quantization");
    println!("quantized micro in {:.2?}\n{}", t.elapsed(), q.report);
    let model = Model::parse(&q.blob).expect("valid blob");
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut output = vec![0u8; config.output_len()];
    let test = frame(&config, 1000);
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
