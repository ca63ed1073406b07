//! `host-sim demo`: the paper's claim on data the project makes itself. Renders a scene
//! the shipped CAT never saw under every illumination condition, runs visual odometry and
//! relocalization (against a map made in the canonical condition) without the CAT, with
//! affine brightness compensation, with the float CAT and with the int8 CAT, and writes
//! the paper's Tables I and II, plots and a `report.md`.
//!
//! With `--dataset-root ROOT --kind ethl|vkitti|kitti` the same runs, tables, plots and
//! report cover every sequence and condition of a dataset root instead (found and checked
//! as `host-sim tables` does, see [`crate::tables`]); the tables then have a sequence
//! column and the plots are named `SEQ_...`.

use crate::convert::parse_size;
use crate::data::spec::{DatasetKind, DatasetSpec};
use crate::metrics::errors_along_path;
use crate::report::plot::{image_panel, line_plot, Series, PALETTE};
use crate::synth::{synthesize, Condition, SynthConfig};
use crate::tables::{
    discover, evaluate_plans, format_tables, load_cats, parse_kind, write_tables, Evaluation,
    RootOptions, RunOptions, SequencePlan, Variant,
};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `host-sim demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct DemoArgs {
    /// Folder where the rendered scene is cached between runs.
    #[arg(long, default_value = "data/demo")]
    pub data: PathBuf,
    /// Report folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// CAT model: a folder with `model.catf` and `model.cat8` (the shipped micro CAT by
    /// default), or one `.catf` or `.cat8` file.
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
    /// Evaluate the sequences of this dataset root instead of the rendered scene.
    #[arg(long, requires = "kind")]
    pub dataset_root: Option<PathBuf>,
    /// Layout of --dataset-root: ethl, vkitti or kitti.
    #[arg(long, value_parser = parse_kind, requires = "dataset_root")]
    pub kind: Option<DatasetKind>,
    /// With --dataset-root: which sequences and conditions, and how.
    #[command(flatten)]
    pub root: RootOptions,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The conditions the demo evaluates (the canonical one first).
pub const CONDITIONS: [&str; 5] = ["static", "local", "global", "local_global", "flashlight"];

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

/// Runs the whole demo.
///
/// # Errors
/// Rendering, loading, model or output errors, naming the file; `--dataset-root` without
/// `--kind` or the other way round.
pub fn run_demo(args: &DemoArgs) -> Result<Evaluation> {
    let start = Instant::now();
    let (cats, notes) = load_cats(&args.model)?;
    for n in &notes {
        println!("note: {n}");
    }
    let size = cats.first().map_or(args.size, |(_, c)| c.size());
    let (plans, labelled) = match (&args.dataset_root, args.kind) {
        (None, None) => {
            let scene_dir = ensure_rendered(
                &args.data,
                args.scene,
                args.seed,
                args.frames,
                args.render_size,
                args.quiet,
            )?;
            let conditions = CONDITIONS
                .iter()
                .map(|c| (c.to_string(), DatasetSpec::Tum(scene_dir.join(c))))
                .collect();
            let name = format!("scene_{:02}", args.scene);
            (
                vec![SequencePlan::new(&name, conditions, CONDITIONS[0], None)],
                false,
            )
        }
        (Some(root), Some(kind)) => {
            let plans = discover(root, kind, &args.root)?;
            for n in plans.iter().flat_map(|p| &p.notes) {
                println!("note: {n}");
            }
            (plans, true)
        }
        _ => return Err(Error::Usage("--dataset-root and --kind go together".into())),
    };
    let variants = Variant::columns(true, &cats);
    let opts = RunOptions {
        variants: &variants,
        cats: &cats,
        size,
        segments: args.root.segments.as_deref(),
        runs: args.out.join("runs"),
        bars: false,
    };
    let quiet = args.quiet;
    let result = evaluate_plans(
        &plans,
        &opts,
        labelled,
        notes,
        start,
        |seq, cond, v, cell| {
            if quiet {
                return;
            }
            let prefix = if labelled {
                format!("{seq} ")
            } else {
                String::new()
            };
            let vo = &cell.vo.metrics;
            println!(
                "{prefix}{cond:>12} {:>11}: VO {:6.2} % tracked, {:>6} % dist | reloc {}",
                v.name(),
                vo.tracked_percent,
                vo.trans_err_percent
                    .map_or("n/a".into(), |t| format!("{t:.2}")),
                cell.reloc.as_ref().map_or("n/a".into(), |r| format!(
                    "{:6.2} % tracked",
                    r.metrics.tracked_percent
                ))
            );
        },
    )?;
    write_report(args, &result, size)?;
    Ok(result)
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Trajectories from above and errors along the path of every variant for one condition and
/// task (`dir(variant)`: the run folders), as three PNGs `OUT/{name}_top.png`, `_trans.png`, `_rot.png`.
fn write_figures(
    out: &Path,
    dir: impl Fn(Variant) -> PathBuf,
    name: &str,
    title: &str,
    variants: &[Variant],
    tracked: &[usize],
) -> Result<()> {
    let gt = crate::data::trajectory::read_tum(&dir(variants[0]).join("groundtruth.txt"))?;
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
    for (k, &v) in variants.iter().enumerate() {
        // A run that tracked nothing has a trajectory file with no poses.
        let est = if tracked[k] > 0 {
            crate::data::trajectory::read_tum(&dir(v).join("trajectory.txt"))?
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
    line_plot(
        &format!("{title}: trajectory from above"),
        "x (m)",
        "y (m)",
        &top,
        true,
        520,
        420,
    )
    .save(&out.join(format!("{name}_top.png")))?;
    line_plot(
        &format!("{title}: translation error"),
        "distance travelled (m)",
        "error (m)",
        &terr,
        false,
        520,
        300,
    )
    .save(&out.join(format!("{name}_trans.png")))?;
    line_plot(
        &format!("{title}: rotation error"),
        "distance travelled (m)",
        "error (deg)",
        &rerr,
        false,
        520,
        300,
    )
    .save(&out.join(format!("{name}_rot.png")))
}

fn write_report(args: &DemoArgs, result: &Evaluation, size: (usize, usize)) -> Result<()> {
    let out = &args.out;
    let t = format_tables(result);
    write_tables(out, &t)?;
    // Figures for every sequence, condition and task; images per sequence.
    let mut figures = Vec::new();
    let mut panels = Vec::new();
    for s in &result.sequences {
        let (prefix, title, runs) = if result.labelled {
            (
                format!("{}_", s.name),
                format!("{} ", s.name),
                out.join("runs").join(&s.name),
            )
        } else {
            (String::new(), String::new(), out.join("runs"))
        };
        for (cond, row) in s.conditions.iter().zip(&s.cells) {
            for task in ["vo", "reloc"] {
                let tracked: Option<Vec<usize>> = row
                    .iter()
                    .map(|c| {
                        if task == "vo" {
                            Some(&c.vo)
                        } else {
                            c.reloc.as_ref()
                        }
                        .map(|r| r.metrics.frames_tracked)
                    })
                    .collect();
                let Some(tracked) = tracked else { continue };
                let name = format!("{prefix}{task}_{cond}");
                write_figures(
                    out,
                    |v| runs.join(v.slug()).join(cond).join(task),
                    &name,
                    &format!("{title}{task} {cond}"),
                    &result.variants,
                    &tracked,
                )?;
                figures.push(name);
            }
        }
        let mut columns = vec!["input"];
        columns.extend(
            result
                .variants
                .iter()
                .filter(|v| v.is_cat())
                .map(|v| v.name()),
        );
        if s.canonical.is_some() {
            columns.push("canonical target");
        }
        let file = format!("{prefix}cat_panel.png");
        image_panel(&columns, &s.panel).save(&out.join(&file))?;
        panels.push((s.name.clone(), file));
    }

    let mut md = String::from("# CAT demo report\n\n");
    let segments: Vec<f64> = match (&args.root.segments, args.kind) {
        (Some(s), _) => s.clone(),
        (None, Some(kind)) => kind.segments().to_vec(),
        (None, None) => crate::metrics::ETHL_SEGMENTS_M.to_vec(),
    };
    match (&args.dataset_root, args.kind) {
        (Some(root), Some(kind)) => {
            let _ = writeln!(
                md,
                "Every sequence and condition found under `{}` ({}), with the model in `{}`; \
                 tracking at {}x{}. Total time {:.0} s.\n",
                root.display(),
                kind.name(),
                args.model.display(),
                size.0,
                size.1,
                result.seconds
            );
        }
        _ => {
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
        }
    }
    let _ = writeln!(
        md,
        "Frames tracked: frames that passed the tracker's quality test. Errors: KITTI-style segment errors over {} m (n/a when no segment has both ends tracked). Best in bold.\n",
        segments
            .iter()
            .map(f64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    );
    md += &t.vo_md;
    md += "\n";
    md += &t.reloc_md;
    md += "\nCSV: [table1_vo.csv](table1_vo.csv), [table2_reloc.csv](table2_reloc.csv). Per-run trajectories, `frames.csv` and `metrics.json` are under `runs/`.\n\n";
    md += "## Images\n\n";
    for (seq, file) in &panels {
        if result.labelled {
            let _ = write!(md, "### {seq}\n\n");
        }
        let _ = write!(
            md,
            "![input, CAT outputs and canonical target per condition]({file})\n\n"
        );
    }
    md += "## Figures\n\n";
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
    let t = format_tables(&r);
    println!("\n{}\n{}", t.vo_md, t.reloc_md);
    println!(
        "report: {} ({:.0} s in all)",
        args.out.join("report.md").display(),
        r.seconds
    );
    Ok(())
}
