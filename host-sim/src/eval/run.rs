//! What a run reports: the one definition of `metrics.json` and of a run's row in the
//! paper's tables ([`RunReport`]).
//!
//! `metrics.json` holds the run's label, the sequence folder and working size; the paper's
//! metrics, ATE and RPE ([`Report`]); per-frame tracking time ([`Timing`]); keyframes
//! created (visual odometry and mapping) or, for relocalization, the relocalizer's
//! counters ([`RelocCounts`]); the mean visible points at the finest level; per pyramid
//! level the mean solver iterations over tracked frames ([`LevelMeans`]); the lost frames
//! counted by reason ([`LostCounts`]) and listed one by one ([`LostFrame`]); and how the
//! tracker came back after losses ([`RecoveryCounts`]). Its ground-truth check
//! ([`crate::eval::GroundTruthCheck`]) covers the lost frames too: the tracker's
//! prediction for each.

use super::{evaluate, EvalOptions, Report};
use crate::data::trajectory::Stamped;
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

/// One lost frame of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LostFrame {
    /// Frame index in the sequence.
    pub frame: usize,
    /// Timestamp (s).
    pub t: f64,
    /// Why the tracker called it lost ([`LostReason`], by name).
    pub reason: String,
}

impl LostFrame {
    /// The lost frames of `records`, in frame order.
    pub fn of(records: &[FrameRecord]) -> Vec<LostFrame> {
        records
            .iter()
            .enumerate()
            .filter_map(|(frame, r)| match r.status {
                Status::Lost(why) => Some(LostFrame {
                    frame,
                    t: r.t,
                    reason: format!("{why:?}"),
                }),
                Status::Tracked => None,
            })
            .collect()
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
    /// Every lost frame, in frame order.
    pub lost_frames: Vec<LostFrame>,
    /// Dips, recovery searches, recoveries and restarts.
    pub recovery: RecoveryCounts,
    /// Tracked frames whose pose is the refinement on the raw image (a CAT's run with
    /// `tracker_core::Config::refine`; 0 otherwise).
    pub refined_frames: usize,
}

/// A table value as shown: `v * scale` with two decimals, `n/a` for none.
pub fn shown(v: Option<f64>, scale: f64) -> String {
    v.map_or("n/a".into(), |v| format!("{:.2}", v * scale))
}

/// A figure of a run as the tables show it: one column group of the paper's tables.
#[derive(Clone, Copy, Debug)]
pub struct Metric {
    /// Name in the CSV's `metric` column.
    pub csv_name: &'static str,
    /// Heading in the Markdown.
    pub heading: &'static str,
    /// What it is, for the legend under a table.
    pub about: &'static str,
    /// The value of a run, before `scale`.
    pub value: fn(&RunReport) -> Option<f64>,
    /// Factor from the value to what is shown.
    pub scale: f64,
    /// Whether a higher value is better (else lower).
    pub higher_is_better: bool,
}

impl Metric {
    /// The better of two values.
    pub fn better(&self, a: f64, b: f64) -> f64 {
        if self.higher_is_better {
            a.max(b)
        } else {
            a.min(b)
        }
    }

    /// The worse of two values.
    pub fn worse(&self, a: f64, b: f64) -> f64 {
        if self.higher_is_better {
            a.min(b)
        } else {
            a.max(b)
        }
    }

    /// The best of `values`, if any is there.
    pub fn best(&self, values: &[Option<f64>]) -> Option<f64> {
        values
            .iter()
            .flatten()
            .copied()
            .reduce(|a, b| self.better(a, b))
    }
}

/// The figures of a run in the tables, in column order: the paper's three (frames before
/// the first loss, mean pose errors over them per metre), then this project's (frames
/// tracked over the whole run, frames near ground truth, segment errors).
pub const METRICS: [Metric; 7] = [
    Metric {
        csv_name: "tracked_before_loss_percent",
        heading: "tracked before 1st loss (%) [paper]",
        about: "the paper's frames tracked: frames before the first lost one, over all frames",
        value: |r| Some(r.metrics.paper.tracked_before_loss_percent),
        scale: 1.0,
        higher_is_better: true,
    },
    Metric {
        csv_name: "tracked_percent",
        heading: "tracked, whole run (%) [ours]",
        about: "frames the tracker called tracked over the whole run, recoveries after losses included",
        value: |r| Some(r.metrics.tracked_percent),
        scale: 1.0,
        higher_is_better: true,
    },
    Metric {
        csv_name: "within_gt_percent",
        heading: "within 5 cm / 3 deg (%)",
        about: "frames called tracked whose pose is within 5 cm and 3 degrees of ground truth, over all frames",
        value: |r| Some(r.metrics.gt_check.tracked_within_percent),
        scale: 1.0,
        higher_is_better: true,
    },
    Metric {
        csv_name: "paper_trans_err_percent",
        heading: "trans. err. (% dist.) [paper]",
        about: "the paper's average translational error: the mean position error (no alignment) over the frames before the first loss, in % of their ground-truth path length",
        value: |r| r.metrics.paper.trans_err_percent,
        scale: 1.0,
        higher_is_better: false,
    },
    Metric {
        csv_name: "paper_rot_err_1e-2_deg_per_m",
        heading: "rot. err. (1e-2 deg/m) [paper]",
        about: "the paper's average rotational error: the mean rotation error over the frames before the first loss, per metre of their path",
        value: |r| r.metrics.paper.rot_err_deg_per_m,
        scale: 100.0,
        higher_is_better: false,
    },
    Metric {
        csv_name: "segment_trans_err_percent",
        heading: "segment trans. err. (% dist.)",
        about: "KITTI-style segment translational error over every tracked frame (n/a when no segment has both ends tracked)",
        value: |r| r.metrics.trans_err_percent,
        scale: 1.0,
        higher_is_better: false,
    },
    Metric {
        csv_name: "segment_rot_err_1e-2_deg_per_m",
        heading: "segment rot. err. (1e-2 deg/m)",
        about: "KITTI-style segment rotational error over every tracked frame",
        value: |r| r.metrics.rot_err_deg_per_m,
        scale: 100.0,
        higher_is_better: false,
    },
];

/// Header of [`RunReport::table_row`]: the run, then [`METRICS`].
pub fn table_header() -> String {
    let mut s = String::from("| run |");
    for m in &METRICS {
        s += &format!(" {} |", m.heading);
    }
    s + "\n|---|" + &"---|".repeat(METRICS.len())
}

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
        let mut metrics = evaluate(&gt, &estimate(track), &opts)?;
        let predicted: Vec<Stamped> = track
            .records
            .iter()
            .filter(|r| r.status != Status::Tracked)
            .map(|r| Stamped {
                t: r.t,
                pose: r.pose,
            })
            .collect();
        metrics.gt_check.add_lost(&gt, &predicted, &opts)?;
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
            lost_frames: LostFrame::of(&track.records),
            recovery: RecoveryCounts::of(&track.records),
            refined_frames: track.records.iter().filter(|r| r.stats.refined).count(),
        })
    }

    /// The run's row of the tables ([`METRICS`], under [`table_header`]).
    pub fn table_row(&self) -> String {
        let mut s = format!("| {} |", self.label);
        for m in &METRICS {
            s += &format!(" {} |", shown((m.value)(self), m.scale));
        }
        s
    }
}

/// Evaluates a run and writes its files into `dir` (see [`crate::runs`]) with its
/// `metrics.json`; returns the report.
///
/// # Errors
/// [`Error::Invalid`] when there is no ground truth to evaluate against (nothing is
/// written then); I/O errors naming the file.
pub fn report_run(
    dir: &Path,
    label: &str,
    track: &Track,
    seq: &LoadedSequence,
    segments: &[f64],
) -> Result<RunReport> {
    let report = RunReport::of(label, track, seq, segments)?;
    write_run(dir, track, seq, &report)?;
    Ok(report)
}

/// Writes the files of a run evaluated as `report` into `dir` (see [`crate::runs`]).
///
/// # Errors
/// I/O errors naming the file.
pub fn write_run(
    dir: &Path,
    track: &Track,
    seq: &LoadedSequence,
    report: &RunReport,
) -> Result<()> {
    let out = RunDir::create(dir)?;
    out.write_track(track, seq)?;
    out.write_json(METRICS_FILE, report)
}
