//! Trajectories in the TUM format (`timestamp tx ty tz qx qy qz qw`, camera-to-world),
//! as written by TUM's tools and read by `evo`.

use crate::{Error, Pose, Result};
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use std::path::Path;

/// A pose with its timestamp (seconds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamped {
    /// Time in seconds.
    pub t: f64,
    /// Camera-to-world pose.
    pub pose: Pose,
}

/// How far a quaternion's norm may be from 1 before it is rejected (file precision is ~1e-4..1e-7).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

/// Reads a TUM trajectory. Lines starting with `#` and blank lines are skipped.
///
/// # Errors
/// A malformed line, a non-finite value, a non-unit quaternion or decreasing timestamps,
/// each naming the file and line; an empty file.
pub fn read_tum(path: &Path) -> Result<Vec<Stamped>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out: Vec<Stamped> = Vec::new();
    for (lineno, line) in super::content_lines(&text) {
        let lineno = Some(lineno);
        let vals: std::result::Result<Vec<f64>, _> =
            line.split_whitespace().map(str::parse::<f64>).collect();
        let v = vals.map_err(|_| {
            Error::format(
                path,
                lineno,
                "expected 8 numbers: timestamp tx ty tz qx qy qz qw",
            )
        })?;
        if v.len() != 8 {
            return Err(Error::format(
                path,
                lineno,
                format!(
                    "expected 8 numbers (timestamp tx ty tz qx qy qz qw), found {}",
                    v.len()
                ),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::format(path, lineno, "non-finite value"));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        let n = q.norm();
        if (n - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(Error::format(
                path,
                lineno,
                format!("quaternion norm is {n:.6}, not 1"),
            ));
        }
        if let Some(prev) = out.last() {
            if v[0] < prev.t {
                return Err(Error::format(path, lineno, "timestamps must not decrease"));
            }
        }
        out.push(Stamped {
            t: v[0],
            pose: Pose::from_parts(
                Translation3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(q),
            ),
        });
    }
    if out.is_empty() {
        return Err(Error::format(path, None, "no poses in trajectory"));
    }
    Ok(out)
}

/// Formats one TUM trajectory line (no newline).
pub fn tum_line(s: &Stamped) -> String {
    let t = s.pose.translation.vector;
    let q = s.pose.rotation.quaternion();
    format!(
        "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
        s.t, t.x, t.y, t.z, q.i, q.j, q.k, q.w
    )
}

/// Writes a TUM trajectory with a comment header.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_tum(path: &Path, poses: &[Stamped]) -> Result<()> {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw (camera to world)\n");
    for p in poses {
        s += &tum_line(p);
        s.push('\n');
    }
    std::fs::write(path, s).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn round_trip_and_errors() {
        let dir = std::env::temp_dir().join(format!("host-sim-traj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.txt");
        let poses: Vec<Stamped> = (0..5)
            .map(|i| Stamped {
                t: i as f64 * 0.1,
                pose: Pose::new(
                    Vector3::new(i as f64, 0.5, -1.0),
                    Vector3::new(0.1 * i as f64, 0.2, 0.0),
                ),
            })
            .collect();
        write_tum(&path, &poses).unwrap();
        let back = read_tum(&path).unwrap();
        assert_eq!(back.len(), 5);
        for (a, b) in poses.iter().zip(&back) {
            assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-8);
            assert!(a.pose.rotation.angle_to(&b.pose.rotation) < 1e-8);
        }
        for (text, want) in [
            ("0 1 2 3 0 0 0 1\n1 2 3\n", "t.txt:2"),
            ("0 1 2 3 0 0 0 2\n", "quaternion norm"),
            ("0 1 2 3 0 0 0 x\n", "t.txt:1"),
            ("# only a comment\n", "no poses"),
            ("1 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n", "decrease"),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = read_tum(&path).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
