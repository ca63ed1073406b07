//! The paper's Table I (visual odometry) and Table II (relocalization against a map made
//! in the canonical condition) of an [`Evaluation`], as Markdown and CSV.
//!
//! Each run has the figures of [`METRICS`]: the paper's (frames tracked before the first
//! loss, its mean pose errors over those frames per metre), then this project's (frames
//! tracked over the whole run, frames within 5 cm / 3 deg of ground truth, KITTI-style
//! segment errors). CSV columns: `sequence` (when the evaluation has a sequence column),
//! `condition`, `metric` (each [`Metric::csv_name`]), then one column per variant (empty
//! for n/a). In the Markdown the columns are grouped by metric, the best value of each row
//! and metric is bold (most frames, smallest errors; ties are all bold), and a legend of
//! the metrics and the evaluation's notes follow the table.
//!
//! With rows of more than one sequence, two summary rows follow per condition, with `mean` and
//! `worst` in the sequence column ([`MEAN`], [`WORST`]): over the sequences that have the
//! condition, the mean and the worst value of each metric (the lowest frames, the largest
//! error). An error that is n/a in any sequence makes the worst n/a (no figure is worse
//! than any); the mean is over the sequences that have a figure.

use crate::eval::dataset::{Evaluation, Task};
use crate::eval::run::{shown, RunReport};
pub use crate::eval::run::{Metric, METRICS};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::Path;

/// Sequence name of the summary rows of means.
pub const MEAN: &str = "mean";
/// Sequence name of the summary rows of worst values.
pub const WORST: &str = "worst";

/// A CSV field, quoted when it holds a comma, quote or line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// One row of a table: `values[metric][variant]` (before the metric's scale).
#[derive(Clone, Debug, PartialEq)]
pub struct TableRow {
    /// Sequence (or [`MEAN`], [`WORST`]).
    pub sequence: String,
    /// Condition.
    pub condition: String,
    /// Per metric of [`METRICS`], per variant.
    pub values: Vec<Vec<Option<f64>>>,
}

impl TableRow {
    /// Whether it is a summary row ([`MEAN`] or [`WORST`]).
    pub fn is_summary(&self) -> bool {
        self.sequence == MEAN || self.sequence == WORST
    }
}

/// The rows of `task`: one per sequence and condition with a run, then (when they come from
/// more than one sequence) the `mean` and `worst` rows of each condition.
pub fn rows(eval: &Evaluation, task: Task) -> Vec<TableRow> {
    let mut out = Vec::new();
    for s in &eval.sequences {
        for (cond, row) in s.conditions.iter().zip(&s.cells) {
            let runs: Vec<Option<&RunReport>> = row.iter().map(|c| c.get(task)).collect();
            if runs.iter().all(Option::is_none) {
                continue;
            }
            out.push(TableRow {
                sequence: s.name.clone(),
                condition: cond.clone(),
                values: METRICS
                    .iter()
                    .map(|m| runs.iter().map(|r| r.and_then(m.value)).collect())
                    .collect(),
            });
        }
    }
    let several = out.iter().any(|r| r.sequence != out[0].sequence);
    if several {
        let mut conditions: Vec<&str> = Vec::new();
        for r in &out {
            if !conditions.contains(&r.condition.as_str()) {
                conditions.push(&r.condition);
            }
        }
        let summary: Vec<TableRow> = conditions
            .iter()
            .flat_map(|c| {
                let of: Vec<&TableRow> = out.iter().filter(|r| r.condition == *c).collect();
                [MEAN, WORST].map(|what| summarise(what, c, &of, eval.variants.len()))
            })
            .collect();
        out.extend(summary);
    }
    out
}

/// The `what` ([`MEAN`] or [`WORST`]) row of condition `cond` over the rows `of`.
fn summarise(what: &str, cond: &str, of: &[&TableRow], variants: usize) -> TableRow {
    let values = METRICS
        .iter()
        .enumerate()
        .map(|(g, m)| {
            (0..variants)
                .map(|k| {
                    let vals: Vec<Option<f64>> = of.iter().map(|r| r.values[g][k]).collect();
                    let there: Vec<f64> = vals.iter().flatten().copied().collect();
                    match what {
                        MEAN if !there.is_empty() => {
                            Some(there.iter().sum::<f64>() / there.len() as f64)
                        }
                        WORST if there.len() == vals.len() => {
                            there.into_iter().reduce(|a, b| m.worse(a, b))
                        }
                        _ => None,
                    }
                })
                .collect()
        })
        .collect();
    TableRow {
        sequence: what.to_string(),
        condition: cond.to_string(),
        values,
    }
}

/// The header lines of a table: Markdown (title, column names, rule) and CSV.
fn header(eval: &Evaluation, title: &str) -> (String, String) {
    let vs = &eval.variants;
    let mut md = format!("### {title}\n\n|");
    let mut csv = String::new();
    if eval.labelled {
        md += " sequence |";
        csv += "sequence,";
    }
    md += " condition |";
    csv += "condition,metric";
    for m in &METRICS {
        for v in vs {
            let _ = write!(md, " {}: {} |", m.heading, v.name());
        }
    }
    for v in vs {
        let _ = write!(csv, ",{}", v.name());
    }
    csv.push('\n');
    md += if eval.labelled {
        "\n|---|---|"
    } else {
        "\n|---|"
    };
    md += &"---|".repeat(METRICS.len() * vs.len());
    md.push('\n');
    (md, csv)
}

/// The legend of the metrics under a table.
pub fn legend() -> String {
    let mut md = String::from("\nColumns:\n\n");
    for m in &METRICS {
        let _ = writeln!(md, "- {}: {}.", m.heading, m.about);
    }
    md
}

/// `rows` as a table: Markdown (best in bold, the legend and `notes` below) and CSV.
pub fn format_rows(
    eval: &Evaluation,
    rows: &[TableRow],
    title: &str,
    notes: &[String],
) -> (String, String) {
    let (mut md, mut csv) = header(eval, title);
    for r in rows {
        let mut lead = String::new();
        if eval.labelled {
            let _ = write!(md, "| {} ", r.sequence);
            lead = format!("{},", csv_field(&r.sequence));
        }
        let _ = write!(md, "| {} |", r.condition);
        for (m, vals) in METRICS.iter().zip(&r.values) {
            let best = m.best(vals);
            let _ = write!(csv, "{lead}{},{}", csv_field(&r.condition), m.csv_name);
            for v in vals {
                let text = shown(*v, m.scale);
                let is_best = v.is_some() && *v == best;
                let _ = write!(
                    md,
                    " {} |",
                    if is_best { format!("**{text}**") } else { text }
                );
                let _ = write!(
                    csv,
                    ",{}",
                    v.map_or(String::new(), |v| format!("{}", v * m.scale))
                );
            }
            csv.push('\n');
        }
        md.push('\n');
    }
    md += &legend();
    if !notes.is_empty() {
        md += "\nNotes:\n\n";
        for n in notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    (md, csv)
}

/// One of the paper's tables as Markdown (best in bold, legend and notes below) and CSV.
pub fn table(eval: &Evaluation, task: Task, title: &str) -> (String, String) {
    format_rows(eval, &rows(eval, task), title, &eval.notes())
}

/// Both tables of an evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct Tables {
    /// Table I (visual odometry) as Markdown.
    pub vo_md: String,
    /// Table I as CSV.
    pub vo_csv: String,
    /// Table II (relocalization) as Markdown.
    pub reloc_md: String,
    /// Table II as CSV.
    pub reloc_csv: String,
}

/// Formats Tables I and II; Table II's title names the map's condition.
pub fn format_tables(eval: &Evaluation) -> Tables {
    let mut maps: Vec<&str> = eval
        .sequences
        .iter()
        .filter_map(|s| s.canonical.as_deref())
        .collect();
    maps.sort_unstable();
    maps.dedup();
    let title = match maps[..] {
        [one] => format!("Table II: relocalization against a map made in `{one}`"),
        _ => "Table II: relocalization against a map made in the canonical condition".into(),
    };
    let (vo_md, vo_csv) = table(eval, Task::Vo, "Table I: visual odometry");
    let (reloc_md, reloc_csv) = table(eval, Task::Reloc, &title);
    Tables {
        vo_md,
        vo_csv,
        reloc_md,
        reloc_csv,
    }
}

/// File names of the tables inside the output folder.
pub const TABLE_FILES: [&str; 4] = [
    "table1_vo.md",
    "table1_vo.csv",
    "table2_reloc.md",
    "table2_reloc.csv",
];

/// Writes the four table files into `out`.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_tables(out: &Path, t: &Tables) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    for (name, text) in TABLE_FILES
        .iter()
        .zip([&t.vo_md, &t.vo_csv, &t.reloc_md, &t.reloc_csv])
    {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests;
