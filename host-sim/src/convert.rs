//! Conversions between the host's double-precision types and the core's `f32` types, and
//! small parsers shared by the commands.

use crate::data::camera::Camera;
use crate::{Error, Pose, Result};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
use tracker_core::{Mat3, PinholeCamera, Se3, So3, Vec3};

/// A host pose as the core's `Se3`.
pub fn to_se3(p: &Pose) -> Se3 {
    let r = p.rotation.to_rotation_matrix();
    let m = r.matrix();
    let mut out = Mat3::IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            out.0[i][j] = m[(i, j)] as f32;
        }
    }
    let t = p.translation.vector;
    Se3::new(
        So3 { matrix: out }.normalized(),
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
    )
}

/// The core's `Se3` as a host pose.
pub fn to_pose(t: &Se3) -> Pose {
    let m = &t.rotation.matrix.0;
    let r = Matrix3::from_fn(|i, j| m[i][j] as f64);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    let v = t.translation;
    Pose::from_parts(Translation3::new(v.x as f64, v.y as f64, v.z as f64), rot)
}

/// The core's pinhole model of an (undistorted) host camera.
///
/// # Errors
/// [`Error::Invalid`] when the camera still has a distortion model (undistort first).
pub fn pinhole(c: &Camera) -> Result<PinholeCamera> {
    if c.is_distorted() {
        return Err(Error::Invalid(
            "the tracker needs undistorted images (camera has distortion)".into(),
        ));
    }
    Ok(PinholeCamera::new(
        c.fx as f32,
        c.fy as f32,
        c.cx as f32,
        c.cy as f32,
    ))
}

/// Largest image side any command accepts.
pub const MAX_SIDE: usize = 8192;

/// Parses `WxH` (for example `320x240`) into positive `(width, height)`, each at most [`MAX_SIDE`].
///
/// # Errors
/// [`Error::Usage`] naming the text and what is wrong.
pub fn parse_size(text: &str) -> Result<(usize, usize)> {
    let bad = |why: &str| {
        Error::Usage(format!(
            "--size {text:?}: {why}; expected WxH with positive integers, e.g. 320x240"
        ))
    };
    let (w, h) = text
        .trim()
        .split_once(['x', 'X'])
        .ok_or_else(|| bad("no 'x'"))?;
    let w: usize = w.trim().parse().map_err(|_| bad("width is not a number"))?;
    let h: usize = h
        .trim()
        .parse()
        .map_err(|_| bad("height is not a number"))?;
    if w == 0 || h == 0 {
        return Err(bad("sides must be positive"));
    }
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(bad("sides must be at most 8192"));
    }
    Ok((w, h))
}

/// Parses the comma-separated `--conditions` list `text`, each entry with `parse`; an
/// empty entry and two entries of the same `name` are errors (the renderer's and
/// `relight`'s lists).
///
/// # Errors
/// [`Error::Usage`] naming the list and the bad entry, and what `parse` returns.
pub fn parse_condition_list<T>(
    text: &str,
    parse: impl Fn(&str) -> Result<T>,
    name: impl Fn(&T) -> String,
) -> Result<Vec<T>> {
    let mut out: Vec<T> = Vec::new();
    for part in text.split(',') {
        if part.trim().is_empty() {
            return Err(Error::Usage(format!(
                "--conditions {text:?}: empty entry in the comma-separated list"
            )));
        }
        let c = parse(part).map_err(|e| match e {
            Error::Usage(m) => Error::Usage(format!("--conditions {text:?}: {m}")),
            other => other,
        })?;
        if out.iter().any(|o| name(o) == name(&c)) {
            return Err(Error::Usage(format!(
                "--conditions {text:?}: {} is listed twice",
                name(&c)
            )));
        }
        out.push(c);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn pose_round_trip() {
        let p = Pose::new(Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.3, -0.2, 1.1));
        let back = to_pose(&to_se3(&p));
        assert!((back.translation.vector - p.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&p.rotation) < 1e-6);
    }

    #[test]
    fn sizes() {
        assert_eq!(parse_size("256x192").unwrap(), (256, 192));
        for bad in ["", "256", "0x5", "ax2", "2x-1"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }
}
