//! The evaluation layer: the paper's metrics, ATE and RPE of a trajectory against ground
//! truth (this module), what a run reports ([`run`]), and every variant run and evaluated
//! over the planned sequences of a dataset ([`dataset`], what the tables show).
//!
//! # Trajectory metrics
//!
//! Inputs are two TUM trajectories of camera-to-world poses: the ground truth, with one
//! pose per frame, and an estimate, with poses only for the frames that were tracked (it
//! stops early when tracking is lost, and has gaps when a relocalizer loses frames and
//! recovers them). The metrics follow the paper (Clement & Kelly 2018, "How to Train a
//! CAT") and the KITTI odometry devkit, except that segments start at *every* frame, not
//! every tenth.
//!
//! ## Association
//! Each estimated pose is matched to the ground-truth frame with the nearest timestamp, if
//! that is within [`EvalOptions::max_dt`] seconds (ties go to the earlier frame). Should two
//! estimated poses match the same frame, the nearer one in time is kept (ties: the earlier
//! one). Estimated poses left without a frame are counted in [`Report::est_unmatched`]; it
//! is an error only when no pose matches at all. A frame with a matched pose is *tracked*.
//!
//! ## Metrics
//! - **Frames tracked (%)**: tracked frames / ground-truth frames x 100.
//! - **Segment errors** (the paper's "average translational error, % of distance" and
//!   "rotational error, deg/m"): with `d(i)` the ground-truth path length from frame 0 to
//!   frame `i` (summed over consecutive ground-truth frames), for every start frame `i` and
//!   each segment length `L`, the end frame `j` is the first with `d(j) - d(i) >= L`; when
//!   there is none the pair is skipped, and it counts only when `i` and `j` are both
//!   tracked. Its error is `E = (est_i^-1 est_j)^-1 (gt_i^-1 gt_j)`, with translational
//!   error `|trans(E)| / L` and rotational error `angle(E) / L`. Both are averaged over all
//!   counted (start frame, length) pairs, and per length ([`LengthError`]); translation is
//!   reported in percent of distance, rotation in degrees per metre. When no pair counts
//!   (a path shorter than the shortest segment, or too few tracked frames) they are `None`:
//!   printed as `n/a`, `null` in the JSON.
//! - **ATE**: the root mean square of the distances between estimated and ground-truth
//!   positions over the tracked frames, (a) as they are, since the estimate starts at
//!   ground-truth pose 0 (the paper uses no alignment), and (b) after the least-squares
//!   rigid (SE(3), no scale) alignment of the estimated positions to the ground-truth ones
//!   ([`align_se3`], Horn/Umeyama by SVD).
//! - **RPE**, as `evo_rpe` computes it by default: over the list of tracked frames in order,
//!   for each pair (`k`, `k + delta`) of entries (`delta` = 1, so a pair may span a gap of
//!   untracked frames), `E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)`; the RMSE and the mean of
//!   `|trans(E)|` (m) and of `angle(E)` (deg). `None` when there is no pair.
//!
//! `E` of the segment errors is the inverse of `E` of the RPE; the norm of the translation
//! and the rotation angle are the same for a transform and its inverse, so both are
//! computed by one function. Rotation angles are `2 atan2(|v|, |w|)` of the unit
//! quaternion `(w, v)`, accurate for small angles too.
//!
//! [`errors_along_path`] gives the absolute position and rotation error of every tracked
//! frame with its index and its distance along the ground truth, for plots.

mod absolute;
mod association;
pub mod dataset;
mod paper;
mod relative;
pub mod run;
mod segments;

pub use absolute::align_se3;
pub use paper::{GroundTruthCheck, PaperMetrics};

use crate::data::trajectory::Stamped;
use crate::data::DatasetKind;
use crate::{Error, Pose, Result};
use nalgebra::UnitQuaternion;
use std::fmt;

/// Default largest timestamp difference between an estimated pose and its frame (s).
pub const DEFAULT_MAX_DT: f64 = 0.02;
/// Default position tolerance of the ground-truth check of tracked frames (m).
pub const DEFAULT_WITHIN_M: f64 = 0.05;
/// Default orientation tolerance of the ground-truth check of tracked frames (deg).
pub const DEFAULT_WITHIN_DEG: f64 = 3.0;

/// PSNR (dB) of two 8-bit images of the same size (infinite when they are equal), by
/// `cat_int8::quant::psnr_db`.
pub fn psnr_u8(a: &[u8], b: &[u8]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        / a.len().max(1) as f64;
    cat_int8::quant::psnr_db(mse, 255.0)
}

/// How to evaluate an estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOptions {
    /// Segment lengths of the segment errors (m), each finite and positive.
    pub segments: Vec<f64>,
    /// Largest timestamp difference between an estimated pose and its ground-truth frame (s).
    pub max_dt: f64,
    /// RPE step, in entries of the list of tracked frames (at least 1; `evo`'s default is 1).
    pub rpe_delta: usize,
    /// A tracked frame is near ground truth when its position is within this many metres
    /// of it ([`GroundTruthCheck`]).
    pub within_m: f64,
    /// ... and its orientation within this many degrees.
    pub within_deg: f64,
}

impl EvalOptions {
    /// The paper's settings for a dataset: its segment lengths
    /// ([`DatasetKind::segments`]).
    pub fn of(kind: DatasetKind) -> Self {
        Self::with_segments(kind.segments())
    }

    /// The given segment lengths (m) with the default `max_dt` and an RPE step of 1.
    pub fn with_segments(segments: &[f64]) -> Self {
        EvalOptions {
            segments: segments.to_vec(),
            max_dt: DEFAULT_MAX_DT,
            rpe_delta: 1,
            within_m: DEFAULT_WITHIN_M,
            within_deg: DEFAULT_WITHIN_DEG,
        }
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Usage`] for no segment length, a length that is not finite and positive, a
    /// `max_dt` that is not finite and non-negative, or an RPE step of 0.
    pub fn validate(&self) -> Result<()> {
        if self.segments.is_empty() {
            return Err(Error::Usage("at least one segment length is needed".into()));
        }
        if let Some(l) = self.segments.iter().find(|l| !(l.is_finite() && **l > 0.0)) {
            return Err(Error::Usage(format!(
                "segment lengths must be positive numbers of metres, got {l}"
            )));
        }
        if !(self.max_dt.is_finite() && self.max_dt >= 0.0) {
            return Err(Error::Usage(format!(
                "max-dt must be a non-negative number of seconds, got {}",
                self.max_dt
            )));
        }
        if self.rpe_delta == 0 {
            return Err(Error::Usage("the RPE step must be at least 1 frame".into()));
        }
        for (what, v) in [("metres", self.within_m), ("degrees", self.within_deg)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Usage(format!(
                    "the ground-truth tolerance must be a non-negative number of {what}, got {v}"
                )));
            }
        }
        Ok(())
    }
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self::of(DatasetKind::Ethl)
    }
}

/// Segment errors of one segment length.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LengthError {
    /// Segment length (m).
    pub length_m: f64,
    /// Number of segments of this length that counted.
    pub segments: usize,
    /// Mean translational error (% of distance); `None` without a segment.
    pub trans_err_percent: Option<f64>,
    /// Mean rotational error (deg/m); `None` without a segment.
    pub rot_err_deg_per_m: Option<f64>,
}

/// All metrics of one estimate against its ground truth. Serialises to JSON with these
/// field names; `None` becomes `null`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Report {
    /// Ground-truth frames.
    pub frames_total: usize,
    /// Ground-truth frames with a matched estimated pose.
    pub frames_tracked: usize,
    /// `frames_tracked / frames_total x 100`: frames tracked over the whole run, recoveries
    /// included (this project's figure; the paper's is [`PaperMetrics`]).
    pub tracked_percent: f64,
    /// The paper's table figures, over the frames before the first loss.
    pub paper: PaperMetrics,
    /// Tracked frames checked against ground truth.
    pub gt_check: GroundTruthCheck,
    /// Poses in the estimate.
    pub est_poses: usize,
    /// Estimated poses not matched to any frame.
    pub est_unmatched: usize,
    /// Ground-truth path length over all frames (m).
    pub path_length_m: f64,
    /// The segment lengths evaluated (m).
    pub segment_lengths_m: Vec<f64>,
    /// Number of (start frame, length) pairs that counted, over all lengths.
    pub segments_used: usize,
    /// Mean translational segment error (% of distance); `None` without a segment.
    pub trans_err_percent: Option<f64>,
    /// Mean rotational segment error (deg/m); `None` without a segment.
    pub rot_err_deg_per_m: Option<f64>,
    /// The segment errors of each length, in the order of `segment_lengths_m`.
    pub per_length: Vec<LengthError>,
    /// Absolute trajectory error without alignment, RMSE (m).
    pub ate_rmse_m: Option<f64>,
    /// Absolute trajectory error after the rigid alignment of [`align_se3`], RMSE (m).
    pub ate_aligned_rmse_m: Option<f64>,
    /// RPE step in entries of the list of tracked frames.
    pub rpe_delta: usize,
    /// Number of RPE pairs.
    pub rpe_pairs: usize,
    /// RPE translation, RMSE (m); `None` without a pair.
    pub rpe_trans_rmse_m: Option<f64>,
    /// RPE translation, mean (m); `None` without a pair.
    pub rpe_trans_mean_m: Option<f64>,
    /// RPE rotation angle, RMSE (deg); `None` without a pair.
    pub rpe_rot_rmse_deg: Option<f64>,
    /// RPE rotation angle, mean (deg); `None` without a pair.
    pub rpe_rot_mean_deg: Option<f64>,
    /// The association tolerance used (s).
    pub max_dt_s: f64,
}

/// Absolute error of one tracked frame (no alignment).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PathError {
    /// Index of the ground-truth frame.
    pub frame: usize,
    /// Timestamp of the ground-truth frame (s).
    pub t: f64,
    /// Ground-truth path length from frame 0 to this frame (m).
    pub distance_m: f64,
    /// Distance between estimated and ground-truth positions (m).
    pub trans_err_m: f64,
    /// Angle of the rotation between estimated and ground-truth orientations (deg).
    pub rot_err_deg: f64,
}

/// Evaluates `est` against `gt` (both camera-to-world, timestamps non-decreasing).
///
/// # Errors
/// Invalid options ([`EvalOptions::validate`]); an empty trajectory, non-finite or
/// decreasing ground-truth timestamps, or no estimated pose within `max_dt` of a frame
/// ([`Error::Invalid`]).
pub fn evaluate(gt: &[Stamped], est: &[Stamped], opts: &EvalOptions) -> Result<Report> {
    opts.validate()?;
    if est.is_empty() && !gt.is_empty() {
        // Nothing was tracked: a defined result (0 %), with no errors to report.
        let dist = path_distances(gt);
        let none = vec![None; gt.len()];
        return Ok(Report {
            frames_total: gt.len(),
            frames_tracked: 0,
            tracked_percent: 0.0,
            paper: PaperMetrics::of(gt, &none, &dist),
            gt_check: GroundTruthCheck::of(gt, &none, opts),
            est_poses: 0,
            est_unmatched: 0,
            path_length_m: dist.last().copied().unwrap_or(0.0),
            segment_lengths_m: opts.segments.clone(),
            segments_used: 0,
            trans_err_percent: None,
            rot_err_deg_per_m: None,
            per_length: Vec::new(),
            ate_rmse_m: None,
            ate_aligned_rmse_m: None,
            rpe_delta: opts.rpe_delta,
            rpe_pairs: 0,
            rpe_trans_rmse_m: None,
            rpe_trans_mean_m: None,
            rpe_rot_rmse_deg: None,
            rpe_rot_mean_deg: None,
            max_dt_s: opts.max_dt,
        });
    }
    let assoc = association::associate(gt, est, opts.max_dt)?;
    let dist = path_distances(gt);
    let seg = segments::segment_errors(gt, &assoc.est_at, &dist, &opts.segments);
    let path = absolute::path_errors(gt, &assoc.est_at, &dist);
    let ate_rmse_m = rms(path.iter().map(|p| p.trans_err_m));
    let ate_aligned_rmse_m = absolute::aligned_rmse(gt, &assoc.est_at)?;
    let rpe = relative::rpe(gt, &assoc.est_at, opts.rpe_delta);
    let frames_tracked = path.len();
    Ok(Report {
        frames_total: gt.len(),
        frames_tracked,
        tracked_percent: frames_tracked as f64 / gt.len() as f64 * 100.0,
        paper: PaperMetrics::of(gt, &assoc.est_at, &dist),
        gt_check: GroundTruthCheck::of(gt, &assoc.est_at, opts),
        est_poses: est.len(),
        est_unmatched: assoc.unmatched,
        path_length_m: dist.last().copied().unwrap_or(0.0),
        segment_lengths_m: opts.segments.clone(),
        segments_used: seg.count,
        trans_err_percent: seg.trans_err_percent,
        rot_err_deg_per_m: seg.rot_err_deg_per_m,
        per_length: seg.per_length,
        ate_rmse_m: Some(ate_rmse_m),
        ate_aligned_rmse_m: Some(ate_aligned_rmse_m),
        rpe_delta: opts.rpe_delta,
        rpe_pairs: rpe.pairs,
        rpe_trans_rmse_m: rpe.trans_rmse_m,
        rpe_trans_mean_m: rpe.trans_mean_m,
        rpe_rot_rmse_deg: rpe.rot_rmse_deg,
        rpe_rot_mean_deg: rpe.rot_mean_deg,
        max_dt_s: opts.max_dt,
    })
}

/// The absolute position and rotation error of every tracked frame, in frame order, with
/// the frame's distance along the ground-truth path (no alignment).
///
/// # Errors
/// As [`evaluate`]: an empty trajectory, bad ground-truth timestamps, a `max_dt` that is not
/// finite and non-negative, or no estimated pose within `max_dt` of a frame.
pub fn errors_along_path(gt: &[Stamped], est: &[Stamped], max_dt: f64) -> Result<Vec<PathError>> {
    EvalOptions {
        max_dt,
        ..EvalOptions::of(DatasetKind::Ethl)
    }
    .validate()?;
    let assoc = association::associate(gt, est, max_dt)?;
    Ok(absolute::path_errors(
        gt,
        &assoc.est_at,
        &path_distances(gt),
    ))
}

/// `d(i)`: the ground-truth path length from frame 0 to frame `i` (m).
fn path_distances(gt: &[Stamped]) -> Vec<f64> {
    let mut d = 0.0;
    let mut out = Vec::with_capacity(gt.len());
    for (k, s) in gt.iter().enumerate() {
        if k > 0 {
            d += (s.pose.translation.vector - gt[k - 1].pose.translation.vector).norm();
        }
        out.push(d);
    }
    out
}

/// The rotation angle of a unit quaternion (rad, in `[0, pi]`).
fn rotation_angle(q: &UnitQuaternion<f64>) -> f64 {
    2.0 * q.imag().norm().atan2(q.w.abs())
}

/// Translation norm (m) and rotation angle (rad) of `a^-1 b`, the pose error between two
/// relative motions; the same for `b^-1 a`.
fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    let e = a.inverse() * b;
    (e.translation.vector.norm(), rotation_angle(&e.rotation))
}

/// Root mean square of the values; 0 for none.
fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Formats an optional value with `digits` decimals, or `n/a`.
fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "n/a".to_string(), |x| format!("{x:.digits$}"))
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let lengths: Vec<String> = self
            .segment_lengths_m
            .iter()
            .map(|l| l.to_string())
            .collect();
        let lengths = lengths.join(", ");
        writeln!(
            f,
            "frames tracked      {:.2} %  ({} of {} frames; {} of {} estimated poses unmatched)",
            self.tracked_percent,
            self.frames_tracked,
            self.frames_total,
            self.est_unmatched,
            self.est_poses
        )?;
        let p = &self.paper;
        writeln!(
            f,
            "before first loss   {:.2} %  ({} frames, {:.3} m: the paper's frames tracked)",
            p.tracked_before_loss_percent, p.frames_before_loss, p.path_length_m
        )?;
        writeln!(
            f,
            "paper's errors      {} % of distance, {} deg/m (mean pose error over those frames / their path length)",
            opt(p.trans_err_percent, 3),
            opt(p.rot_err_deg_per_m, 3)
        )?;
        let c = &self.gt_check;
        write!(
            f,
            "near ground truth   {:.2} %  ({} of {} tracked frames within {} m / {} deg",
            c.tracked_within_percent,
            c.tracked_within,
            c.tracked_within + c.tracked_beyond,
            c.within_m,
            c.within_deg
        )?;
        match c.lost_within {
            Some(n) => writeln!(f, "; {n} lost frames were within)")?,
            None => writeln!(f, ")")?,
        }
        writeln!(
            f,
            "path length         {:.3} m (ground truth)",
            self.path_length_m
        )?;
        if self.segments_used == 0 {
            writeln!(
                f,
                "trans. error        n/a (no segment of {lengths} m with a tracked start and end)"
            )?;
            writeln!(f, "rot. error          n/a")?;
        } else {
            writeln!(
                f,
                "trans. error        {} % of distance ({} segments of {lengths} m)",
                opt(self.trans_err_percent, 3),
                self.segments_used
            )?;
            writeln!(
                f,
                "rot. error          {} deg/m",
                opt(self.rot_err_deg_per_m, 3)
            )?;
        }
        writeln!(
            f,
            "ATE                 {} m (RMSE, no alignment)",
            opt(self.ate_rmse_m, 4)
        )?;
        writeln!(
            f,
            "ATE aligned         {} m (RMSE after SE(3) alignment)",
            opt(self.ate_aligned_rmse_m, 4)
        )?;
        writeln!(
            f,
            "RPE trans           {} m (RMSE; mean {} m; {} pairs, step {})",
            opt(self.rpe_trans_rmse_m, 4),
            opt(self.rpe_trans_mean_m, 4),
            self.rpe_pairs,
            self.rpe_delta
        )?;
        writeln!(
            f,
            "RPE rot             {} deg (RMSE; mean {} deg)",
            opt(self.rpe_rot_rmse_deg, 3),
            opt(self.rpe_rot_mean_deg, 3)
        )?;
        writeln!(f, "segment (m)  count  trans (%)  rot (deg/m)")?;
        for l in &self.per_length {
            writeln!(
                f,
                "{:>11}  {:>5}  {:>9}  {:>11}",
                l.length_m.to_string(),
                l.segments,
                opt(l.trans_err_percent, 3),
                opt(l.rot_err_deg_per_m, 3)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
