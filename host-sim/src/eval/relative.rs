//! Relative pose error as `evo_rpe` computes it by default.

use super::pose_error;
use crate::data::trajectory::Stamped;
use crate::Pose;

/// RPE statistics.
pub(crate) struct Rpe {
    /// Number of pairs.
    pub pairs: usize,
    /// Translation RMSE (m).
    pub trans_rmse_m: Option<f64>,
    /// Translation mean (m).
    pub trans_mean_m: Option<f64>,
    /// Rotation angle RMSE (deg).
    pub rot_rmse_deg: Option<f64>,
    /// Rotation angle mean (deg).
    pub rot_mean_deg: Option<f64>,
}

/// The RPE over pairs (`k`, `k + delta`) of the list of tracked frames; `delta >= 1`.
pub(crate) fn rpe(gt: &[Stamped], est_at: &[Option<Pose>], delta: usize) -> Rpe {
    let tracked: Vec<(&Pose, &Pose)> = gt
        .iter()
        .zip(est_at)
        .filter_map(|(g, e)| e.as_ref().map(|e| (&g.pose, e)))
        .collect();
    let (mut n, mut t_sq, mut t_sum, mut r_sq, mut r_sum) = (0usize, 0.0, 0.0, 0.0, 0.0);
    for (a, b) in tracked.iter().zip(tracked.iter().skip(delta)) {
        let gt_rel = a.0.inverse() * b.0;
        let est_rel = a.1.inverse() * b.1;
        let (t, r) = pose_error(&gt_rel, &est_rel);
        let r = r.to_degrees();
        n += 1;
        t_sq += t * t;
        t_sum += t;
        r_sq += r * r;
        r_sum += r;
    }
    let stat = |s: f64, sqrt: bool| {
        (n > 0).then(|| {
            let m = s / n as f64;
            if sqrt {
                m.sqrt()
            } else {
                m
            }
        })
    };
    Rpe {
        pairs: n,
        trans_rmse_m: stat(t_sq, true),
        trans_mean_m: stat(t_sum, false),
        rot_rmse_deg: stat(r_sq, true),
        rot_mean_deg: stat(r_sum, false),
    }
}
