//! Absolute errors: per-frame errors, ATE and the rigid alignment behind the aligned ATE.

use super::{rms, rotation_angle, PathError};
use crate::data::trajectory::Stamped;
use crate::{Error, Pose, Result};
use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The absolute error of every tracked frame (no alignment), in frame order.
pub(crate) fn path_errors(gt: &[Stamped], est_at: &[Option<Pose>], dist: &[f64]) -> Vec<PathError> {
    gt.iter()
        .zip(est_at)
        .zip(dist)
        .enumerate()
        .filter_map(|(frame, ((g, e), &d))| {
            e.as_ref().map(|e| PathError {
                frame,
                t: g.t,
                distance_m: d,
                trans_err_m: (e.translation.vector - g.pose.translation.vector).norm(),
                rot_err_deg: rotation_angle(&(g.pose.rotation.inverse() * e.rotation)).to_degrees(),
            })
        })
        .collect()
}

/// The position RMSE of the tracked frames after [`align_se3`] of the estimated positions
/// onto the ground-truth ones.
pub(crate) fn aligned_rmse(gt: &[Stamped], est_at: &[Option<Pose>]) -> Result<f64> {
    let (from, to): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = gt
        .iter()
        .zip(est_at)
        .filter_map(|(g, e)| e.map(|e| (e.translation.vector, g.pose.translation.vector)))
        .unzip();
    let t = align_se3(&from, &to).ok_or_else(|| {
        Error::Invalid("the rigid alignment of the estimate failed (non-finite positions)".into())
    })?;
    Ok(rms(from
        .iter()
        .zip(&to)
        .map(|(f, g)| ((t * Point3::from(*f)).coords - g).norm())))
}

/// The rigid transform `T` (rotation and translation, no scale) minimising
/// `sum |to_k - T from_k|^2`, by Horn's/Umeyama's closed form: the SVD `U D V^T` of the
/// cross-covariance of the centred points gives `R = U S V^T`, with `S = diag(1, 1, +-1)`
/// choosing a proper rotation, and `t = mean(to) - R mean(from)`. For collinear points the
/// rotation about the line is arbitrary, which leaves the residuals unchanged.
///
/// Returns `None` when the slices are empty or differ in length, or a value is not finite.
///
/// ```
/// use host_sim::eval::align_se3;
/// use host_sim::Pose;
/// use nalgebra::Vector3;
/// let motion = Pose::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
/// let from = [Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()];
/// let to: Vec<_> = from.iter().map(|p| motion * nalgebra::Point3::from(*p)).map(|p| p.coords).collect();
/// let t = align_se3(&from, &to).unwrap();
/// assert!((t.to_homogeneous() - motion.to_homogeneous()).norm() < 1e-9);
/// ```
pub fn align_se3(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<Pose> {
    if from.is_empty() || from.len() != to.len() {
        return None;
    }
    let n = from.len() as f64;
    let mean_from = from.iter().sum::<Vector3<f64>>() / n;
    let mean_to = to.iter().sum::<Vector3<f64>>() / n;
    let cov: Matrix3<f64> = from
        .iter()
        .zip(to)
        .map(|(f, t)| (t - mean_to) * (f - mean_from).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    if !cov
        .iter()
        .chain(mean_from.iter())
        .chain(mean_to.iter())
        .all(|v| v.is_finite())
    {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = Matrix3::identity();
    // Singular values are sorted in descending order: flip the least significant axis.
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(u * s * v_t);
    let t = mean_to - r * mean_from;
    Some(Pose::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}
