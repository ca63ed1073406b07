//! The paper's Table I (visual odometry) and Table II (relocalization against a map made
//! in the canonical condition) of an [`Evaluation`], as Markdown and CSV.
//!
//! CSV columns: `sequence` (when the evaluation has a sequence column), `condition`,
//! `metric` (`tracked_percent`, `trans_err_percent`, `rot_err_1e-2_deg_per_m`), then one
//! column per variant (empty for n/a). In the Markdown the best value of each row and
//! metric is bold (most frames tracked, smallest errors; ties are all bold), and the
//! evaluation's notes follow the table.

use crate::eval::dataset::{Evaluation, Task};
use crate::eval::run::{shown, RunReport};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::Path;

/// A metric column group of the tables.
#[derive(Clone, Copy, Debug)]
pub struct Metric {
    /// Name in the CSV's `metric` column.
    pub csv_name: &'static str,
    /// Heading in the Markdown.
    pub heading: &'static str,
    /// The value of a run, before `scale`.
    pub value: fn(&RunReport) -> Option<f64>,
    /// Factor from the value to what is shown.
    pub scale: f64,
    /// Whether a higher value is better (else lower).
    pub higher_is_better: bool,
}

impl Metric {
    /// The best of `values` (highest or lowest), if any is there.
    pub fn best(&self, values: &[Option<f64>]) -> Option<f64> {
        values.iter().flatten().copied().fold(None, |b, v| {
            Some(b.map_or(v, |b| {
                if self.higher_is_better {
                    b.max(v)
                } else {
                    b.min(v)
                }
            }))
        })
    }
}

/// The three metric columns of a table: frames tracked (higher is better) and the two
/// segment errors (lower is better).
pub const METRICS: [Metric; 3] = [
    Metric {
        csv_name: "tracked_percent",
        heading: "frames tracked (%)",
        value: |s| Some(s.metrics.tracked_percent),
        scale: 1.0,
        higher_is_better: true,
    },
    Metric {
        csv_name: "trans_err_percent",
        heading: "trans. err. (% dist.)",
        value: |s| s.metrics.trans_err_percent,
        scale: 1.0,
        higher_is_better: false,
    },
    Metric {
        csv_name: "rot_err_1e-2_deg_per_m",
        heading: "rot. err. (1e-2 deg/m)",
        value: |s| s.metrics.rot_err_deg_per_m,
        scale: 100.0,
        higher_is_better: false,
    },
];

/// A CSV field, quoted when it holds a comma, quote or line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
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

/// One of the paper's tables as Markdown (best in bold, notes below) and CSV.
pub fn table(eval: &Evaluation, task: Task, title: &str) -> (String, String) {
    let (mut md, mut csv) = header(eval, title);
    for s in &eval.sequences {
        for (cond, row) in s.conditions.iter().zip(&s.cells) {
            let runs: Vec<Option<&RunReport>> = row.iter().map(|c| c.get(task)).collect();
            if runs.iter().all(Option::is_none) {
                continue;
            }
            let mut lead = String::new();
            if eval.labelled {
                let _ = write!(md, "| {} ", s.name);
                lead = format!("{},", csv_field(&s.name));
            }
            let _ = write!(md, "| {cond} |");
            for m in &METRICS {
                let vals: Vec<Option<f64>> = runs.iter().map(|r| r.and_then(m.value)).collect();
                let best = m.best(&vals);
                let _ = write!(csv, "{lead}{},{}", csv_field(cond), m.csv_name);
                for v in &vals {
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
    }
    let notes = eval.notes();
    if !notes.is_empty() {
        md += "\nNotes:\n\n";
        for n in notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    (md, csv)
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
mod tests {
    use super::*;

    #[test]
    fn csv_fields_and_best_values() {
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("plain"), "plain");
        let vals = [Some(2.0), None, Some(5.0)];
        assert_eq!(METRICS[0].best(&vals), Some(5.0));
        assert_eq!(METRICS[1].best(&vals), Some(2.0));
        assert_eq!(METRICS[1].best(&[None, None]), None);
    }
}
