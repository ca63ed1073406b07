//! The pinhole camera model of the paper (its equations 1 and 2), per pyramid level,
//! and the depth source behind it: metric depth (RGB-D) or stereo disparity.

use crate::math::Vec3;

/// Pinhole intrinsics in pixels. `fy` may be negative (the ICL-NUIM camera of ETHL).
///
/// Pixel coordinates are those of pixel centres: pixel `(x, y)` covers `[x - 0.5, x + 0.5)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Focal length along u.
    pub fx: f32,
    /// Focal length along v.
    pub fy: f32,
    /// Principal point u.
    pub cx: f32,
    /// Principal point v.
    pub cy: f32,
}

impl PinholeCamera {
    /// Builds a camera from its intrinsics.
    pub const fn new(fx: f32, fy: f32, cx: f32, cy: f32) -> Self {
        PinholeCamera { fx, fy, cx, cy }
    }

    /// The paper's equation 1: pixel of a point in front of the camera, `None` behind it.
    pub fn project(&self, p: Vec3) -> Option<[f32; 2]> {
        if p.z <= 1e-6 {
            return None;
        }
        let iz = 1.0 / p.z;
        Some([self.fx * p.x * iz + self.cx, self.fy * p.y * iz + self.cy])
    }

    /// The paper's equation 2: the point at depth `z` (along the optical axis) behind pixel `(u, v)`.
    pub fn unproject(&self, u: f32, v: f32, z: f32) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// Intrinsics of pyramid level `level`, where each level halves the previous one with
    /// pixel centres kept consistent: `u_l = (u_0 + 0.5) / 2^l - 0.5`.
    ///
    /// Any `level` is accepted: the scale `2^-level` is exact (a power of two) and reaches
    /// zero from level 150 on, where the focal lengths become zero (an invalid camera,
    /// see [`PinholeCamera::is_valid`]).
    pub fn at_level(&self, level: usize) -> PinholeCamera {
        // 2^-150 already rounds to zero, so the clamp changes nothing.
        let s = libm::scalbnf(1.0, -(level.min(150) as i32));
        PinholeCamera {
            fx: self.fx * s,
            fy: self.fy * s,
            cx: (self.cx + 0.5) * s - 0.5,
            cy: (self.cy + 0.5) * s - 0.5,
        }
    }

    /// True when all intrinsics are finite and the focal lengths non-zero.
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx != 0.0
            && self.fy != 0.0
    }
}

/// What the per-pixel range values of a frame mean, and their noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DepthSource {
    /// Metric depth along the optical axis (RGB-D), with noise `sigma(z) = sigma0 + k z^2` metres
    /// (the usual structured-light model; `k = 0` gives the paper's constant 0.01 m).
    Metric {
        /// Constant part of the depth noise (m).
        sigma0: f32,
        /// Quadratic part of the depth noise (1/m).
        k: f32,
    },
    /// Stereo disparity in pixels of the level-0 image, `z = fx * baseline / d`.
    Disparity {
        /// Focal length times baseline (pixels x metres).
        fx_baseline: f32,
        /// Disparity noise (pixels).
        sigma_px: f32,
    },
}

impl DepthSource {
    /// The paper's RGB-D setting: constant 0.01 m depth noise.
    pub const RGBD: DepthSource = DepthSource::Metric {
        sigma0: 0.01,
        k: 0.0,
    };

    /// Depth in metres of a raw value, `None` when the value is not a valid measurement
    /// (NaN, infinite, zero or negative).
    pub fn depth(&self, raw: f32) -> Option<f32> {
        if !raw.is_finite() || raw <= 0.0 {
            return None;
        }
        let z = match *self {
            DepthSource::Metric { .. } => raw,
            DepthSource::Disparity { fx_baseline, .. } => fx_baseline / raw,
        };
        z.is_finite().then_some(z)
    }

    /// Standard deviation of the depth `z` (metres) implied by the raw-value noise.
    pub fn depth_sigma(&self, z: f32) -> f32 {
        match *self {
            DepthSource::Metric { sigma0, k } => sigma0 + k * z * z,
            // |dz/dd| = z^2 / (fx b).
            DepthSource::Disparity {
                fx_baseline,
                sigma_px,
            } => sigma_px * z * z / fx_baseline,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_inverts_unproject() {
        let cam = PinholeCamera::new(481.2, -480.0, 319.5, 239.5);
        let p = cam.unproject(100.25, 50.5, 2.5);
        let uv = cam.project(p).unwrap();
        assert!((uv[0] - 100.25).abs() < 1e-4 && (uv[1] - 50.5).abs() < 1e-4);
        assert!(cam.project(Vec3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn level_intrinsics_keep_pixel_centres() {
        let cam = PinholeCamera::new(200.0, 200.0, 127.5, 95.5);
        let l1 = cam.at_level(1);
        // The centre of the level-0 image maps to the centre of the level-1 image.
        assert_eq!((l1.cx, l1.cy), (63.5, 47.5));
        assert_eq!(l1.fx, 100.0);
        let p = Vec3::new(0.3, -0.2, 2.0);
        let u0 = cam.project(p).unwrap();
        let u1 = l1.project(p).unwrap();
        assert!(((u0[0] + 0.5) / 2.0 - 0.5 - u1[0]).abs() < 1e-4);
        // The scale is exactly 2^-level, also past the range of a `u32` shift.
        for l in 0..6 {
            assert_eq!(cam.at_level(l).fx, 200.0 / (1u32 << l) as f32);
        }
        for l in [32, 40, 63] {
            assert_eq!(cam.at_level(l).fx, 200.0 / (1u64 << l) as f32);
        }
        for huge in [150, 1000, usize::MAX] {
            let c = cam.at_level(huge);
            assert!(c.fx == 0.0 && c.cx == -0.5 && !c.is_valid());
        }
    }

    #[test]
    fn depth_sources() {
        let m = DepthSource::RGBD;
        assert_eq!(m.depth(2.0), Some(2.0));
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert_eq!(m.depth(bad), None);
        }
        let d = DepthSource::Disparity {
            fx_baseline: 100.0,
            sigma_px: 0.5,
        };
        assert_eq!(d.depth(50.0), Some(2.0));
        assert!((d.depth_sigma(2.0) - 0.02).abs() < 1e-7);
    }
}
