//! Matching estimated poses to ground-truth frames by nearest timestamp.

use crate::data::trajectory::Stamped;
use crate::{Error, Pose, Result};

/// The estimate laid out over the ground-truth frames.
pub(crate) struct Association {
    /// For each ground-truth frame, the estimated pose matched to it.
    pub est_at: Vec<Option<Pose>>,
    /// Estimated poses matched to no frame.
    pub unmatched: usize,
}

/// Matches each estimated pose to the ground-truth frame nearest in time, within `max_dt`
/// (ties: the earlier frame); of several poses on one frame the nearest in time is kept
/// (ties: the earlier pose). `max_dt` must be finite and non-negative.
///
/// # Errors
/// [`Error::Invalid`] for an empty trajectory, a non-finite or decreasing ground-truth
/// timestamp, or when no pose matches.
pub(crate) fn associate(gt: &[Stamped], est: &[Stamped], max_dt: f64) -> Result<Association> {
    if gt.is_empty() {
        return Err(Error::Invalid("the ground truth has no poses".into()));
    }
    if est.is_empty() {
        return Err(Error::Invalid("the estimate has no poses".into()));
    }
    if let Some(k) =
        (0..gt.len()).find(|&k| !gt[k].t.is_finite() || (k > 0 && gt[k].t < gt[k - 1].t))
    {
        return Err(Error::Invalid(format!(
            "ground-truth timestamp {} (pose {}) is not finite or decreases",
            gt[k].t,
            k + 1
        )));
    }
    for (what, traj) in [("ground-truth", gt), ("estimated", est)] {
        if let Some(k) = traj.iter().position(|s| !pose_is_finite(&s.pose)) {
            return Err(Error::Invalid(format!(
                "{what} pose {} (t = {}) is not finite",
                k + 1,
                traj[k].t
            )));
        }
    }
    // For each frame: (estimate index, |dt|) of the pose kept so far.
    let mut best: Vec<Option<(usize, f64)>> = vec![None; gt.len()];
    for (e, s) in est.iter().enumerate() {
        let Some((frame, dt)) = nearest_frame(gt, s.t) else {
            continue;
        };
        if dt > max_dt {
            continue;
        }
        match best[frame] {
            Some((_, kept)) if kept <= dt => {}
            _ => best[frame] = Some((e, dt)),
        }
    }
    let matched = best.iter().flatten().count();
    if matched == 0 {
        return Err(Error::Invalid(format!(
            "none of the {} estimated poses ({:.3} to {:.3} s) is within {} s of a ground-truth \
             timestamp ({} frames, {:.3} to {:.3} s)",
            est.len(),
            est[0].t,
            est[est.len() - 1].t,
            max_dt,
            gt.len(),
            gt[0].t,
            gt[gt.len() - 1].t
        )));
    }
    Ok(Association {
        est_at: best.iter().map(|b| b.map(|(e, _)| est[e].pose)).collect(),
        unmatched: est.len() - matched,
    })
}

/// The frame nearest to time `t` and the absolute time difference; `None` for a non-finite `t`.
fn nearest_frame(gt: &[Stamped], t: f64) -> Option<(usize, f64)> {
    if !t.is_finite() {
        return None;
    }
    let after = gt.partition_point(|g| g.t < t);
    let mut best: Option<(usize, f64)> = None;
    // The last frame before `t` first, so that it wins a tie.
    for k in [after.checked_sub(1), Some(after)].into_iter().flatten() {
        if let Some(g) = gt.get(k) {
            let dt = (g.t - t).abs();
            if best.is_none_or(|(_, b)| dt < b) {
                best = Some((k, dt));
            }
        }
    }
    best
}

fn pose_is_finite(p: &Pose) -> bool {
    p.translation
        .vector
        .iter()
        .chain(p.rotation.coords.iter())
        .all(|v| v.is_finite())
}
