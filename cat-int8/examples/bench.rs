//! Benchmark on one core: every int8 backend and the float reference on the
//! micro network, median time per inference, MACs and MAC/s, and the machine's
//! peak for comparison.
//!
//! `cargo run --release -p cat-int8 --example bench [-- RUNS]`
//! (add `--features tract` for the `tract-linalg` backend).
//!
//! The model is a seeded random micro model quantized on smooth random
//! frames; the timing does not depend on the weights' values. Each backend's
//! output is checked byte for byte against the reference.

use cat_int8::bench::{clock_estimate, int8_peaks, median, smooth_frame as frame, stage_times};
use cat_int8::float::FloatModel;
use cat_int8::kernels::fast::{Baseline, Fast, InstructionSet, Limited};
use cat_int8::kernels::prepared::Prepared;
use cat_int8::kernels::{dsp::Dsp, generic::Reference, Kernels};
use cat_int8::quant::{quantize, QuantOptions};
use cat_int8::{run_with, Model, UNetConfig};
use std::hint::black_box;
use std::time::Duration;

fn backends() -> Vec<(&'static str, Box<dyn Kernels>)> {
    #[allow(unused_mut)]
    let mut list: Vec<(&'static str, Box<dyn Kernels>)> = vec![
        ("reference", Box::new(Reference)),
        ("fast", Box::new(Fast)),
        ("fast avx2", Box::new(Limited(InstructionSet::Avx2))),
        ("fast baseline", Box::new(Baseline)),
        ("dsp (emulated)", Box::new(Dsp)),
    ];
    #[cfg(feature = "tract")]
    list.push((
        "tract",
        Box::new(cat_int8::kernels::tract::Tract::new().expect("an int8 kernel")),
    ));
    list
}

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("RUNS must be a number"))
        .unwrap_or(21)
        .max(1);
    let config = UNetConfig::micro();
    let float = FloatModel::random(config, 1).expect("valid configuration");
    let calib: Vec<Vec<f32>> = (0..4).map(|s| frame(&config, s)).collect();
    let q = quantize(&float, &calib, &QuantOptions::default()).expect("quantization");
    let model = Model::parse(&q.blob).expect("valid blob");
    let test = frame(&config, 1000);
    let input: Vec<u8> = test.iter().map(|&v| (v * 255.0).round() as u8).collect();
    let mut arena = vec![0u8; model.arena_bytes()];
    let macs = config.macs().expect("valid configuration");
    println!(
        "micro network {}x{}, {} levels: {:.2} M MACs per frame; median of {runs} runs, one core",
        config.width,
        config.height,
        config.levels,
        macs as f64 / 1e6
    );

    let float_time = median(runs, || {
        black_box(float.forward(black_box(&test)).expect("input length"));
    });
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let rate = |d: Duration| macs as f64 / d.as_secs_f64();
    println!(
        "{:<16} {:>9.3} ms  {:>7.2} G MAC/s",
        "float reference",
        ms(float_time),
        rate(float_time) / 1e9
    );

    let mut expected = vec![0u8; config.output_len()];
    run_with(&Reference, &model, &input, &mut expected, &mut arena).expect("buffers");
    #[cfg(feature = "tract")]
    println!(
        "tract-linalg kernel for a 32 x 1024 x 48 int8 product: {}",
        cat_int8::kernels::tract::Tract::kernel_name(32, 1024, 48).unwrap_or_default()
    );
    let mut fast_time = None;
    let mut best = (0.0, "");
    for (name, k) in backends() {
        let mut out = vec![0u8; config.output_len()];
        let t = median(runs, || {
            run_with(k.as_ref(), &model, &input, &mut out, &mut arena).expect("buffers");
        });
        let same = if out == expected {
            "bit-identical"
        } else {
            "DIFFERS from the reference"
        };
        println!(
            "{name:<16} {:>9.3} ms  {:>7.2} G MAC/s  {:>5.1}x float  {same}",
            ms(t),
            rate(t) / 1e9,
            float_time.as_secs_f64() / t.as_secs_f64()
        );
        if name == "fast" {
            fast_time = Some(t);
        }
        if rate(t) > best.0 {
            best = (rate(t), name);
        }
    }
    let mut storage = vec![0u8; Prepared::bytes(&model)];
    let prepared = Prepared::new(&model, &mut storage).expect("storage of Prepared::bytes");
    let mut out = vec![0u8; config.output_len()];
    let t = median(runs, || {
        run_with(&prepared, &model, &input, &mut out, &mut arena).expect("buffers");
    });
    println!(
        "{:<16} {:>9.3} ms  {:>7.2} G MAC/s  {:>5.1}x float  {}",
        "fast prepared",
        ms(t),
        rate(t) / 1e9,
        float_time.as_secs_f64() / t.as_secs_f64(),
        if out == expected {
            "bit-identical"
        } else {
            "DIFFERS from the reference"
        }
    );
    let times =
        stage_times(&prepared, &model, &input, &mut out, &mut arena, runs).expect("buffers");
    println!("fast prepared by stage (fastest of {runs} runs):");
    for (s, t) in times.iter().enumerate() {
        let sh = &t.shape;
        println!(
            "  {s:>2} {sh}: norm {:>7.1} us, conv {:>7.1} us, {:>6.2} G MAC/s",
            t.norm.as_secs_f64() * 1e6,
            t.conv.as_secs_f64() * 1e6,
            sh.macs() as f64 / t.conv.as_secs_f64() / 1e9
        );
    }
    let sum: Duration = times.iter().map(|t| t.norm + t.conv).sum();
    println!("  sum {:.1} us", sum.as_secs_f64() * 1e6);
    if let Some(t) = fast_time {
        println!(
            "int8 fast ({} build) vs float reference: {:.2}x faster",
            Fast::instruction_set(),
            float_time.as_secs_f64() / t.as_secs_f64()
        );
    }

    let hz = clock_estimate();
    println!(
        "clock estimate {:.2} GHz (dependent 64-bit multiply chain, assumed 4 cycles per step)",
        hz / 1e9
    );
    for p in int8_peaks() {
        let peak = p.per_cycle * hz;
        println!(
            "peak {}/cycle: {:.1} G MAC/s; {} reaches {:.1}%",
            p.what,
            peak / 1e9,
            best.1,
            100.0 * best.0 / peak
        );
    }
}
