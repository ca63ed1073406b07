//! `host-sim study speed` (feature `train`): inference speed of the CAT on one core,
//! in one run, on the same model: the int8 engine (`cat-int8`'s reference and fast
//! backends, and with feature `tract` the `tract-linalg` backend) against the f32
//! reference (`cat_int8::float`) and burn's Flex backend (the training framework,
//! `model.bpk`), and where the int8 fast backend's time goes, layer by layer.
//!
//! The int8 fast row is `cat_int8::kernels::prepared::Prepared`: the fast backend's
//! widest build on this CPU (AVX-512 VNNI, AVX2 or the baseline, picked at run time)
//! with the model's weights laid out once, as an application that runs many frames
//! does; the rows below it are the same backend laying out the weights per call
//! (`Fast`) and its narrower builds.
//!
//! # One core
//!
//! The int8 engine and the float reference are single-threaded code. Burn's Flex
//! backend parallelises its kernels and matrix products with rayon (its `gemm` calls
//! ask for all of the current pool's threads), so every measurement runs inside a
//! rayon pool of one thread (`rayon::ThreadPoolBuilder::num_threads(1)` and
//! `install`), which is where Flex looks for its threads. That it worked is
//! measured, not assumed: each row gives the process CPU time over the wall time of
//! its runs (`/proc/self/task/*/schedstat`, Linux), about 1.0 for one busy core; and
//! burn is timed once more in rayon's default pool for comparison.
//!
//! # Figures
//!
//! Per backend: the median time per frame of its fastest of five rounds of
//! `--runs / 5` runs, the backends taking turns round by round so that load from
//! other processes falls on all of them alike (batch 1, after a warm-up run each
//! round; for burn including the input tensor's creation and the output's read-back, as
//! `host-sim cat` runs it), speed-up ratios against the float reference and against
//! burn, the network's multiply-accumulates per frame (from `cat_int8::UNetConfig::macs`:
//! the taps inside the input, which is what every backend computes at least), the
//! achieved MAC/s and its share of the machine's peak. The peak is an assumption
//! stated in the output: the core clock (estimated by a dependent multiply chain,
//! [`cat_int8::bench::clock_estimate`], and as `/proc/cpuinfo` reports it) times the
//! MACs per cycle of the vector units the backend's arithmetic maps to
//! ([`cat_int8::bench::int8_peaks`], [`cat_int8::bench::f32_peak`]). Outputs are
//! cross-checked: int8 backends byte for byte against the reference backend, burn
//! against the float reference (largest difference), int8 against float (PSNR).
//!
//! # By layer
//!
//! The int8 fast backend's normalisation and convolution of every stage, each the
//! fastest of `--runs` inferences ([`cat_int8::bench::stage_times`]), with the
//! convolution's MACs and MAC/s: the sum is the kernels' time, the rest of a frame is
//! the runner's copies and the output table.

use crate::train::data::denormalise;
use crate::train::store::ModelDir;
use crate::train::trainer::infer;
use crate::{Error, Result};
use cat_int8::bench::{
    clock_estimate, cores_used, cpuinfo_clock, f32_peak, int8_peaks, median, smooth_frame,
    stage_times, Peak, StageTime,
};
use cat_int8::float::{output_to_u8, FloatModel};
use cat_int8::kernels::fast::{Baseline, Fast, InstructionSet, Limited};
use cat_int8::kernels::prepared::Prepared;
use cat_int8::kernels::{generic::Reference, Kernels};
use cat_int8::{run_with, Model};
use std::fmt::Write as _;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

/// Options of `host-sim study speed`.
#[derive(clap::Args, Debug, Clone)]
pub struct SpeedArgs {
    /// Model folder with `net.json`, `model.bpk`, `model.catf` and `model.cat8`.
    #[arg(long = "cat", default_value = "models/micro")]
    pub model: PathBuf,
    /// Timed runs per backend, in five interleaved rounds (the median of the
    /// fastest round is reported).
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    /// Output folder (`speed.md`).
    #[arg(long, default_value = "out/study-speed")]
    pub out: PathBuf,
}

/// One measured backend.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedRow {
    /// The backend.
    pub name: String,
    /// Median time per frame.
    pub time: Duration,
    /// Process CPU time over wall time while it ran (`None` where unknown).
    pub cores: Option<f64>,
    /// Whether it computes in int8 (its peak is the int8 one).
    pub int8: bool,
}

/// The measurements of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedReport {
    /// Runs per backend.
    pub runs: usize,
    /// Multiply-accumulates per frame.
    pub macs: u64,
    /// The rows, float reference first, burn second.
    pub rows: Vec<SpeedRow>,
    /// Estimated core clock, Hz.
    pub clock: f64,
    /// The clock `/proc/cpuinfo` reports, Hz.
    pub cpuinfo_clock: Option<f64>,
    /// The largest int8 peak assumption of this machine.
    pub int8_peak: Peak,
    /// Every int8 peak assumption.
    pub int8_peaks: Vec<Peak>,
    /// Burn Flex outside the one-thread pool (rayon's default pool): median
    /// time and cores busy, to show what the restriction changes.
    pub burn_all_threads: (Duration, Option<f64>, usize),
    /// The f32 peak assumption.
    pub f32_peak: Peak,
    /// Largest difference between burn's and the float reference's output, in [0, 1].
    pub burn_vs_float: f32,
    /// PSNR of the int8 output against the float reference's, u8 levels (dB).
    pub int8_psnr: f64,
    /// Whether every int8 backend gave the reference backend's bytes.
    pub int8_identical: bool,
    /// The int8 fast row's time by stage.
    pub stages: Vec<StageTime>,
}

impl SpeedReport {
    fn time_of(&self, name: &str) -> Option<f64> {
        self.rows
            .iter()
            .find(|r| r.name == name)
            .map(|r| r.time.as_secs_f64())
    }

    /// Speed-up of backend `name` against the float reference and against burn.
    pub fn ratios(&self, name: &str) -> Option<(f64, f64)> {
        let t = self.time_of(name)?;
        Some((
            self.time_of(FLOAT_REFERENCE)? / t,
            self.time_of(BURN_FLEX)? / t,
        ))
    }
}

/// Row name of the float reference.
pub const FLOAT_REFERENCE: &str = "float reference (f32)";
/// Row name of burn's Flex backend.
pub const BURN_FLEX: &str = "burn Flex (f32)";
/// Row name of the int8 fast backend (weights laid out once per model).
pub const INT8_FAST: &str = "int8 fast";
/// The target speed-ups of [`INT8_FAST`] over burn Flex and its share of the peak.
const TARGETS: (f64, f64) = (3.0, 20.0);

impl core::fmt::Display for SpeedReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        writeln!(
            f,
            "{:.2} M MACs per frame; per backend the median of its fastest of {ROUNDS} rounds of \
             {} runs, the backends taking turns; one rayon thread",
            self.macs as f64 / 1e6,
            self.runs.div_ceil(ROUNDS)
        )?;
        writeln!(
            f,
            "\n| backend | ms per frame | x float reference | x burn Flex | MACs per frame | G MAC/s | % of peak | cores busy |"
        )?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|---:|---:|")?;
        for r in &self.rows {
            let (vs_float, vs_burn) = self.ratios(&r.name).unwrap_or((f64::NAN, f64::NAN));
            let rate = self.macs as f64 / r.time.as_secs_f64();
            let peak = if r.int8 {
                self.int8_peak
            } else {
                self.f32_peak
            };
            writeln!(
                f,
                "| {} | {:.3} | {:.2} | {:.2} | {} | {:.2} | {:.1} | {} |",
                r.name,
                r.time.as_secs_f64() * 1e3,
                vs_float,
                vs_burn,
                self.macs,
                rate / 1e9,
                100.0 * rate / (peak.per_cycle * self.clock),
                r.cores.map_or("n/a".into(), |c| format!("{c:.2}"))
            )?;
        }
        writeln!(
            f,
            "\nclock: {:.2} GHz estimated (dependent 64-bit multiply chain, 4 cycles a step){}",
            self.clock / 1e9,
            self.cpuinfo_clock.map_or(String::new(), |c| format!(
                "; /proc/cpuinfo says {:.2} GHz",
                c / 1e9
            ))
        )?;
        writeln!(
            f,
            "peak (the estimated clock times MACs per cycle and core; % of peak uses the last int8 line for int8 rows):"
        )?;
        for p in self.int8_peaks.iter().chain([&self.f32_peak]) {
            writeln!(
                f,
                "  {}/cycle: {:.1} G MAC/s",
                p.what,
                p.per_cycle * self.clock / 1e9
            )?;
        }
        writeln!(
            f,
            "outputs: int8 backends {} the reference backend; int8 vs float reference {:.2} dB PSNR; \
             burn vs float reference max |difference| {:.2e}",
            if self.int8_identical {
                "bit-identical to"
            } else {
                "DIFFER from"
            },
            self.int8_psnr,
            self.burn_vs_float
        )?;
        let (t, cores, threads) = self.burn_all_threads;
        writeln!(
            f,
            "burn Flex in rayon's default pool ({threads} threads), for comparison only: {:.3} ms, {} cores busy",
            t.as_secs_f64() * 1e3,
            cores.map_or("n/a".into(), |c| format!("{c:.2}"))
        )?;
        if let Some((vs_float, vs_burn)) = self.ratios(INT8_FAST) {
            let share = self.time_of(INT8_FAST).map_or(f64::NAN, |t| {
                100.0 * self.macs as f64 / t / (self.int8_peak.per_cycle * self.clock)
            });
            writeln!(
                f,
                "targets: int8 fast ({} build, weights laid out once) is {vs_float:.2}x the float \
                 reference, {vs_burn:.2}x burn Flex (target at least {:.0}x) and {share:.1} % of \
                 the int8 peak (target at least {:.0} %)",
                Fast::instruction_set(),
                TARGETS.0,
                TARGETS.1
            )?;
        }
        self.fmt_stages(f)
    }
}

impl SpeedReport {
    /// The by-layer table of the int8 fast row.
    fn fmt_stages(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.stages.is_empty() {
            return Ok(());
        }
        writeln!(
            f,
            "\nint8 fast by stage (each kernel call the fastest of {} inferences):\n",
            self.runs
        )?;
        writeln!(
            f,
            "| stage | layer | MACs | norm us | conv us | conv G MAC/s | % of the kernels' time |"
        )?;
        writeln!(f, "|---:|---|---:|---:|---:|---:|---:|")?;
        let total: f64 = self
            .stages
            .iter()
            .map(|t| (t.norm + t.conv).as_secs_f64())
            .sum();
        for (i, t) in self.stages.iter().enumerate() {
            let s = &t.shape;
            let macs = s.macs();
            writeln!(
                f,
                "| {i} | {s} | {macs} | {:.1} | {:.1} | {:.1} | {:.1} |",
                t.norm.as_secs_f64() * 1e6,
                t.conv.as_secs_f64() * 1e6,
                macs as f64 / t.conv.as_secs_f64() / 1e9,
                100.0 * (t.norm + t.conv).as_secs_f64() / total
            )?;
        }
        let (norm, conv): (f64, f64) = self.stages.iter().fold((0.0, 0.0), |(n, c), t| {
            (n + t.norm.as_secs_f64(), c + t.conv.as_secs_f64())
        });
        writeln!(
            f,
            "| | all | {} | {:.1} | {:.1} | {:.1} | 100.0 |",
            self.macs,
            norm * 1e6,
            conv * 1e6,
            self.macs as f64 / conv / 1e9
        )
    }
}

/// Measures every backend on the model folder's model.
///
/// # Errors
/// A missing or invalid model file, naming it; models that disagree on the network.
pub fn measure(args: &SpeedArgs) -> Result<SpeedReport> {
    let dir = &args.model;
    let float_path = dir.join(crate::pipeline::cat::FLOAT_FILE);
    let float = FloatModel::read(&float_path)
        .map_err(|e| Error::format(&float_path, None, e.to_string()))?;
    let blob_path = dir.join(crate::pipeline::cat::INT8_FILE);
    let blob = std::fs::read(&blob_path).map_err(|e| Error::io(&blob_path, e))?;
    let model = Model::parse(&blob).map_err(|e| Error::format(&blob_path, None, e.to_string()))?;
    let device = crate::train::device("cpu")?;
    let (net_file, burn) = ModelDir::new(dir).load(&device)?;
    let net = net_file.net;
    let config = float.config();
    if model.config() != config || net != config {
        return Err(Error::Invalid(format!(
            "{}: model.catf, model.cat8 and net.json describe different networks",
            dir.display()
        )));
    }
    let macs = config
        .macs()
        .map_err(|e| Error::Invalid(format!("{}: {e}", float_path.display())))?;
    let frame = smooth_frame(&config, 1);
    let pixels = output_to_u8(&frame);
    let normalised: Vec<f32> = frame.iter().map(|&v| (v - 0.5) / 0.5).collect();
    let runs = args.runs.max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| Error::Invalid(format!("one-thread pool: {e}")))?;
    let mut report = pool.install(|| {
        let mut float_out = Vec::new();
        let mut burn_out = Vec::new();
        let mut storage = vec![0u8; Prepared::bytes(&model)];
        let prepared = Prepared::new(&model, &mut storage)
            .map_err(|e| Error::Invalid(format!("{}: {e}", blob_path.display())))?;
        let mut backends: Vec<(&str, Box<dyn Kernels + '_>)> = vec![
            ("int8 reference (scalar)", Box::new(Reference)),
            (INT8_FAST, Box::new(prepared)),
            ("int8 fast, weights laid out per call", Box::new(Fast)),
        ];
        if Fast::widest() > InstructionSet::Avx2 {
            backends.push((
                "int8 fast, AVX2 build",
                Box::new(Limited(InstructionSet::Avx2)),
            ));
        }
        if Fast::widest() != InstructionSet::Baseline {
            backends.push(("int8 fast, baseline build", Box::new(Baseline)));
        }
        #[cfg(feature = "tract")]
        backends.push((
            "int8 tract-linalg",
            Box::new(
                cat_int8::kernels::tract::Tract::new()
                    .map_err(|e| Error::Invalid(format!("tract backend: {e}")))?,
            ),
        ));
        let mut expected = vec![0u8; config.output_len()];
        let mut arena = vec![0u8; model.arena_bytes()];
        run_with(&Reference, &model, &pixels, &mut expected, &mut arena)
            .map_err(|e| Error::Invalid(format!("{}: {e}", blob_path.display())))?;
        let mut outputs: Vec<(Vec<u8>, Vec<u8>)> = backends
            .iter()
            .map(|_| (vec![0u8; config.output_len()], arena.clone()))
            .collect();
        let rows = {
            let mut jobs: Vec<Job<'_>> = vec![
                (
                    FLOAT_REFERENCE,
                    false,
                    Box::new(|| float_out = float.forward(black_box(&frame)).unwrap_or_default()),
                ),
                (
                    BURN_FLEX,
                    false,
                    Box::new(|| {
                        burn_out = infer(&burn, black_box(normalised.clone()), 1, &net, &device)
                    }),
                ),
            ];
            for ((name, k), (out, arena)) in backends.iter().zip(outputs.iter_mut()) {
                let model = &model;
                let pixels = &pixels;
                jobs.push((
                    name,
                    true,
                    Box::new(move || {
                        let _ = run_with(k.as_ref(), model, black_box(pixels), out, arena);
                    }),
                ));
            }
            interleaved(&mut jobs, runs)
        };
        let int8_identical = outputs.iter().all(|(out, _)| *out == expected);
        let mut out = vec![0u8; config.output_len()];
        let stages = stage_times(&prepared, &model, &pixels, &mut out, &mut arena, runs)
            .map_err(|e| Error::Invalid(format!("{}: {e}", blob_path.display())))?;
        let burn_vs_float = burn_out
            .iter()
            .zip(&float_out)
            .map(|(&b, &r)| (denormalise(b) - r).abs())
            .fold(
                if burn_out.len() == float_out.len() {
                    0.0
                } else {
                    f32::INFINITY
                },
                f32::max,
            );
        let peaks = int8_peaks();
        let int8_peak = peaks.last().copied().unwrap_or(f32_peak());
        Ok(SpeedReport {
            runs,
            macs,
            rows,
            clock: clock_estimate(),
            cpuinfo_clock: cpuinfo_clock(),
            int8_peak,
            int8_peaks: peaks,
            burn_all_threads: (Duration::ZERO, None, 1),
            f32_peak: f32_peak(),
            burn_vs_float,
            int8_psnr: crate::eval::psnr_u8(&expected, &output_to_u8(&float_out)),
            int8_identical: int8_identical && out == expected,
            stages,
        })
    })?;
    // Last, so that it cannot warm anything up for the rows above.
    report.burn_all_threads = {
        let (time, cores) = cores_used(|| {
            median(runs, || {
                black_box(infer(&burn, normalised.clone(), 1, &net, &device));
            })
        });
        (time, cores, rayon::current_num_threads())
    };
    Ok(report)
}

/// A timed backend: row name, whether it computes in int8, one inference.
type Job<'a> = (&'a str, bool, Box<dyn FnMut() + 'a>);

/// Rounds of [`interleaved`]: each backend's runs are split over them.
const ROUNDS: usize = 5;

/// Times every job in [`ROUNDS`] rounds, each job in turn for its share of
/// `runs` runs a round, so that a spell of load from other processes on a
/// shared machine falls on every job alike rather than on whichever ran
/// then; a job's row is its fastest round (median time and cores busy).
fn interleaved(jobs: &mut [Job<'_>], runs: usize) -> Vec<SpeedRow> {
    let per_round = runs.div_ceil(ROUNDS);
    let mut best: Vec<Option<(Duration, Option<f64>)>> = vec![None; jobs.len()];
    for _ in 0..ROUNDS {
        for ((_, _, job), best) in jobs.iter_mut().zip(best.iter_mut()) {
            let round = cores_used(|| median(per_round, &mut *job));
            if best.is_none_or(|b| round.0 < b.0) {
                *best = Some(round);
            }
        }
    }
    jobs.iter()
        .zip(best)
        .map(|((name, int8, _), best)| {
            let (time, cores) = best.unwrap_or((Duration::ZERO, None));
            SpeedRow {
                name: (*name).into(),
                time,
                cores,
                int8: *int8,
            }
        })
        .collect()
}

/// Runs `host-sim study speed`: prints the table and writes `speed.md`.
///
/// # Errors
/// As [`measure`]; an unwritable output folder.
pub fn run(args: &SpeedArgs) -> Result<()> {
    let report = measure(args)?;
    let mut text = String::new();
    let _ = write!(
        text,
        "# CAT inference speed, one core\n\nmodel `{}`\n\n{report}",
        args.model.display()
    );
    println!("{text}");
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let path = args.out.join("speed.md");
    std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
    println!("wrote {}", path.display());
    Ok(())
}
