//! Timing helpers shared by the benchmarks (host only): the median of timed
//! runs, a core clock estimate, the peak multiply-accumulate rates the clock
//! implies, the share of one core a piece of work used, and a smooth test
//! frame.
//!
//! Used by `cargo run --release -p cat-int8 --example bench` and by
//! `host-sim study speed`, so that both report the same quantities the same
//! way.

use crate::rng::SplitMix64;
use crate::UNetConfig;
use std::hint::black_box;
use std::time::{Duration, Instant};
use std::vec::Vec;

/// Median of `runs` timings of `f` (at least one), after one warm-up call.
pub fn median(runs: usize, mut f: impl FnMut()) -> Duration {
    f();
    let runs = runs.max(1);
    let mut times: Vec<Duration> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    times.sort();
    times[runs / 2]
}

/// Core clock estimate in Hz: a chain of dependent `x = x * x | 1` on `u64`,
/// which no compiler can shorten, costs 4 cycles per step (3-cycle 64-bit
/// multiply plus 1-cycle OR) on every x86-64 core of the last decade and on
/// Arm Neoverse and Cortex-A7x. Takes about 0.3 s.
pub fn clock_estimate() -> f64 {
    let steps = black_box(200_000_000u64);
    let t = Instant::now();
    let mut x = black_box(3u64);
    for _ in 0..steps {
        x = x.wrapping_mul(x) | 1;
    }
    black_box(x);
    steps as f64 * 4.0 / t.elapsed().as_secs_f64()
}

/// The clock `/proc/cpuinfo` reports for the first core (`cpu MHz`), in Hz,
/// where there is one (Linux x86).
pub fn cpuinfo_clock() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("cpu MHz"))?;
    let mhz: f64 = line.split(':').nth(1)?.trim().parse().ok()?;
    Some(mhz * 1e6)
}

/// One peak rate assumption: what it is and the multiply-accumulates per
/// cycle and core it allows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peak {
    /// The instructions assumed.
    pub what: &'static str,
    /// Multiply-accumulates per cycle and core at full throughput.
    pub per_cycle: f64,
}

/// The int8 peaks of this machine: two vector multiply-add units issuing
/// every cycle, each doing `lanes` 16-bit products summed in pairs
/// (`pmaddwd` / `vpmaddwd` / NEON `smlal`, what the int8 kernels' `i16`
/// products map to), and where the CPU has it, AVX-512 VNNI's `vpdpbusd`
/// (64 int8 products per instruction, one instruction a cycle assumed).
pub fn int8_peaks() -> Vec<Peak> {
    #[allow(unused_mut)]
    let mut peaks = std::vec![Peak {
        what: "128-bit SIMD (SSE2 / NEON), 2 x 8 i16 MAC",
        per_cycle: 16.0,
    }];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            peaks.push(Peak {
                what: "AVX2, 2 x 16 i16 MAC (vpmaddwd)",
                per_cycle: 32.0,
            });
        }
        if std::arch::is_x86_feature_detected!("avx512vnni") {
            peaks.push(Peak {
                what: "AVX-512 VNNI, 1 x 64 int8 MAC (vpdpbusd)",
                per_cycle: 64.0,
            });
        }
    }
    peaks
}

/// The f32 peak of this machine: two fused multiply-add units of 8 lanes
/// (AVX2 + FMA) where the CPU has them, else of 4 lanes (SSE2 / NEON).
pub fn f32_peak() -> Peak {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Peak {
                what: "AVX2 FMA, 2 x 8 f32 MAC",
                per_cycle: 16.0,
            };
        }
    }
    Peak {
        what: "128-bit SIMD, 2 x 4 f32 MAC",
        per_cycle: 8.0,
    }
}

/// CPU time (user + system) this process has used, from `/proc/self/stat`
/// (Linux; `None` elsewhere). Its resolution is the kernel's clock tick,
/// usually 10 ms.
pub fn process_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split(' ').collect();
    // utime and stime are fields 14 and 15 of the whole line, 12 and 13 here.
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    // USER_HZ is 100 on every Linux architecture's user ABI.
    Some(Duration::from_millis(ticks * 10))
}

/// Runs `f` and returns its result and the cores it kept busy on average:
/// process CPU time over wall time (`None` where the CPU time is unknown).
/// About 1 for single-threaded work; measure over at least a second for a
/// tick-resolution figure.
pub fn cores_used<T>(f: impl FnOnce() -> T) -> (T, Option<f64>) {
    let (cpu0, t) = (process_cpu_time(), Instant::now());
    let out = f();
    let wall = t.elapsed().as_secs_f64();
    let cores = match (cpu0, process_cpu_time()) {
        (Some(a), Some(b)) if wall > 0.0 => Some((b - a).as_secs_f64() / wall),
        _ => None,
    };
    (out, cores)
}

/// A smooth random frame of `config`'s input in [0, 1] on the u8 grid:
/// a bilinearly interpolated random grid of 16-pixel cells, seeded.
pub fn smooth_frame(config: &UNetConfig, seed: u64) -> Vec<f32> {
    let (h, w) = (config.height as usize, config.width as usize);
    let (gh, gw) = (h / 16 + 2, w / 16 + 2);
    let mut rng = SplitMix64::new(seed);
    let mut out = Vec::with_capacity(config.input_len());
    for _ in 0..config.in_channels {
        let grid: Vec<f64> = (0..gh * gw).map(|_| rng.uniform()).collect();
        for y in 0..h {
            for x in 0..w {
                let (fy, fx) = (y as f64 / 16.0, x as f64 / 16.0);
                let (y0, x0) = (fy as usize, fx as usize);
                let (ty, tx) = (fy - y0 as f64, fx - x0 as f64);
                let v = grid[y0 * gw + x0] * (1.0 - ty) * (1.0 - tx)
                    + grid[y0 * gw + x0 + 1] * (1.0 - ty) * tx
                    + grid[(y0 + 1) * gw + x0] * ty * (1.0 - tx)
                    + grid[(y0 + 1) * gw + x0 + 1] * ty * tx;
                out.push((libm::round(v * 255.0) / 255.0) as f32);
            }
        }
    }
    out
}
