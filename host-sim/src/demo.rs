//! `host-sim demo`: the paper's claim on data the project makes itself. Renders a scene
//! the shipped CAT never saw under every illumination condition, runs visual odometry and
//! relocalization (against a map made in the canonical condition) without the CAT, with
//! affine brightness compensation, with the float CAT and with the int8 CAT, and writes
//! the paper's Tables I and II, plots and a `report.md`.

use crate::cat::{Cat, Precision};
use crate::convert::parse_size;
use crate::data::image::GrayImage;
use crate::metrics::errors_along_path;
use crate::reloc::{build_map, run_reloc};
use crate::report::plot::{image_panel, line_plot, Series, PALETTE};
use crate::synth::{synthesize, Condition, SynthConfig};
use crate::vo::{run_vo, write_run, LoadedSequence, RunSummary, SequenceArgs};
use crate::{Error, Result};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tracker_core::{Config, Gray};

/// Options of `host-sim demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct DemoArgs {
    /// Folder where the rendered scene is cached between runs.
    #[arg(long, default_value = "data/demo")]
    pub data: PathBuf,
    /// Report folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Model folder with `model.catf` and `model.cat8` (the shipped micro CAT by default).
    #[arg(long, default_value = "models/micro")]
    pub model: PathBuf,
    /// Scene index to render (the shipped model was trained on scenes 0-3 of seed 1).
    #[arg(long, default_value_t = 5)]
    pub scene: usize,
    /// Seed of the synthetic dataset.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Frames of the sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Rendered size (the working size is the model's input size).
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    pub render_size: (usize, usize),
    /// Working size when no model is given (otherwise the model's input size).
    #[arg(long, default_value = "128x96", value_parser = parse_size)]
    pub size: (usize, usize),
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The conditions the demo evaluates (the canonical one first).
pub const CONDITIONS: [&str; 5] = ["static", "local", "global", "local_global", "flashlight"];

/// One way of feeding frames to the tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The frames as they are.
    Plain,
    /// The frames with per-frame affine brightness estimation.
    Affine,
    /// The float CAT's output.
    FloatCat,
    /// The int8 CAT's output.
    Int8Cat,
}

impl Variant {
    /// Column name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Plain => "without CAT",
            Variant::Affine => "affine",
            Variant::FloatCat => "float CAT",
            Variant::Int8Cat => "int8 CAT",
        }
    }

    fn slug(self) -> &'static str {
        match self {
            Variant::Plain => "plain",
            Variant::Affine => "affine",
            Variant::FloatCat => "cat-float",
            Variant::Int8Cat => "cat-int8",
        }
    }
}

/// Results of one variant on one condition.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Visual odometry.
    pub vo: RunSummary,
    /// Relocalization against the canonical map.
    pub reloc: RunSummary,
}

/// The full result grid: `cells[condition][variant]`.
pub struct DemoResult {
    /// Variants evaluated.
    pub variants: Vec<Variant>,
    /// Conditions evaluated.
    pub conditions: Vec<String>,
    /// Results.
    pub cells: Vec<Vec<Cell>>,
    /// Seconds of the whole run.
    pub seconds: f64,
}

/// Renders scene `scene` of `seed` (every demo condition) under `data` unless a complete
/// render with the same parameters is already there; returns the scene folder.
///
/// # Errors
/// Rendering and I/O errors.
pub fn ensure_rendered(
    data: &Path,
    scene: usize,
    seed: u64,
    frames: usize,
    size: (usize, usize),
    quiet: bool,
) -> Result<PathBuf> {
    let scene_dir = data.join(format!("scene_{scene:02}"));
    let marker = scene_dir.join(".demo-complete");
    let key = format!(
        "seed {seed} scene {scene} frames {frames} size {}x{}\n",
        size.0, size.1
    );
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(key.as_str()) {
        return Ok(scene_dir);
    }
    let conditions = CONDITIONS
        .iter()
        .map(|c| Condition::parse(c))
        .collect::<Result<Vec<_>>>()?;
    let summary = synthesize(&SynthConfig {
        out: data.to_path_buf(),
        scenes: 1,
        first_scene: scene,
        frames,
        width: size.0,
        height: size.1,
        seed,
        conditions,
        depth_noise: false,
        quiet,
    })?;
    println!(
        "rendered scene {scene} ({frames} frames x {} conditions) in {:.1} s",
        CONDITIONS.len(),
        summary.seconds
    );
    std::fs::write(&marker, key).map_err(|e| Error::io(&marker, e))?;
    Ok(scene_dir)
}

/// The gray images a variant tracks, for every frame of `seq`.
pub(crate) fn variant_grays(
    seq: &LoadedSequence,
    variant: Variant,
    cats: &[(Variant, Cat)],
) -> Result<Vec<GrayImage>> {
    match cats.iter().find(|(v, _)| *v == variant) {
        None => Ok(seq.frames.iter().map(|f| f.gray.clone()).collect()),
        Some((_, cat)) => seq.frames.par_iter().map(|f| cat.apply(&f.rgb)).collect(),
    }
}

fn config_for(variant: Variant) -> Config {
    let mut cfg = Config::ethl();
    cfg.align.affine = variant == Variant::Affine;
    cfg
}

/// Runs the whole demo.
///
/// # Errors
/// Rendering, loading, model or output errors, naming the file.
pub fn run_demo(args: &DemoArgs) -> Result<DemoResult> {
    let start = Instant::now();
    let mut cats = Vec::new();
    for (variant, precision) in [
        (Variant::FloatCat, Precision::Float),
        (Variant::Int8Cat, Precision::Int8),
    ] {
        match Cat::load(&args.model, precision) {
            Ok(c) => cats.push((variant, c)),
            Err(e) => println!("note: {} skipped: {e}", variant.name()),
        }
    }
    let size = cats.first().map_or(args.size, |(_, c)| c.size());
    let scene_dir = ensure_rendered(
        &args.data,
        args.scene,
        args.seed,
        args.frames,
        args.render_size,
        args.quiet,
    )?;
    let mut variants = vec![Variant::Plain, Variant::Affine];
    variants.extend(cats.iter().map(|(v, _)| *v));
    let load = |cond: &str| {
        LoadedSequence::load(&SequenceArgs {
            dataset: scene_dir.join(cond).display().to_string(),
            camera: None,
            size,
            max_frames: None,
            quiet: true,
        })
    };
    let canonical = load(CONDITIONS[0])?;
    let segments = crate::metrics::ETHL_SEGMENTS_M;
    // One map per variant, made in the canonical condition from that variant's images.
    let mut maps = Vec::new();
    for &v in &variants {
        let grays = variant_grays(&canonical, v, &cats)?;
        let (bytes, _) = build_map(
            &canonical,
            config_for(v),
            |i| Gray::U8(&grays[i].data),
            true,
        )?;
        maps.push(bytes);
    }
    let mut cells = Vec::new();
    let mut panel_rows = Vec::new();
    for cond in CONDITIONS {
        let seq = load(cond)?;
        let mut row = Vec::new();
        let mut panel = vec![seq.frames[seq.frames.len() / 2].gray.clone()];
        for (k, &v) in variants.iter().enumerate() {
            let grays = variant_grays(&seq, v, &cats)?;
            if matches!(v, Variant::FloatCat | Variant::Int8Cat) {
                panel.push(grays[grays.len() / 2].clone());
            }
            let dir = args.out.join("runs").join(v.slug()).join(cond);
            let cfg = config_for(v);
            let vo = run_vo(&seq, cfg, |i| Gray::U8(&grays[i].data), true, |_| Ok(()))?;
            let vo = write_run(
                &dir.join("vo"),
                &format!("vo {} {cond}", v.name()),
                &seq,
                &vo,
                &segments,
            )?;
            let map_path = dir.join("map");
            let (rl, _) = run_reloc(
                &seq,
                &map_path,
                &maps[k],
                cfg,
                |i| Gray::U8(&grays[i].data),
                true,
            )?;
            let reloc = write_run(
                &dir.join("reloc"),
                &format!("reloc {} {cond}", v.name()),
                &seq,
                &rl,
                &segments,
            )?;
            if !args.quiet {
                println!(
                    "{cond:>12} {:>11}: VO {:6.2} % tracked, {:>6} % dist | reloc {:6.2} % tracked",
                    v.name(),
                    vo.metrics.tracked_percent,
                    vo.metrics
                        .trans_err_percent
                        .map_or("n/a".into(), |t| format!("{t:.2}")),
                    reloc.metrics.tracked_percent
                );
            }
            row.push(Cell { vo, reloc });
        }
        panel.push(canonical.frames[canonical.frames.len() / 2].gray.clone());
        panel_rows.push((cond.to_string(), panel));
        cells.push(row);
    }
    let result = DemoResult {
        variants,
        conditions: CONDITIONS.iter().map(|c| c.to_string()).collect(),
        cells,
        seconds: start.elapsed().as_secs_f64(),
    };
    write_report(args, &result, &panel_rows)?;
    Ok(result)
}

fn fmt_opt(v: Option<f64>, scale: f64) -> String {
    v.map_or("n/a".into(), |v| format!("{:.2}", v * scale))
}

/// A table column: CSV name, value, display scale, and whether higher is better.
type Metric = (&'static str, fn(&RunSummary) -> Option<f64>, f64, bool);

/// The three metric columns of a table: frames tracked (higher is better) and the two
/// errors (lower is better), for one task.
fn table(
    result: &DemoResult,
    pick: impl Fn(&Cell) -> &RunSummary,
    title: &str,
) -> (String, String) {
    let vs = &result.variants;
    let mut md = format!("### {title}\n\n| condition |");
    let mut csv = String::from("condition,metric");
    for group in [
        "frames tracked (%)",
        "trans. err. (% dist.)",
        "rot. err. (1e-2 deg/m)",
    ] {
        for v in vs {
            let _ = write!(md, " {group}: {} |", v.name());
        }
    }
    for v in vs {
        let _ = write!(csv, ",{}", v.name());
    }
    csv.push('\n');
    md += "\n|---|";
    md += &"---|".repeat(3 * vs.len());
    md.push('\n');
    for (cond, row) in result.conditions.iter().zip(&result.cells) {
        let _ = write!(md, "| {cond} |");
        let metrics: [Metric; 3] = [
            (
                "tracked_percent",
                |s| Some(s.metrics.tracked_percent),
                1.0,
                true,
            ),
            (
                "trans_err_percent",
                |s| s.metrics.trans_err_percent,
                1.0,
                false,
            ),
            (
                "rot_err_1e-2_deg_per_m",
                |s| s.metrics.rot_err_deg_per_m,
                100.0,
                false,
            ),
        ];
        for (name, get, scale, higher) in &metrics {
            let vals: Vec<Option<f64>> = row.iter().map(|c| get(pick(c))).collect();
            let best = vals
                .iter()
                .flatten()
                .copied()
                .fold(None, |b: Option<f64>, v| {
                    Some(b.map_or(v, |b| if *higher { b.max(v) } else { b.min(v) }))
                });
            let _ = write!(csv, "{cond},{name}");
            for v in &vals {
                let s = fmt_opt(*v, *scale);
                let is_best = v.is_some() && *v == best;
                let _ = write!(
                    md,
                    " {} |",
                    if is_best {
                        format!("**{s}**")
                    } else {
                        s.clone()
                    }
                );
                let _ = write!(
                    csv,
                    ",{}",
                    v.map_or(String::new(), |v| format!("{}", v * scale))
                );
            }
            csv.push('\n');
        }
        md.push('\n');
    }
    (md, csv)
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn write_report(
    args: &DemoArgs,
    result: &DemoResult,
    panel_rows: &[(String, Vec<GrayImage>)],
) -> Result<()> {
    let out = &args.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let (vo_md, vo_csv) = table(result, |c| &c.vo, "Table I: visual odometry");
    let (rl_md, rl_csv) = table(
        result,
        |c| &c.reloc,
        "Table II: relocalization against a map made in `static`",
    );
    write_file(&out.join("table1_vo.md"), &vo_md)?;
    write_file(&out.join("table1_vo.csv"), &vo_csv)?;
    write_file(&out.join("table2_reloc.md"), &rl_md)?;
    write_file(&out.join("table2_reloc.csv"), &rl_csv)?;

    // Figures: trajectories from above and errors along the path, for every condition.
    let mut figures = Vec::new();
    for (ci, cond) in result.conditions.iter().enumerate() {
        for task in ["vo", "reloc"] {
            let dir = |v: Variant| out.join("runs").join(v.slug()).join(cond).join(task);
            let gt = crate::data::trajectory::read_tum(
                &dir(result.variants[0]).join("groundtruth.txt"),
            )?;
            let mut top = vec![Series {
                label: "ground truth".into(),
                color: PALETTE[0],
                points: gt
                    .iter()
                    .map(|s| (s.pose.translation.x, s.pose.translation.y))
                    .collect(),
            }];
            let mut terr = Vec::new();
            let mut rerr = Vec::new();
            for (k, &v) in result.variants.iter().enumerate() {
                let est_path = dir(v).join("trajectory.txt");
                let cell = &result.cells[ci][k];
                let tracked = if task == "vo" { &cell.vo } else { &cell.reloc }
                    .metrics
                    .frames_tracked;
                // A run that tracked nothing has a trajectory file with no poses.
                let est = if tracked > 0 {
                    crate::data::trajectory::read_tum(&est_path)?
                } else {
                    Vec::new()
                };
                let color = PALETTE[(k + 1) % PALETTE.len()];
                top.push(Series {
                    label: v.name().into(),
                    color,
                    points: est
                        .iter()
                        .map(|s| (s.pose.translation.x, s.pose.translation.y))
                        .collect(),
                });
                let along = if est.is_empty() {
                    Vec::new()
                } else {
                    errors_along_path(&gt, &est, 0.02)?
                };
                terr.push(Series {
                    label: v.name().into(),
                    color,
                    points: along
                        .iter()
                        .map(|e| (e.distance_m, e.trans_err_m))
                        .collect(),
                });
                rerr.push(Series {
                    label: v.name().into(),
                    color,
                    points: along
                        .iter()
                        .map(|e| (e.distance_m, e.rot_err_deg))
                        .collect(),
                });
            }
            let name = format!("{task}_{cond}");
            line_plot(
                &format!("{task} {cond}: trajectory from above"),
                "x (m)",
                "y (m)",
                &top,
                true,
                520,
                420,
            )
            .save(&out.join(format!("{name}_top.png")))?;
            line_plot(
                &format!("{task} {cond}: translation error"),
                "distance travelled (m)",
                "error (m)",
                &terr,
                false,
                520,
                300,
            )
            .save(&out.join(format!("{name}_trans.png")))?;
            line_plot(
                &format!("{task} {cond}: rotation error"),
                "distance travelled (m)",
                "error (deg)",
                &rerr,
                false,
                520,
                300,
            )
            .save(&out.join(format!("{name}_rot.png")))?;
            figures.push(name);
        }
    }
    let mut columns = vec!["input"];
    columns.extend(
        result
            .variants
            .iter()
            .filter(|v| matches!(v, Variant::FloatCat | Variant::Int8Cat))
            .map(|v| v.name()),
    );
    columns.push("canonical target");
    image_panel(&columns, panel_rows).save(&out.join("cat_panel.png"))?;

    let mut md = String::from("# CAT demo report\n\n");
    let _ = writeln!(
        md,
        "Scene {} of seed {} ({} frames), rendered by `host-sim synth` and never seen by the model in `{}`; \
         tracking at the model's working size. Total time {:.0} s.\n",
        args.scene,
        args.seed,
        args.frames,
        args.model.display(),
        result.seconds
    );
    md += "Frames tracked: frames that passed the tracker's quality test. Errors: KITTI-style segment errors over 0.25, 0.5, 1, 2, 3 m (n/a when no segment has both ends tracked). Best in bold.\n\n";
    md += &vo_md;
    md += "\n";
    md += &rl_md;
    md += "\nCSV: [table1_vo.csv](table1_vo.csv), [table2_reloc.csv](table2_reloc.csv). Per-run trajectories, `frames.csv` and `metrics.json` are under `runs/`.\n\n";
    md += "## Images\n\n![input, CAT outputs and canonical target per condition](cat_panel.png)\n\n## Figures\n\n";
    for f in &figures {
        let _ = writeln!(
            md,
            "### {f}\n\n![]({f}_top.png) ![]({f}_trans.png) ![]({f}_rot.png)\n"
        );
    }
    write_file(&out.join("report.md"), &md)
}

/// Runs `host-sim demo` and prints the tables.
///
/// # Errors
/// As [`run_demo`].
pub fn run(args: &DemoArgs) -> Result<()> {
    let r = run_demo(args)?;
    let (vo, _) = table(&r, |c| &c.vo, "Table I: visual odometry");
    let (rl, _) = table(
        &r,
        |c| &c.reloc,
        "Table II: relocalization against a map made in `static`",
    );
    println!("\n{vo}\n{rl}");
    println!(
        "report: {} ({:.0} s in all)",
        args.out.join("report.md").display(),
        r.seconds
    );
    Ok(())
}
