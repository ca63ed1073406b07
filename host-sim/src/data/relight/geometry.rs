//! Surface geometry of one frame from its depth map: viewing rays, hole filling,
//! edge-aware smoothing and normals (see the module documentation of [`super`] for the
//! equations).

use crate::data::camera::Camera;
use crate::data::image::bilinear;
use crate::data::preprocess::distort;

/// Iterations of the fixed-point undistortion of a pixel's normalised coordinates.
const UNDISTORT_ITERATIONS: usize = 20;
/// Relaxation sweeps over the filled pixels at each level of the hole filling.
const FILL_SWEEPS: usize = 30;

/// The undistorted normalised coordinates `(x, y)` of every pixel (the ray through
/// pixel `(u, v)` is `(x, y, 1)`), and the projection back to pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Rays {
    camera: Camera,
    width: usize,
    height: usize,
    xy: Vec<[f32; 2]>,
    bounds: [f64; 4],
}

impl Rays {
    /// The rays of a `width x height` image taken with `camera`. With distortion, each
    /// pixel's distorted normalised coordinates `d` are undistorted by the fixed-point
    /// iteration `x <- x + d - distort(x)` from `x = d`.
    pub fn new(camera: &Camera, width: usize, height: usize) -> Rays {
        let dist = camera.distortion.filter(|_| camera.is_distorted());
        let mut xy = Vec::with_capacity(width * height);
        for v in 0..height {
            let yd = (v as f64 - camera.cy) / camera.fy;
            for u in 0..width {
                let xd = (u as f64 - camera.cx) / camera.fx;
                let (mut x, mut y) = (xd, yd);
                if let Some(d) = &dist {
                    for _ in 0..UNDISTORT_ITERATIONS {
                        let (px, py) = distort(d, x, y);
                        x += xd - px;
                        y += yd - py;
                    }
                }
                xy.push([x as f32, y as f32]);
            }
        }
        let mut bounds = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
        for &[x, y] in &xy {
            let (x, y) = (f64::from(x), f64::from(y));
            bounds = [
                bounds[0].min(x),
                bounds[1].max(x),
                bounds[2].min(y),
                bounds[3].max(y),
            ];
        }
        Rays {
            camera: *camera,
            width,
            height,
            xy,
            bounds,
        }
    }

    /// The smallest and largest normalised coordinates of the image's pixels:
    /// `[x_min, x_max, y_min, y_max]`.
    pub fn bounds(&self) -> [f64; 4] {
        self.bounds
    }

    /// Image width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Normalised coordinates of pixel index `i` (`v * width + u`).
    pub fn xy(&self, i: usize) -> [f32; 2] {
        self.xy[i]
    }

    /// The pixel `(u, v)` (continuous, pixel centres at integers) that normalised
    /// coordinates `(x, y)` project to, with the camera's distortion.
    pub fn project(&self, x: f64, y: f64) -> (f64, f64) {
        let c = &self.camera;
        let (xd, yd) = match c.distortion.filter(|_| c.is_distorted()) {
            Some(d) => distort(&d, x, y),
            None => (x, y),
        };
        (c.fx * xd + c.cx, c.fy * yd + c.cy)
    }
}

/// How depth becomes surfaces.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GeometryParams {
    /// Half width (pixels) of the edge-aware box filter on inverse depth.
    pub smooth_radius: usize,
    /// Pixel distance of the finite differences that give the normals.
    pub normal_step: usize,
    /// Relative inverse-depth difference beyond which two samples are on different
    /// surfaces (a depth edge): `|w_j - w_i| > edge w_i`.
    pub edge: f32,
}

impl GeometryParams {
    /// Defaults for images `width` pixels wide: a smoothing radius of `width / 64`
    /// pixels (10 at 640, 2 at 128) and a normal step of `width / 128` (at least 1),
    /// edges at 4 %.
    pub fn for_width(width: usize) -> GeometryParams {
        GeometryParams {
            smooth_radius: (width / 64).max(1),
            normal_step: (width / 128).max(1),
            edge: 0.04,
        }
    }
}

/// The surfaces one depth map shows, in the camera frame (x right, y down, z forward).
#[derive(Clone, Debug, PartialEq)]
pub struct Geometry {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Inverse depth `w = 1 / z` (1/m) at every pixel after hole filling and smoothing;
    /// always positive.
    pub inv_depth: Vec<f32>,
    /// Whether the pixel had a measured depth (false: filled).
    pub measured: Vec<bool>,
    /// Unit normals facing the camera.
    pub normals: Vec<[f32; 3]>,
}

impl Geometry {
    /// The geometry of the depth map `depth` (metres along the optical axis, `0` or
    /// non-finite = no measurement, row-major `width x height`), or `None` when no pixel
    /// has a measurement.
    ///
    /// # Panics
    /// When `depth` does not hold `rays.width() * rays.height()` values.
    pub fn new(rays: &Rays, depth: &[f32], params: &GeometryParams) -> Option<Geometry> {
        let (w, h) = (rays.width, rays.height);
        assert_eq!(depth.len(), w * h, "depth map size");
        let measured: Vec<bool> = depth.iter().map(|&z| z > 0.0 && z.is_finite()).collect();
        if !measured.iter().any(|&m| m) {
            return None;
        }
        let inv: Vec<f32> = depth
            .iter()
            .zip(&measured)
            .map(|(&z, &m)| if m { 1.0 / z } else { 0.0 })
            .collect();
        let filled = fill_holes(&inv, &measured, w, h);
        let smoothed = smooth(&filled, w, h, params.smooth_radius, params.edge);
        let normals = normals(rays, &smoothed, params.normal_step, params.edge);
        Some(Geometry {
            width: w,
            height: h,
            inv_depth: smoothed,
            measured,
            normals,
        })
    }

    /// The camera-frame point of pixel index `i`.
    pub fn point(&self, rays: &Rays, i: usize) -> [f32; 3] {
        point(rays, &self.inv_depth, i)
    }
}

fn point(rays: &Rays, inv: &[f32], i: usize) -> [f32; 3] {
    let [x, y] = rays.xy[i];
    let z = 1.0 / inv[i];
    [x * z, y * z, z]
}

/// Fills the pixels without a sample by push-pull: a pyramid of weighted 2x2 means of
/// the samples, then, coarse to fine, every empty pixel takes the bilinear value of the
/// level above (itself complete) and [`relax`] smooths the empty pixels of the level.
/// Sampled pixels keep their values.
///
/// # Panics
/// When no pixel is valid.
fn fill_holes(values: &[f32], valid: &[bool], w: usize, h: usize) -> Vec<f32> {
    // Level l: (sum of weighted values, sum of weights, width, height).
    let mut levels: Vec<(Vec<f32>, Vec<f32>, usize, usize)> = vec![(
        values
            .iter()
            .zip(valid)
            .map(|(&v, &m)| if m { v } else { 0.0 })
            .collect(),
        valid.iter().map(|&m| f32::from(u8::from(m))).collect(),
        w,
        h,
    )];
    while {
        let (_, _, lw, lh) = levels[levels.len() - 1];
        lw > 1 || lh > 1
    } {
        let (sv, sw, lw, lh) = &levels[levels.len() - 1];
        let (cw, ch) = (lw.div_ceil(2), lh.div_ceil(2));
        let (mut cv, mut cm) = (vec![0.0f32; cw * ch], vec![0.0f32; cw * ch]);
        for y in 0..*lh {
            for x in 0..*lw {
                let (i, c) = (y * lw + x, (y / 2) * cw + x / 2);
                cv[c] += sv[i];
                cm[c] += sw[i];
            }
        }
        levels.push((cv, cm, cw, ch));
    }
    // Means, then fill coarse to fine.
    let mut filled: Vec<f32> = Vec::new();
    let (mut fw, mut fh) = (0usize, 0usize);
    for (sv, sw, lw, lh) in levels.iter().rev() {
        let mut out = vec![0.0f32; lw * lh];
        for y in 0..*lh {
            for x in 0..*lw {
                let i = y * lw + x;
                out[i] = if sw[i] > 0.0 {
                    sv[i] / sw[i]
                } else {
                    assert!(!filled.is_empty(), "fill_holes: no valid sample");
                    bilinear(
                        &filled,
                        fw,
                        fh,
                        (x as f32 + 0.5) / 2.0 - 0.5,
                        (y as f32 + 0.5) / 2.0 - 0.5,
                    )
                };
            }
        }
        relax(&mut out, *lw, *lh, |i| sw[i] == 0.0);
        filled = out;
        (fw, fh) = (*lw, *lh);
    }
    filled
}

/// Gauss-Seidel sweeps of `x <- mean of the 4-neighbours` on the pixels where `free`,
/// in raster order: the filled values approach the harmonic interpolation of their
/// boundary, which is exact for a plane's inverse depth (linear in the image).
fn relax(img: &mut [f32], w: usize, h: usize, free: impl Fn(usize) -> bool) {
    let cells: Vec<usize> = (0..w * h).filter(|&i| free(i)).collect();
    for _ in 0..FILL_SWEEPS {
        for &i in &cells {
            let (x, y) = (i % w, i / w);
            let (mut sum, mut n) = (0.0f32, 0.0f32);
            for (ok, j) in [
                (x > 0, i.wrapping_sub(1)),
                (x + 1 < w, i + 1),
                (y > 0, i.wrapping_sub(w)),
                (y + 1 < h, i + w),
            ] {
                if ok {
                    sum += img[j];
                    n += 1.0;
                }
            }
            if n > 0.0 {
                img[i] = sum / n;
            }
        }
    }
}

/// Edge-aware separable box filter: each pixel becomes the mean of the samples within
/// `r` pixels along the row (then the column) that are on its surface
/// (`|w_j - w_i| <= edge w_i`), taken in pairs `i - j`, `i + j` that both are, and the
/// window is clipped symmetrically at the image border, so that a linear ramp (a
/// plane's inverse depth) is left unchanged, next to a depth edge too.
fn smooth(values: &[f32], w: usize, h: usize, r: usize, edge: f32) -> Vec<f32> {
    let pass = |src: &[f32], along_rows: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; src.len()];
        let (n, len) = if along_rows { (h, w) } else { (w, h) };
        for line in 0..n {
            let idx = |k: usize| {
                if along_rows {
                    line * w + k
                } else {
                    k * w + line
                }
            };
            for k in 0..len {
                let c = src[idx(k)];
                let rk = r.min(k).min(len - 1 - k);
                let (mut sum, mut count) = (c, 1.0f32);
                for j in 1..=rk {
                    let (a, b) = (src[idx(k - j)], src[idx(k + j)]);
                    if (a - c).abs() <= edge * c && (b - c).abs() <= edge * c {
                        sum += a + b;
                        count += 2.0;
                    }
                }
                out[idx(k)] = sum / count;
            }
        }
        out
    };
    if r == 0 {
        return values.to_vec();
    }
    pass(&pass(values, true), false)
}

/// The tangent along one image axis at pixel `(k)` of a line: a central difference
/// when the three samples lie on one surface (`|w_- + w_+ - 2 w| <= edge w`), else the
/// one-sided difference to the neighbour on the same surface (the closer in inverse
/// depth), else none. `at(j)` gives sample `j` of the line as (inverse depth, point).
fn tangent(
    k: usize,
    len: usize,
    step: usize,
    edge: f32,
    at: impl Fn(usize) -> (f32, [f32; 3]),
) -> Option<[f32; 3]> {
    let (wc, pc) = at(k);
    let lo = k.checked_sub(step).map(&at);
    let hi = (k + step < len).then(|| at(k + step));
    let same = |s: &Option<(f32, [f32; 3])>| s.filter(|(w, _)| (w - wc).abs() <= edge * wc);
    if let (Some((wl, pl)), Some((wh, ph))) = (lo, hi) {
        if (wl + wh - 2.0 * wc).abs() <= edge * wc {
            return Some(sub(ph, pl));
        }
    }
    match (same(&lo), same(&hi)) {
        (Some((wl, pl)), Some((wh, ph))) => Some(if (wh - wc).abs() <= (wl - wc).abs() {
            sub(ph, pc)
        } else {
            sub(pc, pl)
        }),
        (Some((_, pl)), None) => Some(sub(pc, pl)),
        (None, Some((_, ph))) => Some(sub(ph, pc)),
        (None, None) => None,
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn normalize(a: [f32; 3]) -> Option<[f32; 3]> {
    let n = dot(a, a).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

/// Normals from the tangents along the row and the column, `n = t_v x t_u` turned to
/// face the camera (`n . p < 0`). With one tangent: the view direction made
/// perpendicular to it; with none: the view direction.
fn normals(rays: &Rays, inv: &[f32], step: usize, edge: f32) -> Vec<[f32; 3]> {
    let (w, h) = (rays.width, rays.height);
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let p = point(rays, inv, i);
            let view = normalize([-p[0], -p[1], -p[2]]).unwrap_or([0.0, 0.0, -1.0]);
            let tu = tangent(u, w, step, edge, |j| {
                (inv[v * w + j], point(rays, inv, v * w + j))
            });
            let tv = tangent(v, h, step, edge, |j| {
                (inv[j * w + u], point(rays, inv, j * w + u))
            });
            let n = match (tu, tv) {
                (Some(a), Some(b)) => normalize(cross(b, a)),
                (Some(t), None) | (None, Some(t)) => normalize(t).and_then(|t| {
                    let d = dot(view, t);
                    normalize([view[0] - d * t[0], view[1] - d * t[1], view[2] - d * t[2]])
                }),
                (None, None) => None,
            }
            .unwrap_or(view);
            out.push(if dot(n, view) < 0.0 {
                [-n[0], -n[1], -n[2]]
            } else {
                n
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistorted_rays_project_back_to_their_pixels() {
        let cam = Camera::preset("tum-fr1").unwrap();
        let rays = Rays::new(&cam, 640, 480);
        for (u, v) in [(0usize, 0usize), (639, 479), (320, 240), (17, 400)] {
            let [x, y] = rays.xy(v * 640 + u);
            let (pu, pv) = rays.project(f64::from(x), f64::from(y));
            assert!(
                (pu - u as f64).abs() < 1e-3 && (pv - v as f64).abs() < 1e-3,
                "{u},{v} -> {pu},{pv}"
            );
        }
    }

    #[test]
    fn holes_are_filled_between_their_neighbours_and_samples_are_kept() {
        let (w, h) = (9, 5);
        let vals: Vec<f32> = (0..w * h).map(|i| (i % w) as f32).collect();
        let valid: Vec<bool> = (0..w * h).map(|i| !(3..6).contains(&(i % w))).collect();
        let out = fill_holes(&vals, &valid, w, h);
        for (i, (&o, &v)) in out.iter().zip(&vals).enumerate() {
            if valid[i] {
                assert_eq!(o, v);
            } else {
                assert!((2.0..=6.0).contains(&o), "pixel {i}: {o}");
            }
        }
    }

    #[test]
    fn smoothing_keeps_ramps_and_edges() {
        let (w, h) = (12, 3);
        let vals: Vec<f32> = (0..w * h)
            .map(|i| {
                let x = (i % w) as f32;
                if x < 6.0 {
                    1.0 + 0.001 * x
                } else {
                    0.5
                }
            })
            .collect();
        let out = smooth(&vals, w, h, 2, 0.04);
        for (a, b) in out.iter().zip(&vals) {
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
    }
}
