//! What a run reports: the one definition of `metrics.json` and of a run's row in the
//! paper's tables ([`RunReport`]).
//!
//! `metrics.json` holds the run's label, the sequence folder and working size; the paper's
//! metrics, ATE and RPE ([`Report`]); per-frame tracking time ([`Timing`]); keyframes
//! created (visual odometry and mapping) or, for relocalization, the relocalizer's
//! counters ([`RelocCounts`]); the mean visible points at the finest level; per pyramid
//! level the mean solver iterations over tracked frames ([`LevelMeans`]); the lost
//! frames counted by reason ([`LostCounts`]); and how the tracker came back after losses
//! ([`RecoveryCounts`]).

use super::{evaluate, EvalOptions, Report};
use crate::data::LoadedSequence;
use crate::pipeline::{FrameRecord, Track};
use crate::runs::{estimate, RunDir, METRICS_FILE};
use crate::{Error, Result};
use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};
use std::path::Path;
use tracker_core::vo::RecoveryStats;
use tracker_core::{LostReason, Status};

/// Median, mean and 90th percentile of per-frame times.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Median (ms).
    pub median_ms: f64,
    /// Mean (ms).
    pub mean_ms: f64,
    /// 90th percentile (ms).
    pub p90_ms: f64,
}

impl Timing {
    /// Statistics of the `track_ms` of `records`.
    pub fn of(records: &[FrameRecord]) -> Timing {
        let mut v: Vec<f64> = records.iter().map(|r| r.track_ms).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        Timing {
            median_ms: at(0.5),
            mean_ms: v.iter().sum::<f64>() / v.len().max(1) as f64,
            p90_ms: at(0.9),
        }
    }
}

/// Lost frames counted by [`LostReason`], in the order the reasons first occurred. In
/// JSON an object from the reason's name to its count.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LostCounts(pub Vec<(LostReason, usize)>);

impl LostCounts {
    /// The lost frames of `records` by reason.
    pub fn of(records: &[FrameRecord]) -> LostCounts {
        let mut counts: Vec<(LostReason, usize)> = Vec::new();
        for r in records {
            if let Status::Lost(why) = r.status {
                match counts.iter_mut().find(|(k, _)| *k == why) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((why, 1)),
                }
            }
        }
        LostCounts(counts)
    }

    /// Frames lost for `why`.
    pub fn get(&self, why: LostReason) -> usize {
        self.0
            .iter()
            .find(|(k, _)| *k == why)
            .map_or(0, |(_, n)| *n)
    }

    /// All lost frames.
    pub fn total(&self) -> usize {
        self.0.iter().map(|(_, n)| n).sum()
    }
}

impl Serialize for LostCounts {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (why, n) in &self.0 {
            m.serialize_entry(&format!("{why:?}"), n)?;
        }
        m.end()
    }
}

/// Means of one pyramid level over the tracked frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LevelMeans {
    /// Pyramid level (0 = finest).
    pub level: usize,
    /// Mean solver iterations (residual evaluations).
    pub iterations: f64,
}

/// The relocalizer's counters of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RelocCounts {
    /// Tracked frames that follow a lost frame.
    pub recoveries: usize,
    /// Tracked frames whose keyframe differs from the previous tracked frame's.
    pub keyframe_switches: usize,
    /// Keyframes decoded into the point buffer.
    pub keyframe_loads: usize,
    /// Alignments run.
    pub alignments: usize,
}

/// How a run came back after lost frames, counted from its frames as the core counts them
/// ([`tracker_core::vo::RecoveryStats`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecoveryCounts {
    /// Frames tracked by the momentary-dip rule.
    pub dips: usize,
    /// Frames that ran the recovery search.
    pub searches: usize,
    /// Tracked frames after lost ones (without a restart between).
    pub recoveries: usize,
    /// Lost frames before the recoveries, summed over them.
    pub frames_to_recover: usize,
    /// The most lost frames before one recovery.
    pub longest_recovery: usize,
    /// Odometry restarts: lost frames that made a keyframe at the predicted pose.
    pub restarts: usize,
}

impl RecoveryCounts {
    /// The counts of `records`.
    pub fn of(records: &[FrameRecord]) -> RecoveryCounts {
        let mut core = RecoveryStats::default();
        let mut recoveries = 0;
        for r in records {
            recoveries += core.record(r.status == Status::Tracked, &r.stats) as usize;
        }
        RecoveryCounts {
            dips: core.dips,
            searches: core.searches,
            recoveries,
            frames_to_recover: core.frames_to_recover,
            longest_recovery: core.longest_recovery,
            restarts: records
                .iter()
                .filter(|r| r.new_keyframe && r.status != Status::Tracked)
                .count(),
        }
    }
}

/// Everything a run reports (`metrics.json`).
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// What ran (task, variant, condition).
    pub label: String,
    /// The sequence folder.
    pub dataset: String,
    /// Working size.
    pub size: (usize, usize),
    /// The paper's metrics, ATE and RPE.
    pub metrics: Report,
    /// Per-frame tracking time.
    pub timing: Timing,
    /// Keyframes created (visual odometry and mapping); `None` for relocalization, which
    /// makes none.
    pub keyframes: Option<usize>,
    /// The relocalizer's counters (relocalization only).
    pub relocalization: Option<RelocCounts>,
    /// Mean keyframe points used at the finest level (visible points) over tracked frames.
    pub mean_visible_points: f64,
    /// Per pyramid level the tracker ran, finest first.
    pub levels: Vec<LevelMeans>,
    /// Lost frames by reason.
    pub lost_reasons: LostCounts,
    /// Dips, recovery searches, recoveries and restarts.
    pub recovery: RecoveryCounts,
}

/// A table value as shown: `v * scale` with two decimals, `n/a` for none.
pub fn shown(v: Option<f64>, scale: f64) -> String {
    v.map_or("n/a".into(), |v| format!("{:.2}", v * scale))
}

/// Header of [`RunReport::table_row`].
pub const TABLE_HEADER: &str =
    "| run | frames tracked (%) | trans. err. (% dist.) | rot. err. (1e-2 deg/m) |\n|---|---|---|---|";

impl RunReport {
    /// The report of `track` on `seq`, evaluated over segments of `segments` metres.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the sequence has no ground truth; invalid segment lengths.
    pub fn of(
        label: &str,
        track: &Track,
        seq: &LoadedSequence,
        segments: &[f64],
    ) -> Result<RunReport> {
        let gt = seq.groundtruth();
        if gt.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no ground truth to evaluate against",
                seq.root.display()
            )));
        }
        let opts = EvalOptions::with_segments(segments);
        opts.validate()?;
        let metrics = evaluate(&gt, &estimate(track), &opts)?;
        let tracked: Vec<&FrameRecord> = track.tracked().collect();
        let mean = |f: &dyn Fn(&FrameRecord) -> f64| {
            tracked.iter().map(|r| f(r)).sum::<f64>() / tracked.len().max(1) as f64
        };
        Ok(RunReport {
            label: label.to_string(),
            dataset: seq.root.display().to_string(),
            size: (seq.width, seq.height),
            metrics,
            timing: Timing::of(&track.records),
            keyframes: track.reloc.is_none().then(|| track.keyframes()),
            relocalization: track.reloc.map(|s| RelocCounts {
                recoveries: s.recoveries,
                keyframe_switches: s.keyframe_switches,
                keyframe_loads: s.keyframe_loads,
                alignments: s.alignments,
            }),
            mean_visible_points: mean(&|r| r.stats.levels[0].visible as f64),
            levels: (0..track.levels)
                .map(|level| LevelMeans {
                    level,
                    iterations: mean(&|r| r.stats.levels[level].iterations as f64),
                })
                .collect(),
            lost_reasons: LostCounts::of(&track.records),
            recovery: RecoveryCounts::of(&track.records),
        })
    }

    /// One row of the paper's tables: frames tracked, trans. error, rot. error.
    pub fn table_row(&self) -> String {
        let m = &self.metrics;
        format!(
            "| {} | {:.2} | {} | {} |",
            self.label,
            m.tracked_percent,
            shown(m.trans_err_percent, 1.0),
            shown(m.rot_err_deg_per_m, 100.0)
        )
    }
}

/// Writes a run's files into `dir` (see [`crate::runs`]), evaluates it and writes its
/// `metrics.json`; returns the report.
///
/// # Errors
/// I/O errors naming the file; [`Error::Invalid`] when there is no ground truth to
/// evaluate against (the trajectory files are written first).
pub fn report_run(
    dir: &Path,
    label: &str,
    track: &Track,
    seq: &LoadedSequence,
    segments: &[f64],
) -> Result<RunReport> {
    let out = RunDir::create(dir)?;
    out.write_track(track, seq)?;
    let report = RunReport::of(label, track, seq, segments)?;
    out.write_json(METRICS_FILE, &report)?;
    Ok(report)
}
