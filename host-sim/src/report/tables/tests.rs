//! The tables' bold marks and summary rows, on runs made from known trajectories.

use super::*;
use crate::data::trajectory::Stamped;
use crate::eval::dataset::{Cell, SequenceResult};
use crate::eval::run::{LostCounts, RecoveryCounts, Timing};
use crate::eval::{evaluate, EvalOptions};
use crate::pipeline::Variant;
use crate::Pose;
use nalgebra::Vector3;

#[test]
fn csv_fields_and_best_values() {
    assert_eq!(csv_field("a,b"), "\"a,b\"");
    assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
    assert_eq!(csv_field("plain"), "plain");
    let vals = [Some(2.0), None, Some(5.0)];
    // Frames (higher is better), then an error (lower is better).
    assert_eq!(METRICS[0].best(&vals), Some(5.0));
    assert_eq!(METRICS[3].best(&vals), Some(2.0));
    assert_eq!(METRICS[3].best(&[None, None]), None);
}

const N: usize = 40;

/// A curved ground-truth path with changing orientation.
fn groundtruth() -> Vec<Stamped> {
    (0..N)
        .map(|k| {
            let s = k as f64;
            Stamped {
                t: s * 0.05,
                pose: Pose::new(
                    Vector3::new(0.02 * s, 0.01 * (s / 5.0).sin(), 0.005 * s),
                    Vector3::new(0.0, 0.0, 0.01 * s),
                ),
            }
        })
        .collect()
}

/// The ground truth with a body-frame error of `m(k)` metres and `d(k)` degrees at frame
/// `k`, for the frames `keep` lets through.
fn estimate(
    m: impl Fn(f64) -> f64,
    d: impl Fn(f64) -> f64,
    keep: impl Fn(usize) -> bool,
) -> Vec<Stamped> {
    groundtruth()
        .into_iter()
        .enumerate()
        .filter(|(k, _)| keep(*k))
        .map(|(k, g)| {
            let s = k as f64;
            let e = Pose::new(
                Vector3::new(m(s), 0.5 * m(s), 0.0),
                Vector3::new(d(s).to_radians(), 0.0, 0.0),
            );
            Stamped {
                t: g.t,
                pose: g.pose * e,
            }
        })
        .collect()
}

fn report(est: &[Stamped]) -> RunReport {
    let opts = EvalOptions::with_segments(&[0.1, 0.2]);
    RunReport {
        label: "test".into(),
        dataset: "test".into(),
        size: (128, 96),
        metrics: evaluate(&groundtruth(), est, &opts).unwrap(),
        timing: Timing::of(&[]),
        keyframes: None,
        relocalization: None,
        mean_visible_points: 0.0,
        levels: Vec::new(),
        lost_reasons: LostCounts::default(),
        lost_frames: Vec::new(),
        recovery: RecoveryCounts::default(),
        refined_frames: 0,
    }
}

/// A run better than `bad` in every figure of [`METRICS`]: every frame tracked, within a
/// millimetre and a tenth of a degree; `bad` drifts, is lost at frame 10 and recovers at
/// frame 15 off by 20 cm.
fn good_and_bad() -> (RunReport, RunReport) {
    let good = report(&estimate(
        |s| 0.0005 + 0.00001 * s,
        |s| 0.05 + 0.001 * s,
        |_| true,
    ));
    let bad = report(&estimate(
        |s| if s < 10.0 { 0.004 * s } else { 0.2 },
        |s| 0.2 * s,
        |k| !(10..15).contains(&k),
    ));
    (good, bad)
}

/// Two sequences and two conditions, the good run in column `good`.
fn evaluation(good_col: usize) -> Evaluation {
    let (good, bad) = good_and_bad();
    let mut row = vec![bad.clone(), bad];
    row[good_col] = good;
    let cells: Vec<Cell> = row
        .into_iter()
        .map(|r| Cell {
            vo: r.clone(),
            reloc: Some(r),
        })
        .collect();
    let seq = |name: &str| SequenceResult {
        name: name.into(),
        canonical: Some("static".into()),
        conditions: vec!["static".into(), "global".into()],
        cells: vec![cells.clone(), cells.clone()],
        panel: Vec::new(),
        notes: Vec::new(),
    };
    Evaluation {
        variants: vec![Variant::Plain, Variant::Affine],
        sequences: vec![seq("a"), seq("b")],
        notes: Vec::new(),
        labelled: true,
        seconds: 0.0,
    }
}

/// Every figure of the good run is bold and none of the bad one's, in every row (per
/// sequence, mean and worst) and column group: the direction of each metric is right. The
/// good run is better in every figure by construction, so a metric whose direction were
/// reversed would mark the bad run.
#[test]
fn bold_marks_the_better_run_in_every_column() {
    let (good, bad) = good_and_bad();
    // The construction: the bad run is worse in each figure, and has them all.
    for m in &METRICS {
        let (g, b) = ((m.value)(&good).unwrap(), (m.value)(&bad).unwrap());
        assert_ne!(g, b, "{}", m.csv_name);
    }
    assert!(bad.metrics.paper.frames_before_loss == 10 && bad.metrics.frames_tracked == 35);
    for good_col in [0, 1] {
        let eval = evaluation(good_col);
        let (md, csv) = table(&eval, Task::Vo, "t");
        let mut seen = Vec::new();
        for line in md
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| sequence"))
        {
            let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
            assert_eq!(cells.len(), 2 + 2 * METRICS.len(), "{line}");
            for (g, m) in METRICS.iter().enumerate() {
                for k in 0..2 {
                    let cell = cells[2 + 2 * g + k];
                    let bold = cell.starts_with("**");
                    assert_eq!(bold, k == good_col, "{}: {line}", m.csv_name);
                }
            }
            seen.push(cells[0].to_string());
        }
        assert_eq!(seen, ["a", "a", "b", "b", MEAN, WORST, MEAN, WORST], "{md}");
        // The CSV: 8 rows of 7 metrics, the good run's values in its column.
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 1 + 8 * METRICS.len());
        let want = format!("{}", good.metrics.paper.tracked_before_loss_percent);
        let first: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(first[..3], ["a", "static", "tracked_before_loss_percent"]);
        assert_eq!(first[3 + good_col], want);
    }
}

/// The summary rows: the mean over the sequences with a figure, the worst per direction,
/// n/a as the worst.
#[test]
fn mean_and_worst_follow_each_metrics_direction() {
    let row = |seq: &str, tracked: f64, err: Option<f64>| TableRow {
        sequence: seq.into(),
        condition: "c".into(),
        values: METRICS
            .iter()
            .map(|m| {
                vec![if m.higher_is_better {
                    Some(tracked)
                } else {
                    err
                }]
            })
            .collect(),
    };
    let (a, b, c) = (
        row("a", 90.0, Some(2.0)),
        row("b", 60.0, Some(5.0)),
        row("c", 30.0, None),
    );
    let mean = summarise(MEAN, "c", &[&a, &b], 1);
    let worst = summarise(WORST, "c", &[&a, &b], 1);
    for (g, m) in METRICS.iter().enumerate() {
        let (want_mean, want_worst) = if m.higher_is_better {
            (75.0, 60.0)
        } else {
            (3.5, 5.0)
        };
        assert_eq!(mean.values[g][0], Some(want_mean), "{}", m.csv_name);
        assert_eq!(worst.values[g][0], Some(want_worst), "{}", m.csv_name);
    }
    let worst = summarise(WORST, "c", &[&a, &b, &c], 1);
    let mean = summarise(MEAN, "c", &[&a, &b, &c], 1);
    assert_eq!(worst.values[0][0], Some(30.0));
    assert_eq!(worst.values[3][0], None, "an error missing in one sequence");
    assert_eq!(mean.values[3][0], Some(3.5));
    assert!(worst.is_summary() && !a.is_summary());
}
