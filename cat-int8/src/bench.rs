//! Timing helpers shared by the benchmarks (host only): the median of timed
//! runs, the time of every layer of an inference, a core clock estimate, the
//! peak multiply-accumulate rates the clock implies, how many cores a piece
//! of work kept busy, and a smooth test frame.
//!
//! Used by `cargo run --release -p cat-int8 --example bench` and by
//! `host-sim study speed`, so that both report the same quantities the same
//! way.

use crate::config::StageShape;
use crate::kernels::{ConvLayer, Kernels, NormLayer};
use crate::rng::SplitMix64;
use crate::{run_with, Model, RunError, UNetConfig};
use core::cell::RefCell;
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

/// The time of one stage of an inference: its normalisation (if any) and
/// its convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StageTime {
    /// The stage's shape.
    pub shape: StageShape,
    /// The normalisation and activation ([`Duration::ZERO`] when it has none).
    pub norm: Duration,
    /// The (transposed) convolution.
    pub conv: Duration,
}

/// A backend that records how long each call took.
struct Timed<'k> {
    inner: &'k dyn Kernels,
    log: RefCell<Vec<Duration>>,
}

impl Timed<'_> {
    fn time<T>(&self, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        self.log.borrow_mut().push(t.elapsed());
        out
    }
}

impl Kernels for Timed<'_> {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        self.time(|| self.inner.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        self.time(|| self.inner.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        self.time(|| self.inner.norm_act(layer, data))
    }
}

/// The time of every stage of `model` on `input` with `kernels`: for each
/// call, the fastest of `runs` inferences (after a warm-up one), so that a
/// spell of load from other processes drops out; the sum is a little below
/// a whole inference's time (the runner's copies and the output table are
/// not in it). `arena` and `output` as [`run_with`] takes them.
///
/// # Errors
/// As [`run_with`].
pub fn stage_times(
    kernels: &dyn Kernels,
    model: &Model<'_>,
    input: &[u8],
    output: &mut [u8],
    arena: &mut [u8],
    runs: usize,
) -> Result<Vec<StageTime>, RunError> {
    let timed = Timed {
        inner: kernels,
        log: RefCell::new(Vec::new()),
    };
    let mut best: Vec<Duration> = Vec::new();
    for run in 0..runs.max(1) + 1 {
        timed.log.borrow_mut().clear();
        run_with(&timed, model, input, output, arena)?;
        let log = timed.log.borrow();
        if run == 0 {
            best = std::vec![Duration::MAX; log.len()];
            continue;
        }
        for (b, &t) in best.iter_mut().zip(log.iter()) {
            *b = (*b).min(t);
        }
    }
    let mut calls = best.into_iter();
    let mut next = || calls.next().unwrap_or(Duration::ZERO);
    Ok(model
        .plan()
        .shapes()
        .stages()
        .iter()
        .map(|&shape| {
            let norm = if shape.norm.is_some() {
                next()
            } else {
                Duration::ZERO
            };
            StageTime {
                shape,
                norm,
                conv: next(),
            }
        })
        .collect())
}

/// Core clock estimate in Hz: a chain of dependent `x = x * x | 1` on `u64`,
/// which no compiler can shorten, costs 4 cycles per step (3-cycle 64-bit
/// multiply plus 1-cycle OR) on every x86-64 core of the last decade and on
/// Arm Neoverse and Cortex-A7x. The fastest of 20 chains of 15 ms: a chain
/// that another process interrupted only reads slower, so on a shared
/// machine the fastest is the clock the core ran at. Takes about 0.3 s.
pub fn clock_estimate() -> f64 {
    (0..20)
        .map(|_| {
            let steps = black_box(4_000_000u64);
            let t = Instant::now();
            let mut x = black_box(3u64);
            for _ in 0..steps {
                x = x.wrapping_mul(x) | 1;
            }
            black_box(x);
            steps as f64 * 4.0 / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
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
/// (64 int8 products per instruction) on the same two units (ports 0 and 5
/// of Intel's server cores: 16 independent `vpdpbusd` chains ran 1.5 to 1.6
/// instructions per cycle of [`clock_estimate`] on this project's
/// development machine, more than one unit allows).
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
                what: "AVX-512 VNNI, 2 x 64 int8 MAC (vpdpbusd)",
                per_cycle: 128.0,
            });
        }
    }
    peaks
}

/// The f32 peak of this machine: two fused multiply-add units of 16 lanes
/// (AVX-512F) or of 8 lanes (AVX2 + FMA) where the CPU has them, else of 4
/// lanes (SSE2 / NEON).
pub fn f32_peak() -> Peak {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Peak {
                what: "AVX-512 FMA, 2 x 16 f32 MAC",
                per_cycle: 32.0,
            };
        }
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

/// The CPU time of each live thread of this process, by thread id (Linux;
/// `None` elsewhere): the nanoseconds on a CPU of
/// `/proc/self/task/*/schedstat`.
pub fn thread_cpu_times() -> Option<Vec<(u64, Duration)>> {
    let mut times = Vec::new();
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let path = task.ok()?.path();
        let Some(tid) = path.file_name().and_then(|n| n.to_str()?.parse().ok()) else {
            continue;
        };
        // A thread may end between the listing and the read.
        let Ok(stat) = std::fs::read_to_string(path.join("schedstat")) else {
            continue;
        };
        let ns: u64 = stat.split_whitespace().next()?.parse().ok()?;
        times.push((tid, Duration::from_nanos(ns)));
    }
    Some(times)
}

/// Runs `f` and returns its result and the cores this process kept busy
/// meanwhile on average: the CPU time its threads ran during `f` (a thread
/// that ended before the end does not count) over the wall time, or `None`
/// where the CPU times are unknown. About 1 for single-threaded work when
/// nothing else runs in the process, more when several threads worked at
/// once.
pub fn cores_used<T>(f: impl FnOnce() -> T) -> (T, Option<f64>) {
    let (before, t) = (thread_cpu_times(), Instant::now());
    let out = f();
    let wall = t.elapsed().as_secs_f64();
    let cores = match (before, thread_cpu_times()) {
        (Some(before), Some(after)) if wall > 0.0 => {
            let busy: Duration = after
                .iter()
                .map(|&(tid, end)| {
                    let start = before
                        .iter()
                        .find(|b| b.0 == tid)
                        .map_or(Duration::ZERO, |b| b.1);
                    end.saturating_sub(start)
                })
                .sum();
            Some(busy.as_secs_f64() / wall)
        }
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
