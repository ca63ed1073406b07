//! The demo's report: the tables, per sequence a panel of CAT outputs, and per condition
//! and task the trajectories from above and the errors along the path of every variant,
//! in `OUT/report.md` with its PNGs.

use super::plot::{image_panel, line_plot, Series, PALETTE};
use super::tables::{format_tables, write_tables};
use crate::data::trajectory::{read_tum, Stamped};
use crate::eval::dataset::{Evaluation, Task};
use crate::eval::errors_along_path;
use crate::pipeline::Variant;
use crate::runs::{GROUNDTRUTH_FILE, TRAJECTORY_FILE};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use tracker_core::Config;

/// What the report says about its data beyond the evaluation.
#[derive(Clone, Debug)]
pub struct ReportContext {
    /// The first paragraph: what was evaluated, with which model, how long it took.
    pub source: String,
    /// The segment lengths of the errors (m).
    pub segments: Vec<f64>,
}

/// What a column of the tables is, for the report.
fn column_text(v: Variant) -> String {
    match v {
        Variant::Plain => "without CAT: the frames as they are".into(),
        Variant::Affine => {
            "affine: the frames, with the tracker estimating a brightness gain and bias per frame"
                .into()
        }
        Variant::FloatCat => {
            "float CAT: the float model's output (cat-int8's f32 reference)".into()
        }
        Variant::Int8Cat => {
            let caps = Config::embedded().select.max_points;
            let levels = Config::embedded().levels;
            format!(
                "int8 CAT: the board's pipeline, the int8 model run by the firmware's engine and, \
                 on indoor RGB-D data, tracked with the firmware's preset `Config::embedded()` \
                 (the ETHL settings with at most {} points on levels 0 to {}; the other columns \
                 use the dataset's preset)",
                caps[..levels]
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                levels - 1
            )
        }
    }
}

/// A series of points of every pose of `poses`.
fn series(label: &str, color: [u8; 3], points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.into(),
        color,
        points,
    }
}

fn from_above(poses: &[Stamped]) -> Vec<(f64, f64)> {
    poses
        .iter()
        .map(|s| (s.pose.translation.x, s.pose.translation.y))
        .collect()
}

/// Trajectories from above and errors along the path of every variant for one condition
/// and task (`dir(variant)`: the run folders), as three PNGs `OUT/{name}_top.png`,
/// `_trans.png`, `_rot.png`. `tracked[k]`: frames variant `k` tracked.
fn write_figures(
    out: &Path,
    dir: impl Fn(Variant) -> PathBuf,
    name: &str,
    title: &str,
    variants: &[Variant],
    tracked: &[usize],
) -> Result<()> {
    let gt = read_tum(&dir(variants[0]).join(GROUNDTRUTH_FILE))?;
    let mut top = vec![series("ground truth", PALETTE[0], from_above(&gt))];
    let (mut terr, mut rerr) = (Vec::new(), Vec::new());
    for (k, &v) in variants.iter().enumerate() {
        // A run that tracked nothing has a trajectory file with no poses.
        let est = if tracked[k] > 0 {
            read_tum(&dir(v).join(TRAJECTORY_FILE))?
        } else {
            Vec::new()
        };
        let color = PALETTE[(k + 1) % PALETTE.len()];
        top.push(series(v.name(), color, from_above(&est)));
        let along = if est.is_empty() {
            Vec::new()
        } else {
            errors_along_path(&gt, &est, 0.02)?
        };
        let points = |f: fn(&crate::eval::PathError) -> f64| {
            along.iter().map(|e| (e.distance_m, f(e))).collect()
        };
        terr.push(series(v.name(), color, points(|e| e.trans_err_m)));
        rerr.push(series(v.name(), color, points(|e| e.rot_err_deg)));
    }
    let plot = |what: &str, x: &str, y: &str, s: &[Series], equal: bool, h: usize, file: &str| {
        line_plot(&format!("{title}: {what}"), x, y, s, equal, 520, h)
            .save(&out.join(format!("{name}_{file}.png")))
    };
    plot(
        "trajectory from above",
        "x (m)",
        "y (m)",
        &top,
        true,
        420,
        "top",
    )?;
    plot(
        "translation error",
        "distance travelled (m)",
        "error (m)",
        &terr,
        false,
        300,
        "trans",
    )?;
    plot(
        "rotation error",
        "distance travelled (m)",
        "error (deg)",
        &rerr,
        false,
        300,
        "rot",
    )
}

/// Writes the tables, figures, panels and `report.md` of `eval` into `out` (the runs are
/// under `out/runs`); returns the report's path.
///
/// # Errors
/// I/O errors naming the file; unreadable run trajectories.
pub fn write_report(out: &Path, eval: &Evaluation, ctx: &ReportContext) -> Result<PathBuf> {
    let t = format_tables(eval);
    write_tables(out, &t)?;
    let mut figures = Vec::new();
    let mut panels = Vec::new();
    for s in &eval.sequences {
        let (prefix, title, runs) = if eval.labelled {
            (
                format!("{}_", s.name),
                format!("{} ", s.name),
                out.join("runs").join(&s.name),
            )
        } else {
            (String::new(), String::new(), out.join("runs"))
        };
        for (cond, row) in s.conditions.iter().zip(&s.cells) {
            for task in Task::ALL {
                let tracked: Option<Vec<usize>> = row
                    .iter()
                    .map(|c| c.get(task).map(|r| r.metrics.frames_tracked))
                    .collect();
                let Some(tracked) = tracked else { continue };
                let name = format!("{prefix}{}_{cond}", task.name());
                write_figures(
                    out,
                    |v| runs.join(v.slug()).join(cond).join(task.name()),
                    &name,
                    &format!("{title}{} {cond}", task.name()),
                    &eval.variants,
                    &tracked,
                )?;
                figures.push(name);
            }
        }
        let mut columns = vec!["input"];
        columns.extend(
            eval.variants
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
    let _ = writeln!(md, "{}\n", ctx.source);
    md += "Columns:\n\n";
    for v in &eval.variants {
        let _ = writeln!(md, "- {}.", column_text(*v));
    }
    let _ = writeln!(
        md,
        "\nFrames tracked: frames that passed the tracker's quality test. Errors: KITTI-style segment errors over {} m (n/a when no segment has both ends tracked). Best in bold.\n",
        ctx.segments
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
        if eval.labelled {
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
    let path = out.join("report.md");
    std::fs::write(&path, md).map_err(|e| Error::io(&path, e))?;
    Ok(path)
}
