//! The demo's report: the tables (with several sequences, their mean and worst rows first
//! and the verdicts on the worst), the paper's published ETHL/syn1 rows beside the demo's,
//! per sequence a panel of CAT outputs, and per condition and task the trajectories from
//! above with the keyframes and each variant's per-frame error against ground truth with
//! its lost frames marked, in `OUT/report.md` with its PNGs.

use super::paper::{rows as paper_rows, TABLE_I, TABLE_II};
use super::plot::{image_panel, line_plot, Series, PALETTE};
use super::tables::{format_rows, format_tables, rows, write_tables, TableRow, METRICS, WORST};
use crate::data::trajectory::{read_tum, Stamped};
use crate::eval::dataset::{Evaluation, Task};
use crate::eval::errors_along_path;
use crate::eval::run::{shown, RunReport};
use crate::pipeline::Variant;
use crate::runs::{GROUNDTRUTH_FILE, KEYFRAMES_FILE, TRAJECTORY_FILE};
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
    /// The duration of each step before the report (`name 1.2 s, ...`).
    pub steps: String,
    /// Whether the int8 CAT ran at the model's input size with the firmware's preset (the
    /// board's pipeline), not at a whole multiple of it.
    pub board: bool,
}

/// The int8 CAT at a working size larger than the model's, for the report.
const SCALED_INT8: &str = "the int8 model run by the firmware's engine on the frame averaged \
     down to its input size, its output carried up to the working size by a guided filter \
     and tracked with the dataset's preset (the board runs the model's size and its own preset)";

/// What a column of the tables is, for the report (`board`: [`ReportContext::board`]).
fn column_text(v: Variant, board: bool) -> String {
    match v {
        Variant::Plain => "without CAT: the frames as they are".into(),
        Variant::Affine => {
            "affine: the frames, with the tracker estimating a brightness gain and bias per frame"
                .into()
        }
        Variant::FloatCat => {
            "float CAT: the float model's output (cat-int8's f32 reference)".into()
        }
        Variant::Int8Cat if !board => format!("int8 CAT: {SCALED_INT8}"),
        Variant::Int8CatAffine if !board => format!(
            "int8 CAT + affine: {SCALED_INT8}, with the tracker estimating a brightness gain \
             and bias per frame on the CAT's output"
        ),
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
        Variant::FloatCatAffine => {
            "float CAT + affine: the float model's output, with the tracker estimating a \
             brightness gain and bias per frame"
                .into()
        }
        Variant::Int8CatAffine => {
            "int8 CAT + affine: the board's pipeline with the tracker estimating a brightness \
             gain and bias per frame on the CAT's output (`align.affine` on)"
                .into()
        }
    }
}

fn from_above(poses: &[Stamped]) -> Vec<(f64, f64)> {
    poses
        .iter()
        .map(|s| (s.pose.translation.x, s.pose.translation.y))
        .collect()
}

/// Reads a TUM file that may hold no pose (a run that tracked nothing).
fn read_poses(path: &Path) -> Result<Vec<Stamped>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    if text
        .lines()
        .all(|l| l.trim().is_empty() || l.starts_with('#'))
    {
        Ok(Vec::new())
    } else {
        read_tum(path)
    }
}

/// Trajectories from above (with each variant's keyframes as squares) and each variant's
/// per-frame error against ground truth (lost frames ticked under the plot) for one
/// condition and task (`dir(variant)`: the run folders; `reports[k]`: variant `k`'s run),
/// as three PNGs `OUT/{name}_top.png`, `_trans.png`, `_rot.png`.
fn write_figures(
    out: &Path,
    dir: impl Fn(Variant) -> PathBuf,
    name: &str,
    title: &str,
    variants: &[Variant],
    reports: &[&RunReport],
) -> Result<()> {
    let gt = read_tum(&dir(variants[0]).join(GROUNDTRUTH_FILE))?;
    let mut top = vec![Series::line("ground truth", PALETTE[0], from_above(&gt))];
    let mut keyframes = Vec::new();
    let (mut terr, mut rerr) = (Vec::new(), Vec::new());
    for (k, (&v, r)) in variants.iter().zip(reports).enumerate() {
        let est = read_poses(&dir(v).join(TRAJECTORY_FILE))?;
        let color = PALETTE[(k + 1) % PALETTE.len()];
        top.push(Series::line(v.name(), color, from_above(&est)));
        let mut kf = Series::line(
            &format!("{} keyframes", v.name()),
            color,
            from_above(&read_poses(&dir(v).join(KEYFRAMES_FILE))?),
        );
        kf.markers = true;
        keyframes.push(kf);
        let along = if est.is_empty() {
            Vec::new()
        } else {
            errors_along_path(&gt, &est, 0.02)?
        };
        // Per frame, the line broken where frames were lost.
        let points = |f: fn(&crate::eval::PathError) -> f64| {
            let mut p = Vec::new();
            for (i, e) in along.iter().enumerate() {
                if i > 0 && e.frame != along[i - 1].frame + 1 {
                    p.push((f64::NAN, f64::NAN));
                }
                p.push((e.frame as f64, f(e)));
            }
            p
        };
        let lost: Vec<f64> = r.lost_frames.iter().map(|l| l.frame as f64).collect();
        let mut t = Series::line(v.name(), color, points(|e| e.trans_err_m));
        t.marks = lost.clone();
        terr.push(t);
        let mut t = Series::line(v.name(), color, points(|e| e.rot_err_deg));
        t.marks = lost;
        rerr.push(t);
    }
    top.extend(keyframes);
    let plot = |what: &str, x: &str, y: &str, s: &[Series], equal: bool, h: usize, file: &str| {
        line_plot(&format!("{title}: {what}"), x, y, s, equal, 560, h)
            .save(&out.join(format!("{name}_{file}.png")))
    };
    plot(
        "from above, keyframes as squares",
        "x (m)",
        "y (m)",
        &top,
        true,
        460,
        "top",
    )?;
    plot(
        "position error against ground truth (ticks: lost)",
        "frame",
        "error (m)",
        &terr,
        false,
        320,
        "trans",
    )?;
    plot(
        "rotation error against ground truth (ticks: lost)",
        "frame",
        "error (deg)",
        &rerr,
        false,
        320,
        "rot",
    )
}

/// The index of the metric named `csv_name` in [`METRICS`].
fn metric(csv_name: &str) -> usize {
    METRICS
        .iter()
        .position(|m| m.csv_name == csv_name)
        .expect("a metric of the tables")
}

/// The rows the verdicts judge: the worst rows with several sequences, else the rows.
fn judged(all: &[TableRow]) -> Vec<&TableRow> {
    let worst: Vec<&TableRow> = all.iter().filter(|r| r.sequence == WORST).collect();
    if worst.is_empty() {
        all.iter().collect()
    } else {
        worst
    }
}

/// The verdicts on the project's targets, from the worst sequence, for the int8 CAT and,
/// where it has a column, the int8 CAT with the affine estimation: relocalization tracks
/// at least 95 % of frames under `local`, `global` and `local_global`; the VO error under
/// `global` is at most 1.5 times that in the canonical condition. Both by the paper's
/// figures (frames before the first loss, its translational error).
fn verdicts(eval: &Evaluation) -> Vec<String> {
    let judged: Vec<String> = [Variant::Int8Cat, Variant::Int8CatAffine]
        .into_iter()
        .filter_map(|v| {
            let k = eval.variants.iter().position(|&c| c == v)?;
            Some(verdicts_of(eval, k, v.name()))
        })
        .flatten()
        .collect();
    if judged.is_empty() {
        return vec!["no int8 CAT column: no verdict".into()];
    }
    judged
}

/// [`verdicts`] for the column `k`, named `name` in them.
fn verdicts_of(eval: &Evaluation, k: usize, name: &str) -> Vec<String> {
    let mut out = Vec::new();
    let reloc = rows(eval, Task::Reloc);
    let of = if reloc.iter().any(TableRow::is_summary) {
        "worst sequence"
    } else {
        "the sequence"
    };
    let (before, whole, within) = (
        metric("tracked_before_loss_percent"),
        metric("tracked_percent"),
        metric("within_gt_percent"),
    );
    for cond in ["local", "global", "local_global"] {
        let Some(r) = judged(&reloc).into_iter().find(|r| r.condition == cond) else {
            continue;
        };
        let v = r.values[before][k].unwrap_or(0.0);
        out.push(format!(
            "relocalization, {name}, `{cond}`: {v:.2} % of frames before the first loss ({of}; \
             target 95 %): **{}**; {} % tracked over the whole run, {} % within 5 cm / 3 deg \
             (each figure's own {of})",
            if v >= 95.0 { "met" } else { "not met" },
            shown(r.values[whole][k], 1.0),
            shown(r.values[within][k], 1.0),
        ));
    }
    let vo = rows(eval, Task::Vo);
    let err = metric("paper_trans_err_percent");
    let at = |seq: &str, cond: &str| {
        vo.iter()
            .find(|r| r.sequence == seq && r.condition == cond)
            .map(|r| r.values[err][k])
    };
    // Per sequence with both rows: global over canonical (`None`: no figure).
    let ratios: Vec<Option<f64>> = eval
        .sequences
        .iter()
        .filter_map(|s| {
            let (g, c) = (
                at(&s.name, "global")?,
                at(&s.name, s.canonical.as_deref()?)?,
            );
            Some(match (g, c) {
                (Some(g), Some(c)) if c > 0.0 => Some(g / c),
                _ => None,
            })
        })
        .collect();
    if !ratios.is_empty() {
        let worst = ratios
            .iter()
            .copied()
            .collect::<Option<Vec<f64>>>()
            .map(|r| r.into_iter().fold(0.0, f64::max));
        out.push(match worst {
            Some(w) => format!(
                "VO, {name}: the paper's translational error under `global` is {w:.2}x that in \
                 the canonical condition ({of}; target at most 1.5x): **{}**",
                if w <= 1.5 { "met" } else { "not met" }
            ),
            None => format!(
                "VO, {name}, `global` against the canonical condition: no figure in some \
                 sequence: **not met**"
            ),
        });
    }
    out
}

/// The paper's ETHL/syn1 rows of `task` beside the demo's (its worst rows with several
/// sequences), by the paper's figures; labelled as different data.
fn beside_the_paper(eval: &Evaluation, task: Task) -> String {
    let (table, title) = match task {
        Task::Vo => (TABLE_I, "Table I (VO)"),
        Task::Reloc => (TABLE_II, "Table II (relocalization)"),
    };
    let all = rows(eval, task);
    let ours = judged(&all);
    let what = if all.iter().any(TableRow::is_summary) {
        "demo, worst scene"
    } else {
        "demo"
    };
    let mut md = format!(
        "#### {title}: the paper's ETHL/syn1 (its data and implementation) beside this {what} (this project's rendered data)\n\n| condition | metric | paper: without CAT | paper: with CAT |"
    );
    for v in &eval.variants {
        let _ = write!(md, " {what}: {} |", v.name());
    }
    md += "\n|---|---|---|---|";
    md += &"---|".repeat(eval.variants.len());
    md.push('\n');
    let figures = [
        (
            "frames tracked before 1st loss (%)",
            "tracked_before_loss_percent",
            0,
        ),
        ("trans. err. (% dist.)", "paper_trans_err_percent", 2),
        ("rot. err. (1e-2 deg/m)", "paper_rot_err_1e-2_deg_per_m", 4),
    ];
    for p in paper_rows(table, "ETHL/syn1") {
        let row = ours.iter().find(|r| r.condition == p.condition);
        for (name, csv_name, at) in figures {
            let g = metric(csv_name);
            let _ = write!(
                md,
                "| {} | {name} | {:.2} | {:.2} |",
                p.condition,
                p.values[at],
                p.values[at + 1]
            );
            for k in 0..eval.variants.len() {
                let v = row.and_then(|r| r.values[g][k]);
                let _ = write!(md, " {} |", shown(v, METRICS[g].scale));
            }
            md.push('\n');
        }
    }
    md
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
                let reports: Option<Vec<&RunReport>> = row.iter().map(|c| c.get(task)).collect();
                let Some(reports) = reports else { continue };
                let name = format!("{prefix}{}_{cond}", task.name());
                write_figures(
                    out,
                    |v| runs.join(v.slug()).join(cond).join(task.name()),
                    &name,
                    &format!("{title}{} {cond}", task.name()),
                    &eval.variants,
                    &reports,
                )?;
                figures.push(name);
            }
        }
        let mut columns = vec!["input"];
        columns.extend(
            eval.variants
                .iter()
                .filter(|v| v.in_cat_panel())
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
    if !ctx.steps.is_empty() {
        let _ = writeln!(md, "Step durations: {}.\n", ctx.steps);
    }
    md += "Variants:\n\n";
    for v in &eval.variants {
        let _ = writeln!(md, "- {}.", column_text(*v, ctx.board));
    }
    let _ = writeln!(
        md,
        "\nThe paper's figures (marked [paper]) count the frames before the first lost one and average the pose error over them; this project's tracker recovers after a loss, so the whole run's frames tracked and the frames within 5 cm / 3 deg of ground truth stand beside them. Segment errors over {} m. Best of each row in bold.\n",
        ctx.segments
            .iter()
            .map(f64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    );
    md += "## Verdicts\n\n";
    for v in verdicts(eval) {
        let _ = writeln!(md, "- {v}.");
    }
    md += "\n## Tables\n\n";
    if rows(eval, Task::Vo).iter().any(TableRow::is_summary) {
        md += "Over the sequences: the worst (lowest frames, largest error; n/a when any sequence has no figure) and the mean of each figure, each figure's worst taken on its own (two figures of a worst row may come from different sequences). Each sequence's rows are in [table1_vo.md](table1_vo.md) and [table2_reloc.md](table2_reloc.md).\n\n";
        for task in Task::ALL {
            let summary: Vec<TableRow> = rows(eval, task)
                .into_iter()
                .filter(TableRow::is_summary)
                .collect();
            let title = match task {
                Task::Vo => "Table I: visual odometry, worst and mean",
                Task::Reloc => "Table II: relocalization, worst and mean",
            };
            md += &format_rows(eval, &summary, title, &eval.notes()).0;
            md += "\n";
        }
    } else {
        md += &t.vo_md;
        md += "\n";
        md += &t.reloc_md;
    }
    md += "\nCSV (every sequence, mean and worst): [table1_vo.csv](table1_vo.csv), [table2_reloc.csv](table2_reloc.csv). Per-run trajectories, keyframes, `frames.csv` and `metrics.json` (with the ground-truth check and every lost frame) are under `runs/`.\n\n";
    md += "## Beside the paper (different data)\n\n";
    md += "The paper's published ETHL/syn1 rows (Clement & Kelly 2018, Tables I and II: the ETHL synthetic sequence, its reference implementation at 256x192) and the demo's figures by the same definitions on this project's rendered scenes. They are different data and different implementations: the rows stand side by side as facts, not as a comparison on equal terms.\n\n";
    for task in Task::ALL {
        md += &beside_the_paper(eval, task);
        md += "\n";
    }
    md += "\n## Images\n\n";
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
