//! `host-sim study`: studies of the CAT.
//!
//! `host-sim study quant`: how much accuracy int8 quantization costs. For the shipped (or a
//! given) float CAT and a held-out scene, the shipped int8 blob and every quantization
//! variant made here from frames of the training scenes (per-channel and per-tensor
//! weights, each calibration method, no headroom, bias correction, 8/6/4-bit weights) are
//! measured by their output PSNR against the float output and against the canonical
//! target, and by the downstream tracking result (VO and relocalization), next to the
//! float CAT; for the default variant also per stage (SQNR and clipped values against the
//! float model, `cat_int8::quant::check`). Every variant tracks with the same preset (the
//! dataset's), so that only the CAT differs between them.
//!
//! `host-sim study speed` (feature `train`) is in `speed`.

#[cfg(feature = "train")]
pub mod speed;

use crate::data::image::GrayImage;
use crate::data::synth::{ensure_rendered, DEMO_CONDITIONS};
use crate::data::{load_dataset, DatasetSpec, LoadOptions, LoadedSequence};
use crate::eval::psnr_u8;
use crate::eval::run::report_run;
use crate::pipeline::cat::{planar_input, shipped, FLOAT_FILE};
use crate::pipeline::{Cat, MapFile, Pipeline, Precision, TrackerInput, Variant};
use crate::report::plot::{line_plot, Series, PALETTE};
use crate::runs::output::{ForceArg, Output};
use crate::{Error, Result};
use cat_int8::float::{input_from_u8, FloatModel};
use cat_int8::quant::{check, quantize, CheckReport, QuantOptions, RangeMethod, WeightGranularity};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `host-sim study`.
#[derive(clap::Args, Debug, Clone)]
pub struct StudyArgs {
    /// Which study.
    #[command(subcommand)]
    pub study: Study,
}

/// The studies.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum Study {
    /// Accuracy against quantization variant.
    Quant(QuantStudyArgs),
    /// Inference speed on one core: int8 against the float reference and burn Flex
    /// (feature `train`; add feature `tract` for the tract-linalg backend).
    #[cfg(feature = "train")]
    Speed(speed::SpeedArgs),
}

/// Options of `host-sim study quant`.
#[derive(clap::Args, Debug, Clone)]
pub struct QuantStudyArgs {
    /// CAT model folder with `model.catf` (and the shipped `model.cat8`).
    #[arg(long, default_value = shipped::DIR)]
    pub cat: PathBuf,
    /// Folder where the rendered scenes are cached (shared with `host-sim demo`).
    #[arg(long, default_value = "data/demo")]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/study-quant")]
    pub out: PathBuf,
    /// Held-out scene.
    #[arg(long, default_value_t = shipped::HELD_OUT_SCENE, help = held_out_help())]
    pub scene: usize,
    /// Training scenes whose frames calibrate the activation ranges (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = shipped::CALIB_SCENES, help = calib_help())]
    pub calib_scenes: Vec<usize>,
    /// Seed of the synthetic dataset.
    #[arg(long, default_value_t = shipped::SEED)]
    pub seed: u64,
    /// Frames of the held-out sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Writing into a folder of others' files (the output folder and the render cache).
    #[command(flatten)]
    pub force: ForceArg,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

fn held_out_help() -> String {
    format!("Held-out scene ({})", shipped::scenes_help())
}

fn calib_help() -> String {
    format!(
        "Training scenes whose frames calibrate the activation ranges, comma-separated (the \
         shipped model.cat8 was calibrated on scenes {})",
        shipped::scene_list(&shipped::CALIB_SCENES)
    )
}

/// One measured quantization variant.
#[derive(Clone, Debug)]
pub struct VariantResult {
    /// Name of the variant.
    pub name: String,
    /// Output PSNR against the float CAT's output (dB; `inf` for the float CAT itself).
    pub psnr_vs_float: f64,
    /// Output PSNR against the canonical target, mean over conditions (dB).
    pub psnr_vs_canonical: f64,
    /// VO under `global`: frames tracked (%).
    pub vo_tracked: f64,
    /// VO under `global`: translational error (% of distance).
    pub vo_trans_err: Option<f64>,
    /// Relocalization under `global`: frames tracked (%).
    pub reloc_global_tracked: f64,
    /// Relocalization under `local_global`: frames tracked (%).
    pub reloc_local_global_tracked: f64,
}

/// How the CAT of a variant is made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Make {
    /// The float model.
    Float,
    /// The shipped int8 blob (`model.cat8` of the model folder).
    Shipped,
    /// Quantized here from the calibration frames with these options.
    Quantized(QuantOptions),
}

/// The variants measured: name and how each is made.
pub fn variants() -> Vec<(String, Make)> {
    let base = QuantOptions::default();
    let with = |f: &dyn Fn(&mut QuantOptions)| {
        let mut o = base;
        f(&mut o);
        Make::Quantized(o)
    };
    vec![
        ("float".into(), Make::Float),
        ("int8 shipped model.cat8".into(), Make::Shipped),
        (
            "int8 per-channel, MSE (default)".into(),
            Make::Quantized(base),
        ),
        (
            "int8 per-tensor, MSE".into(),
            with(&|o| o.weight_granularity = WeightGranularity::PerTensor),
        ),
        (
            "int8 per-channel, min-max".into(),
            with(&|o| o.activation_range = RangeMethod::MinMax),
        ),
        (
            "int8 per-channel, 99.99 %".into(),
            with(&|o| o.activation_range = RangeMethod::Percentile(99.99)),
        ),
        (
            "int8 per-channel, MSE, no headroom".into(),
            with(&|o| o.headroom = 1.0),
        ),
        (
            "int8 per-channel, MSE, bias corr.".into(),
            with(&|o| o.bias_correction = true),
        ),
        (
            "w6/a8 per-channel, MSE".into(),
            with(&|o| o.weight_bits = 6),
        ),
        (
            "w4/a8 per-channel, MSE".into(),
            with(&|o| o.weight_bits = 4),
        ),
    ]
}

/// The demo's render size, so that the study and the demo share the cached scenes.
const RENDER: (usize, usize) = (320, 240);

fn load(dir: &Path, size: (usize, usize)) -> Result<LoadedSequence> {
    load_dataset(
        &DatasetSpec::Tum(dir.to_path_buf()),
        &LoadOptions::new(size),
    )
}

/// Calibration inputs: every 4th frame of every condition of the calibration scenes
/// (rendered unless cached), as the network takes them.
fn calibration(args: &QuantStudyArgs, float: &FloatModel) -> Result<Vec<Vec<f32>>> {
    let config = float.config();
    let size = (config.width as usize, config.height as usize);
    let mut calib = Vec::new();
    let mut input = Vec::new();
    for &scene in &args.calib_scenes {
        let dir = ensure_rendered(
            &args.data,
            scene,
            args.seed,
            48,
            RENDER,
            args.force.force,
            args.quiet,
        )?;
        for cond in DEMO_CONDITIONS {
            let seq = load(&dir.join(cond), size)?;
            for f in seq.frames.iter().step_by(4) {
                planar_input(&f.rgb, &config, &mut input)?;
                calib.push(input_from_u8(&input));
            }
        }
    }
    if calib.is_empty() {
        return Err(Error::Usage("--calib-scenes: no calibration scene".into()));
    }
    Ok(calib)
}

/// The CAT of one variant; for the default quantizer options also its per-stage check
/// against the float model on the held-out frames.
fn make_cat(
    args: &QuantStudyArgs,
    name: &str,
    make: Make,
    float: &FloatModel,
    calib: &[Vec<f32>],
    held: &[LoadedSequence],
) -> Result<(Cat, Option<CheckReport>)> {
    let float_path = args.cat.join(FLOAT_FILE);
    match make {
        Make::Float => Ok((Cat::load(&args.cat, Precision::Float)?, None)),
        Make::Shipped => Ok((Cat::load(&args.cat, Precision::Int8)?, None)),
        Make::Quantized(o) => {
            let q = quantize(float, calib, &o)
                .map_err(|e| Error::Invalid(format!("{}: {name}: {e}", float_path.display())))?;
            let stages = if o == QuantOptions::default() {
                let config = float.config();
                let mut inputs = Vec::new();
                for f in held.iter().flat_map(|s| &s.frames) {
                    let mut input = Vec::new();
                    planar_input(&f.rgb, &config, &mut input)?;
                    inputs.push(input);
                }
                let model = cat_int8::Model::parse(&q.blob)
                    .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
                Some(
                    check(float, &model, &inputs)
                        .map_err(|e| Error::Invalid(format!("{name}: {e}")))?,
                )
            } else {
                None
            };
            Ok((Cat::from_blob(q.blob, name)?, stages))
        }
    }
}

/// Mean of the finite values (infinite when there is none: identical outputs).
fn finite_mean(v: &[f64]) -> f64 {
    let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        f64::INFINITY
    } else {
        finite.iter().sum::<f64>() / finite.len() as f64
    }
}

/// Index of condition `name` in [`DEMO_CONDITIONS`].
fn condition(name: &str) -> usize {
    DEMO_CONDITIONS
        .iter()
        .position(|c| *c == name)
        .unwrap_or_else(|| unreachable!("{name} is a demo condition"))
}

/// Output PSNR and downstream tracking of one variant's CAT on the held-out conditions;
/// the runs go under `dir`.
fn measure(
    name: &str,
    cat: &Cat,
    held: &[LoadedSequence],
    float_out: &[Vec<GrayImage>],
    dir: &Path,
) -> Result<VariantResult> {
    let cats = std::slice::from_ref(cat);
    let variant = Variant::of(cat);
    let pipelines: Vec<Pipeline<'_>> = held
        .iter()
        .map(|s| Pipeline::with_config(variant, cats, s.preset()))
        .collect::<Result<_>>()?;
    let inputs: Vec<TrackerInput<'_>> = held
        .iter()
        .zip(&pipelines)
        .map(|(s, p)| p.input(s))
        .collect::<Result<_>>()?;
    let (mut vs_float, mut vs_canon) = (Vec::new(), Vec::new());
    for (ci, input) in inputs.iter().enumerate() {
        for (k, float) in float_out[ci].iter().enumerate() {
            let out = &input.image(k).data;
            vs_float.push(psnr_u8(out, &float.data));
            vs_canon.push(psnr_u8(out, &held[0].frames[k].gray.data));
        }
    }
    let segments = held[0].kind.segments();
    let (global, local_global) = (condition("global"), condition("local_global"));
    let track = pipelines[global].vo(&inputs[global], true)?;
    let vo = report_run(
        &dir.join("vo-global"),
        &format!("vo {name} global"),
        &track,
        &held[global],
        segments,
    )?;
    let (bytes, _) = pipelines[0].map(&inputs[0], true)?;
    let map = MapFile {
        path: dir.join("map"),
        bytes,
    };
    let mut reloc = Vec::new();
    for ci in [global, local_global] {
        let track = pipelines[ci].reloc(&inputs[ci], &map, true)?;
        let s = report_run(
            &dir.join(format!("reloc-{}", DEMO_CONDITIONS[ci])),
            &format!("reloc {name}"),
            &track,
            &held[ci],
            segments,
        )?;
        reloc.push(s.metrics.tracked_percent);
    }
    Ok(VariantResult {
        name: name.to_string(),
        psnr_vs_float: finite_mean(&vs_float),
        psnr_vs_canonical: finite_mean(&vs_canon),
        vo_tracked: vo.metrics.tracked_percent,
        vo_trans_err: vo.metrics.trans_err_percent,
        reloc_global_tracked: reloc[0],
        reloc_local_global_tracked: reloc[1],
    })
}

/// Runs the quantization study and writes `quant.csv`, `quant.md`, `quant.png`,
/// `quant_histogram.csv` and `quant_stages.txt` (the default variant's per-stage
/// comparison with the float model on the held-out frames,
/// [`cat_int8::quant::check`]) into the output folder.
///
/// # Errors
/// Model, data, quantizer or output errors, naming the file.
pub fn run_quant(args: &QuantStudyArgs) -> Result<Vec<VariantResult>> {
    let output = Output::new("study", args.force.force)
        .reading(&args.data)
        .reading(&args.cat);
    output.check_dir(&args.out)?;
    let float_path = args.cat.join(FLOAT_FILE);
    let float = FloatModel::read(&float_path)
        .map_err(|e| Error::format(&float_path, None, e.to_string()))?;
    let config = float.config();
    let size = (config.width as usize, config.height as usize);
    let calib = calibration(args, &float)?;
    let held_dir = ensure_rendered(
        &args.data,
        args.scene,
        args.seed,
        args.frames,
        RENDER,
        args.force.force,
        args.quiet,
    )?;
    let held: Vec<LoadedSequence> = DEMO_CONDITIONS
        .iter()
        .map(|c| load(&held_dir.join(c), size))
        .collect::<Result<_>>()?;
    let float_cat = Cat::load(&args.cat, Precision::Float)?;
    let float_out: Vec<Vec<GrayImage>> = held
        .iter()
        .map(|s| float_cat.apply_all(&s.frames))
        .collect::<Result<_>>()?;
    output.claim_dir(&args.out)?;
    let mut results = Vec::new();
    let mut stages = None;
    for (name, make) in variants() {
        let (cat, check) = make_cat(args, &name, make, &float, &calib, &held)?;
        stages = stages.or(check);
        let dir = args.out.join("runs").join(results.len().to_string());
        let r = measure(&name, &cat, &held, &float_out, &dir)?;
        if !args.quiet {
            println!(
                "{:<36} PSNR vs float {:>6.2} dB, vs canonical {:>5.2} dB; VO global {:.1} % / {} %; reloc global {:.1} %, local_global {:.1} %",
                r.name,
                r.psnr_vs_float,
                r.psnr_vs_canonical,
                r.vo_tracked,
                r.vo_trans_err.map_or("n/a".into(), |v| format!("{v:.2}")),
                r.reloc_global_tracked,
                r.reloc_local_global_tracked
            );
        }
        results.push(r);
    }
    let stages = stages.ok_or_else(|| Error::Invalid("no default variant".into()))?;
    write_outputs(&args.out, &results, &stages)?;
    Ok(results)
}

/// `quant.csv` and `quant.md` (one row per variant; the Markdown ends with the default
/// variant's pixel differences), and `quant_histogram.csv`.
fn quant_tables(results: &[VariantResult], stages: &CheckReport) -> (String, String, String) {
    let opt = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.2}"));
    let mut csv = String::from("variant,psnr_vs_float_db,psnr_vs_canonical_db,vo_global_tracked_percent,vo_global_trans_err_percent,reloc_global_tracked_percent,reloc_local_global_tracked_percent\n");
    let mut md = String::from(
        "| # | variant | PSNR vs float (dB) | PSNR vs canonical (dB) | VO global tracked (%) | VO global trans. err. (% dist.) | reloc global tracked (%) | reloc local_global tracked (%) |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (k, r) in results.iter().enumerate() {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{}",
            r.name,
            r.psnr_vs_float,
            r.psnr_vs_canonical,
            r.vo_tracked,
            r.vo_trans_err.map_or(String::new(), |v| v.to_string()),
            r.reloc_global_tracked,
            r.reloc_local_global_tracked
        );
        let _ = writeln!(
            md,
            "| {k} | {} | {:.2} | {:.2} | {:.2} | {} | {:.2} | {:.2} |",
            r.name,
            r.psnr_vs_float,
            r.psnr_vs_canonical,
            r.vo_tracked,
            opt(r.vo_trans_err),
            r.reloc_global_tracked,
            r.reloc_local_global_tracked
        );
    }
    let histogram = &stages.histogram;
    let total: u64 = histogram.iter().sum();
    md += "\nPer-pixel |int8 - float| of the default variant, in 8-bit levels: ";
    let mut hist = String::from("levels,pixels,fraction\n");
    for (d, &n) in histogram.iter().enumerate() {
        let label = if d == 8 {
            "8+".to_string()
        } else {
            d.to_string()
        };
        let _ = write!(
            md,
            "{label}: {:.3} %; ",
            100.0 * n as f64 / total.max(1) as f64
        );
        let _ = writeln!(hist, "{label},{n},{}", n as f64 / total.max(1) as f64);
    }
    md.push('\n');
    (csv, md, hist)
}

/// A plot series of one value of every variant, against the variant's number.
fn by_variant(
    label: &str,
    color: usize,
    results: &[VariantResult],
    value: fn(&VariantResult) -> f64,
) -> Series {
    Series::line(
        label,
        PALETTE[color],
        results
            .iter()
            .enumerate()
            .map(|(k, r)| (k as f64, value(r)))
            .collect(),
    )
}

/// The study's tables, per-stage check and plots in `out`.
fn write_outputs(out: &Path, results: &[VariantResult], stages: &CheckReport) -> Result<()> {
    let (csv, md, hist) = quant_tables(results, stages);
    let write = |name: &str, text: &str| {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(|e| Error::io(&p, e))
    };
    write("quant.csv", &csv)?;
    write("quant.md", &md)?;
    write("quant_histogram.csv", &hist)?;
    write("quant_stages.txt", &stages.to_string())?;
    // The float CAT's PSNR against itself is infinite: no point.
    let finite = |v: f64| if v.is_finite() { v } else { f64::NAN };
    let psnr = [
        by_variant("PSNR vs float", 1, results, |r| r.psnr_vs_float),
        by_variant("PSNR vs canonical", 2, results, |r| r.psnr_vs_canonical),
    ]
    .map(|mut s| {
        s.points.iter_mut().for_each(|p| p.1 = finite(p.1));
        s
    });
    line_plot(
        "CAT output PSNR by quantization variant (# as in quant.md)",
        "variant #",
        "PSNR (dB)",
        &psnr,
        false,
        560,
        320,
    )
    .save(&out.join("quant.png"))?;
    let tracked = [
        by_variant("reloc global", 1, results, |r| r.reloc_global_tracked),
        by_variant("reloc local_global", 2, results, |r| {
            r.reloc_local_global_tracked
        }),
        by_variant("VO global", 3, results, |r| r.vo_tracked),
    ];
    line_plot(
        "frames tracked by quantization variant",
        "variant #",
        "frames tracked (%)",
        &tracked,
        false,
        560,
        320,
    )
    .save(&out.join("quant_tracking.png"))
}

/// Runs `host-sim study`.
///
/// # Errors
/// As [`run_quant`].
pub fn run(args: &StudyArgs) -> Result<()> {
    match &args.study {
        Study::Quant(a) => {
            run_quant(a)?;
            let read = |name: &str| {
                std::fs::read_to_string(a.out.join(name))
                    .map_err(|e| Error::io(a.out.join(name), e))
            };
            let (md, stages) = (read("quant.md")?, read("quant_stages.txt")?);
            println!(
                "\n{md}\ndefault variant, held-out frames:\n{stages}\nwrote {}",
                a.out.display()
            );
            Ok(())
        }
        #[cfg(feature = "train")]
        Study::Speed(a) => speed::run(a),
    }
}
