//! Keyframes: the selected reference points of each pyramid level, with everything the
//! inverse compositional solver needs precomputed once per keyframe.
//!
//! Selection (per level): a pixel is a candidate when it is at least 4 pixels from the
//! border, has a valid depth, and its intensity gradient magnitude (central differences,
//! intensity units per pixel) is at least [`SelectConfig::min_gradient`]. When there are
//! more candidates than the level's cap, the image is cut into square cells (as few as
//! the cap allows) and only the strongest candidate of each cell is kept, so the points
//! stay spread over the whole image and the cost per frame is bounded. A pixel whose
//! intensity or gradient involves a masked (saturated, NaN) pixel is never a candidate.

use crate::camera::{DepthSource, PinholeCamera};
use crate::lie::Se3;
use crate::math::Vec3;
use crate::pyramid::{level_offset, MAX_LEVELS};

/// One reference point of a keyframe level.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KeyPoint {
    /// The point in the keyframe's camera frame (metres).
    pub p: [f32; 3],
    /// Reference intensity in `[0, 1]`.
    pub intensity: f32,
    /// Reference intensity gradient `(d/du, d/dv)` per pixel.
    pub grad: [f32; 2],
    /// Standard deviation of the point's depth (metres).
    pub depth_sigma: f32,
    /// `d intensity / d xi` for `xi = (rho, phi)` at the reference pose (the inverse
    /// compositional Jacobian, computed once per keyframe).
    pub jacobian: [f32; 6],
}

impl KeyPoint {
    /// A point with every field zero (for static storage).
    pub const ZERO: KeyPoint = KeyPoint {
        p: [0.0; 3],
        intensity: 0.0,
        grad: [0.0; 2],
        depth_sigma: 0.0,
        jacobian: [0.0; 6],
    };

    /// Number of `f32` values in a serialized point (in field order).
    pub const FLOATS: usize = 13;

    /// The fields in declaration order (for map files).
    pub fn to_floats(&self) -> [f32; Self::FLOATS] {
        let mut f = [0.0; Self::FLOATS];
        f[..3].copy_from_slice(&self.p);
        f[3] = self.intensity;
        f[4..6].copy_from_slice(&self.grad);
        f[6] = self.depth_sigma;
        f[7..].copy_from_slice(&self.jacobian);
        f
    }

    /// Inverse of [`KeyPoint::to_floats`].
    pub fn from_floats(f: &[f32; Self::FLOATS]) -> KeyPoint {
        let mut k = KeyPoint {
            intensity: f[3],
            depth_sigma: f[6],
            ..KeyPoint::default()
        };
        k.p.copy_from_slice(&f[..3]);
        k.grad.copy_from_slice(&f[4..6]);
        k.jacobian.copy_from_slice(&f[7..]);
        k
    }
}

/// The inverse compositional Jacobian of a point `p` with gradient `(gx, gy)` for `cam`.
pub fn point_jacobian(cam: &PinholeCamera, p: Vec3, gx: f32, gy: f32) -> [f32; 6] {
    let iz = 1.0 / p.z;
    let a = gx * cam.fx * iz;
    let b = gy * cam.fy * iz;
    let c = -(a * p.x + b * p.y) * iz;
    let g = Vec3::new(a, b, c);
    let r = p.cross(g);
    [a, b, c, r.x, r.y, r.z]
}

/// Point selection settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SelectConfig {
    /// Minimum gradient magnitude (intensity in `[0, 1]` per pixel). The reference's
    /// threshold of 0.1 on half the Sobel response equals 0.0125 here.
    pub min_gradient: f32,
    /// Maximum points per level (level 0 first); also bounded by the storage given.
    pub max_points: [usize; MAX_LEVELS],
    /// Depths outside `[min_depth, max_depth]` metres are not used.
    pub min_depth: f32,
    /// See `min_depth`.
    pub max_depth: f32,
}

/// A keyframe as the solver sees it: its pose and per-level points (borrowed, so the
/// points can live in RAM, in a map file buffer, or in flash).
#[derive(Clone, Copy, Debug)]
pub struct KeyframeView<'a> {
    /// Keyframe camera to world.
    pub camera_to_world: Se3,
    /// Points of each level (level 0 first); unused levels are empty.
    pub levels: [&'a [KeyPoint]; MAX_LEVELS],
    /// Points of the camera's own image at the finest level, for the refinement of a
    /// CAT's pose ([`crate::vo::Config::refine`]); empty without one.
    pub raw: &'a [KeyPoint],
}

impl KeyframeView<'_> {
    /// Total points over all levels and the raw image's.
    pub fn point_count(&self) -> usize {
        self.levels.iter().map(|l| l.len()).sum::<usize>() + self.raw.len()
    }
}

/// The input of [`select_level`]: one pyramid level.
pub struct LevelInput<'a> {
    /// Intensities of the level.
    pub image: &'a [f32],
    /// Depths of the level (metres or disparity, as `source` says).
    pub depth: &'a [f32],
    /// Width of the level.
    pub width: usize,
    /// Height of the level.
    pub height: usize,
    /// Intrinsics of the level.
    pub camera: PinholeCamera,
    /// How to read `depth`. Disparities stay in level-0 pixels at every level.
    pub source: DepthSource,
}

fn gradient(img: &[f32], w: usize, x: usize, y: usize) -> (f32, f32) {
    let i = y * w + x;
    (
        0.5 * (img[i + 1] - img[i - 1]),
        0.5 * (img[i + w] - img[i - w]),
    )
}

fn candidate(
    input: &LevelInput<'_>,
    cfg: &SelectConfig,
    x: usize,
    y: usize,
) -> Option<(f32, f32, f32, f32)> {
    let raw = input.depth[y * input.width + x];
    let z = input.source.depth(raw)?;
    if !(z >= cfg.min_depth && z <= cfg.max_depth) {
        return None;
    }
    let (gx, gy) = gradient(input.image, input.width, x, y);
    let g2 = gx * gx + gy * gy;
    // A masked (NaN) intensity at the pixel or a neighbour makes it no candidate.
    (g2 >= cfg.min_gradient * cfg.min_gradient
        && g2.is_finite()
        && input.image[y * input.width + x].is_finite())
    .then_some((z, gx, gy, g2))
}

fn make_point(input: &LevelInput<'_>, x: usize, y: usize, z: f32, gx: f32, gy: f32) -> KeyPoint {
    let p = input.camera.unproject(x as f32, y as f32, z);
    KeyPoint {
        p: p.to_array(),
        intensity: input.image[y * input.width + x],
        grad: [gx, gy],
        depth_sigma: input.source.depth_sigma(z),
        jacobian: point_jacobian(&input.camera, p, gx, gy),
    }
}

/// Selects the points of one level into `out`, returning how many were written
/// (at most `min(out.len(), cap)`).
///
/// Selects nothing (returns 0) when `input.image` or `input.depth` holds fewer than
/// `width * height` samples (or that product overflows): the sizes are checked once here,
/// not per pixel.
pub fn select_level(
    input: &LevelInput<'_>,
    cfg: &SelectConfig,
    cap: usize,
    out: &mut [KeyPoint],
) -> usize {
    let cap = cap.min(out.len());
    let (w, h) = (input.width, input.height);
    let fits = w
        .checked_mul(h)
        .is_some_and(|n| input.image.len() >= n && input.depth.len() >= n);
    if cap == 0 || w < 5 || h < 5 || !fits {
        return 0;
    }
    // Whether every candidate fits: counted until the count passes the cap.
    let mut total = 0usize;
    'count: for y in 4..h - 4 {
        for x in 4..w - 4 {
            total += candidate(input, cfg, x, y).is_some() as usize;
            if total > cap {
                break 'count;
            }
        }
    }
    let mut n = 0;
    if total <= cap {
        for y in 4..h - 4 {
            for x in 4..w - 4 {
                if let Some((z, gx, gy, _)) = candidate(input, cfg, x, y) {
                    out[n] = make_point(input, x, y, z, gx, gy);
                    n += 1;
                }
            }
        }
        return n;
    }
    // Smallest cell size whose cell count fits the cap.
    let mut cell = 2;
    while w.div_ceil(cell) * h.div_ceil(cell) > cap {
        cell += 1;
    }
    for cy in (0..h).step_by(cell) {
        for cx in (0..w).step_by(cell) {
            let mut best: Option<(usize, usize, f32, f32, f32, f32)> = None;
            for y in cy.max(4)..(cy + cell).min(h - 4) {
                for x in cx.max(4)..(cx + cell).min(w - 4) {
                    if let Some((z, gx, gy, g2)) = candidate(input, cfg, x, y) {
                        if best.is_none_or(|b| g2 > b.5) {
                            best = Some((x, y, z, gx, gy, g2));
                        }
                    }
                }
            }
            if let Some((x, y, z, gx, gy, _)) = best {
                out[n] = make_point(input, x, y, z, gx, gy);
                n += 1;
            }
        }
    }
    n
}

/// The slice of level `level` inside a pyramid buffer whose size the caller has checked
/// (`level < MAX_LEVELS`, `buf` at least [`crate::pyramid::pyramid_len`] long).
pub(crate) fn level_slice(buf: &[f32], width: usize, height: usize, level: usize) -> &[f32] {
    let start = level_offset(width, height, level);
    &buf[start..start + (width >> level) * (height >> level)]
}
