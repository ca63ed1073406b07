//! The figures of the paper's Tables I and II, and the ground-truth check of "tracked".
//!
//! The paper's reference pipeline stops at the first frame whose alignment fails, so its
//! tables are computed over the frames *before the first loss*:
//! - frames tracked (%): those frames over all frames;
//! - average translational error (% of distance) and average rotational error (deg/m): for
//!   each of those frames `i`, the pose error
//!   `E_i = (T_gt0^-1 T_est_i)^-1 (T_gt0^-1 T_gt_i)` of the camera-to-world poses expressed
//!   relative to the first ground-truth pose (no alignment); the mean of `|t(E_i)|` (m) and
//!   of the rotation angle of `E_i` (deg) over those frames, each divided by the
//!   ground-truth path length from the first frame to the last of them (and times 100 for
//!   the percentage). A short prefix with a large mean error gives a large figure (the
//!   paper prints 833 % for a run tracked over 1.59 % of its frames); a prefix of one
//!   frame has no path length and gives no figure.
//!
//! This project's tracker decides every frame and recovers after losses, so a run also has
//! frames tracked over the *whole* run ([`super::Report::tracked_percent`]); the segment
//! errors ([`super::Report::trans_err_percent`]) use all of them. Whether a frame called
//! tracked is really where the tracker says is checked against ground truth by
//! [`GroundTruthCheck`]: within [`super::EvalOptions::within_m`] metres and
//! [`super::EvalOptions::within_deg`] degrees (5 cm / 3 deg by default) of it.

use super::{association::associate, pose_error, EvalOptions};
use crate::data::trajectory::Stamped;
use crate::{Pose, Result};

/// The paper's table figures over the frames before the first loss.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PaperMetrics {
    /// Frames from the first one up to (not including) the first ground-truth frame without
    /// a tracked estimate.
    pub frames_before_loss: usize,
    /// `frames_before_loss` over all ground-truth frames x 100: the paper's "frames tracked".
    pub tracked_before_loss_percent: f64,
    /// Ground-truth path length from the first to the last of those frames (m).
    pub path_length_m: f64,
    /// Mean translational pose error over those frames, % of `path_length_m`; `None` when
    /// the path length is zero (one frame, or none).
    pub trans_err_percent: Option<f64>,
    /// Mean rotational pose error over those frames (deg), per metre of `path_length_m`.
    pub rot_err_deg_per_m: Option<f64>,
}

impl PaperMetrics {
    /// The figures of an estimate laid over the ground-truth frames (`est_at[i]` is the
    /// estimate of frame `i`, `None` when it was not tracked); `dist[i]` is the ground-truth
    /// path length from frame 0 to frame `i`.
    pub(crate) fn of(gt: &[Stamped], est_at: &[Option<Pose>], dist: &[f64]) -> PaperMetrics {
        let prefix: Vec<(&Stamped, &Pose)> = gt
            .iter()
            .zip(est_at)
            .map_while(|(g, e)| e.as_ref().map(|e| (g, e)))
            .collect();
        let n = prefix.len();
        let path_length_m = if n > 0 { dist[n - 1] } else { 0.0 };
        let (mut trans, mut rot) = (0.0, 0.0);
        if let Some(first) = gt.first() {
            let to_first = first.pose.inverse();
            for (g, e) in prefix {
                let (t, r) = pose_error(&(to_first * e), &(to_first * g.pose));
                trans += t;
                rot += r.to_degrees();
            }
        }
        let per_metre = |sum: f64| (path_length_m > 0.0).then(|| sum / n as f64 / path_length_m);
        PaperMetrics {
            frames_before_loss: n,
            tracked_before_loss_percent: if gt.is_empty() {
                0.0
            } else {
                n as f64 / gt.len() as f64 * 100.0
            },
            path_length_m,
            trans_err_percent: per_metre(trans).map(|v| v * 100.0),
            rot_err_deg_per_m: per_metre(rot),
        }
    }
}

/// How many frames the tracker called tracked are really near ground truth, and how many
/// it called lost although their reported pose was near it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GroundTruthCheck {
    /// Position tolerance (m).
    pub within_m: f64,
    /// Orientation tolerance (deg).
    pub within_deg: f64,
    /// Tracked frames whose pose is within both tolerances of ground truth.
    pub tracked_within: usize,
    /// Tracked frames beyond either tolerance: called tracked, but wrong.
    pub tracked_beyond: usize,
    /// `tracked_within` over all ground-truth frames x 100.
    pub tracked_within_percent: f64,
    /// Lost frames whose reported pose (the tracker's prediction) is within both
    /// tolerances; `None` when the lost frames' poses are not known (an estimate file holds
    /// only the tracked frames).
    pub lost_within: Option<usize>,
    /// Lost frames beyond either tolerance; `None` as for `lost_within`.
    pub lost_beyond: Option<usize>,
}

impl GroundTruthCheck {
    /// The check of the tracked frames (`est_at` as in [`PaperMetrics::of`]); the lost
    /// frames are unknown until [`GroundTruthCheck::add_lost`].
    pub(crate) fn of(gt: &[Stamped], est_at: &[Option<Pose>], opts: &EvalOptions) -> Self {
        let (within, beyond) = count_within(gt, est_at, opts);
        GroundTruthCheck {
            within_m: opts.within_m,
            within_deg: opts.within_deg,
            tracked_within: within,
            tracked_beyond: beyond,
            tracked_within_percent: if gt.is_empty() {
                0.0
            } else {
                within as f64 / gt.len() as f64 * 100.0
            },
            lost_within: None,
            lost_beyond: None,
        }
    }

    /// Adds the poses the tracker reported for its lost frames (matched to ground-truth
    /// frames by timestamp, as the estimate is).
    ///
    /// # Errors
    /// As [`super::evaluate`]: bad ground-truth timestamps, a non-finite pose, or lost
    /// poses none of which is within `max_dt` of a ground-truth frame.
    pub fn add_lost(&mut self, gt: &[Stamped], lost: &[Stamped], opts: &EvalOptions) -> Result<()> {
        let (within, beyond) = if lost.is_empty() {
            (0, 0)
        } else {
            count_within(gt, &associate(gt, lost, opts.max_dt)?.est_at, opts)
        };
        self.lost_within = Some(within);
        self.lost_beyond = Some(beyond);
        Ok(())
    }
}

/// Frames with an estimate within both tolerances of ground truth, and beyond either.
fn count_within(gt: &[Stamped], est_at: &[Option<Pose>], opts: &EvalOptions) -> (usize, usize) {
    let (mut within, mut beyond) = (0, 0);
    for (g, e) in gt.iter().zip(est_at) {
        if let Some(e) = e {
            let (t, r) = pose_error(e, &g.pose);
            if t <= opts.within_m && r.to_degrees() <= opts.within_deg {
                within += 1;
            } else {
                beyond += 1;
            }
        }
    }
    (within, beyond)
}
