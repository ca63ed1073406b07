//! `host-sim study quant`: how much accuracy int8 quantization costs. For the shipped (or a
//! given) float CAT and a held-out scene, the shipped int8 blob and every quantization
//! variant made here from frames of the training scenes (per-channel and per-tensor
//! weights, each calibration method, no headroom, bias correction, 8/6/4-bit weights) are
//! measured by their output PSNR against the float output and against the canonical
//! target, and by the downstream tracking result (VO and relocalization), next to the
//! float CAT; for the default variant also per stage (SQNR and clipped values against the
//! float model, `cat_int8::quant::check`).
//!
//! `host-sim study speed` (feature `train`) is in the `speed` module.

use crate::cat::{model_input, Cat, Precision};
use crate::data::image::GrayImage;
use crate::demo::{ensure_rendered, CONDITIONS};
use crate::reloc::{build_map, run_reloc};
use crate::report::plot::{line_plot, Series, PALETTE};
use crate::tables::{variant_grays, Variant};
use crate::vo::{run_vo, write_run, LoadedSequence, SequenceArgs};
use crate::{Error, Result};
use cat_int8::float::{input_from_u8, FloatModel};
use cat_int8::quant::{check, quantize, CheckReport, QuantOptions, RangeMethod, WeightGranularity};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tracker_core::{Config, Gray};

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
    Speed(crate::speed::SpeedArgs),
}

/// Options of `host-sim study quant`.
#[derive(clap::Args, Debug, Clone)]
pub struct QuantStudyArgs {
    /// Model folder with `model.catf`.
    #[arg(long, default_value = "models/micro")]
    pub model: PathBuf,
    /// Folder where the rendered scenes are cached (shared with `host-sim demo`).
    #[arg(long, default_value = "data/demo")]
    pub data: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/study-quant")]
    pub out: PathBuf,
    /// Held-out scene (the shipped model was trained on scenes 0-2 of seed 1).
    #[arg(long, default_value_t = 5)]
    pub scene: usize,
    /// Training scenes whose frames calibrate the activation ranges (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    pub calib_scenes: Vec<usize>,
    /// Seed of the synthetic dataset.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Frames of the held-out sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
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

/// PSNR in dB of two 8-bit images (infinite when they are equal).
pub(crate) fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        / a.len().max(1) as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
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

fn load(dir: &Path, size: (usize, usize)) -> Result<LoadedSequence> {
    LoadedSequence::load(&SequenceArgs {
        dataset: dir.display().to_string(),
        camera: None,
        size,
        max_frames: None,
        quiet: true,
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
    let float_path = args.model.join(crate::cat::FLOAT_FILE);
    let float = FloatModel::read(&float_path)
        .map_err(|e| Error::format(&float_path, None, e.to_string()))?;
    let config = float.config();
    let size = (config.width as usize, config.height as usize);
    // The demo's render size, so both share the cached scenes.
    let render = (320, 240);
    let mut calib_dirs = Vec::new();
    for &scene in &args.calib_scenes {
        calib_dirs.push(ensure_rendered(
            &args.data, scene, args.seed, 48, render, args.quiet,
        )?);
    }
    let held_dir = ensure_rendered(
        &args.data,
        args.scene,
        args.seed,
        args.frames,
        render,
        args.quiet,
    )?;
    // Calibration: every 4th frame of every condition of the training scenes.
    let mut calib = Vec::new();
    for dir in &calib_dirs {
        for cond in CONDITIONS {
            let seq = load(&dir.join(cond), size)?;
            for f in seq.frames.iter().step_by(4) {
                calib.push(input_from_u8(&model_input(&f.rgb, &config)?));
            }
        }
    }
    if calib.is_empty() {
        return Err(Error::Usage("--calib-scenes: no calibration scene".into()));
    }
    let seqs: Vec<LoadedSequence> = CONDITIONS
        .iter()
        .map(|c| load(&held_dir.join(c), size))
        .collect::<Result<_>>()?;
    let float_cats = [(Variant::FloatCat, Cat::load(&args.model, Precision::Float)?)];
    let float_out: Vec<Vec<GrayImage>> = seqs
        .iter()
        .map(|s| variant_grays(s, Variant::FloatCat, &float_cats))
        .collect::<Result<_>>()?;
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let segments = crate::metrics::ETHL_SEGMENTS_M;
    let mut results = Vec::new();
    let held_inputs: Vec<Vec<u8>> = seqs
        .iter()
        .flat_map(|s| &s.frames)
        .map(|f| model_input(&f.rgb, &config))
        .collect::<Result<_>>()?;
    let mut stages = None;
    for (name, make) in variants() {
        let cat = match make {
            Make::Float => Cat::load(&args.model, Precision::Float)?,
            Make::Shipped => Cat::load(&args.model, Precision::Int8)?,
            Make::Quantized(o) => {
                let q = quantize(&float, &calib, &o).map_err(|e| {
                    Error::Invalid(format!("{}: {name}: {e}", float_path.display()))
                })?;
                if o == QuantOptions::default() {
                    let model = cat_int8::Model::parse(&q.blob)
                        .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
                    let report = check(&float, &model, &held_inputs)
                        .map_err(|e| Error::Invalid(format!("{name}: {e}")))?;
                    stages = Some(report);
                }
                Cat::from_blob(q.blob)?
            }
        };
        let variant = if make == Make::Float {
            Variant::FloatCat
        } else {
            Variant::Int8Cat
        };
        let cats = [(variant, cat)];
        let outs: Vec<Vec<GrayImage>> = seqs
            .iter()
            .map(|s| variant_grays(s, variant, &cats))
            .collect::<Result<_>>()?;
        let (mut vs_float, mut vs_canon) = (Vec::new(), Vec::new());
        for (ci, out) in outs.iter().enumerate() {
            for (k, img) in out.iter().enumerate() {
                vs_float.push(psnr(&img.data, &float_out[ci][k].data));
                vs_canon.push(psnr(&img.data, &seqs[0].frames[k].gray.data));
            }
        }
        let mean = |v: &[f64]| {
            let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            if finite.is_empty() {
                f64::INFINITY
            } else {
                finite.iter().sum::<f64>() / finite.len() as f64
            }
        };
        let gray = |ci: usize| {
            let o = &outs[ci];
            move |i: usize| Gray::U8(&o[i].data)
        };
        let dir = args.out.join("runs").join(results.len().to_string());
        let cfg = Config::ethl();
        let global = &seqs[2];
        let vo = run_vo(global, cfg, gray(2), true, |_| Ok(()))?;
        let vo = write_run(
            &dir.join("vo-global"),
            &format!("vo {name} global"),
            global,
            &vo,
            &segments,
        )?;
        let (map, _) = build_map(&seqs[0], cfg, gray(0), true)?;
        let mut reloc = Vec::new();
        for ci in [2usize, 3] {
            let (rec, _) = run_reloc(&seqs[ci], &dir.join("map"), &map, cfg, gray(ci), true)?;
            let s = write_run(
                &dir.join(format!("reloc-{}", CONDITIONS[ci])),
                &format!("reloc {name}"),
                &seqs[ci],
                &rec,
                &segments,
            )?;
            reloc.push(s.metrics.tracked_percent);
        }
        let r = VariantResult {
            name: name.clone(),
            psnr_vs_float: mean(&vs_float),
            psnr_vs_canonical: mean(&vs_canon),
            vo_tracked: vo.metrics.tracked_percent,
            vo_trans_err: vo.metrics.trans_err_percent,
            reloc_global_tracked: reloc[0],
            reloc_local_global_tracked: reloc[1],
        };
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

fn write_outputs(out: &Path, results: &[VariantResult], stages: &CheckReport) -> Result<()> {
    let histogram = &stages.histogram;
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
    let write = |name: &str, text: &str| {
        let p = out.join(name);
        std::fs::write(&p, text).map_err(|e| Error::io(&p, e))
    };
    write("quant.csv", &csv)?;
    write("quant.md", &md)?;
    write("quant_histogram.csv", &hist)?;
    write("quant_stages.txt", &stages.to_string())?;
    let finite = |v: f64| if v.is_finite() { v } else { f64::NAN };
    let series = vec![
        Series {
            label: "PSNR vs float".into(),
            color: PALETTE[1],
            points: results
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, finite(r.psnr_vs_float)))
                .collect(),
        },
        Series {
            label: "PSNR vs canonical".into(),
            color: PALETTE[2],
            points: results
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, finite(r.psnr_vs_canonical)))
                .collect(),
        },
    ];
    line_plot(
        "CAT output PSNR by quantization variant (# as in quant.md)",
        "variant #",
        "PSNR (dB)",
        &series,
        false,
        560,
        320,
    )
    .save(&out.join("quant.png"))?;
    let series = vec![
        Series {
            label: "reloc global".into(),
            color: PALETTE[1],
            points: results
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, r.reloc_global_tracked))
                .collect(),
        },
        Series {
            label: "reloc local_global".into(),
            color: PALETTE[2],
            points: results
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, r.reloc_local_global_tracked))
                .collect(),
        },
        Series {
            label: "VO global".into(),
            color: PALETTE[3],
            points: results
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64, r.vo_tracked))
                .collect(),
        },
    ];
    line_plot(
        "frames tracked by quantization variant",
        "variant #",
        "frames tracked (%)",
        &series,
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
        Study::Speed(a) => crate::speed::run(a),
    }
}
