//! KITTI-style segment errors, with a segment starting at every frame.

use super::{pose_error, LengthError};
use crate::data::trajectory::Stamped;
use crate::Pose;

/// Segment errors over all lengths and per length.
pub(crate) struct SegmentErrors {
    /// Counted (start frame, length) pairs over all lengths.
    pub count: usize,
    /// Mean translational error (%), `None` without a pair.
    pub trans_err_percent: Option<f64>,
    /// Mean rotational error (deg/m), `None` without a pair.
    pub rot_err_deg_per_m: Option<f64>,
    /// Per segment length, in the order given.
    pub per_length: Vec<LengthError>,
}

/// The segment errors of the estimate `est_at` (per frame) against `gt`, with `dist` the
/// ground-truth path length to each frame and `lengths` positive segment lengths (m).
pub(crate) fn segment_errors(
    gt: &[Stamped],
    est_at: &[Option<Pose>],
    dist: &[f64],
    lengths: &[f64],
) -> SegmentErrors {
    let n = gt.len();
    let (mut count, mut trans_sum, mut rot_sum) = (0usize, 0.0, 0.0);
    let mut per_length = Vec::with_capacity(lengths.len());
    for &len in lengths {
        let (mut c, mut ts, mut rs) = (0usize, 0.0, 0.0);
        // `j` only moves forward: d(j) - d(i) >= len needs a later `j` for a later `i`.
        let mut j = 0;
        for i in 0..n {
            j = j.max(i);
            while j < n && dist[j] - dist[i] < len {
                j += 1;
            }
            if j == n {
                break;
            }
            let (Some(ei), Some(ej)) = (&est_at[i], &est_at[j]) else {
                continue;
            };
            let gt_rel = gt[i].pose.inverse() * gt[j].pose;
            let est_rel = ei.inverse() * ej;
            let (t_err, r_err) = pose_error(&est_rel, &gt_rel);
            ts += t_err / len;
            rs += r_err / len;
            c += 1;
        }
        per_length.push(LengthError {
            length_m: len,
            segments: c,
            trans_err_percent: mean(ts, c).map(|v| v * 100.0),
            rot_err_deg_per_m: mean(rs, c).map(f64::to_degrees),
        });
        count += c;
        trans_sum += ts;
        rot_sum += rs;
    }
    SegmentErrors {
        count,
        trans_err_percent: mean(trans_sum, count).map(|v| v * 100.0),
        rot_err_deg_per_m: mean(rot_sum, count).map(f64::to_degrees),
        per_length,
    }
}

fn mean(sum: f64, n: usize) -> Option<f64> {
    (n > 0).then(|| sum / n as f64)
}
