//! The paper's test-time image preprocessing: undistort, resize to cover, centre-crop.
//!
//! # Pipeline
//! 1. **Undistort** (only when the camera has a non-zero distortion model). The
//!    radial-tangential model `k1 k2 p1 p2 k3` is the OpenCV one, applied to normalised
//!    coordinates `x = (u - cx) / fx`, `y = (v - cy) / fy`:
//!    `r² = x² + y²`, `radial = 1 + k1 r² + k2 r⁴ + k3 r⁶`,
//!    `x_d = x radial + 2 p1 x y + p2 (r² + 2x²)`, `y_d = y radial + p1 (r² + 2y²) + 2 p2 x y`.
//!    Every output pixel looks up its distorted source position, so there are no holes.
//!    Colour is sampled bilinearly, depth by the nearest sample. Output pixels whose
//!    source lies outside the image are black (colour) and invalid (depth). The output
//!    camera keeps `fx fy cx cy` and has no distortion.
//! 2. **Resize and centre-crop** to the target `W_t x H_t` (when a size is given): the
//!    image is scaled by `s = max(W_t / W, H_t / H)`, so it covers the target, and the
//!    centre `W_t x H_t` window is kept. The crop offset `(W s - W_t) / 2` may be
//!    fractional; the resampling uses it exactly. Colour is reduced with an area (box)
//!    filter, which is anti-aliased, and enlarged bilinearly. Depth is never averaged:
//!    each output pixel takes the valid input sample nearest to its centre among the
//!    samples its footprint touches, and is invalid (0) when there is none.
//!
//! # Pixel convention
//! Integer pixel coordinates are pixel centres (as in OpenCV and the TUM calibration), so a
//! point at `u` in the input lands at `u' = (u + 0.5) s - 0.5 - crop_x` in the output:
//! `fx' = fx s`, `cx' = (cx + 0.5) s - 0.5 - crop_x`, and the same for `y`. A negative `fy`
//! (the ICL-NUIM / ETHL synthetic camera) is carried through unchanged in sign; the image
//! is never flipped.

use crate::data::camera::Camera;
use crate::data::image::RgbImage;
use crate::{Error, Result};

/// The image size the paper's network and tracker work at (width, height).
pub const PAPER_SIZE: (usize, usize) = (256, 192);

/// What to do to every frame before tracking.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Preprocess {
    /// Output `(width, height)`; `None` keeps the input size (undistortion still applies).
    pub size: Option<(usize, usize)>,
}

/// `img` resized to cover `size` (width, height) and centre-cropped to it, with no
/// undistortion (for images without a calibration: calibration frames, images given to
/// `host-sim cat`, training crops).
///
/// # Errors
/// An empty image or target size.
pub fn resize_to(img: &RgbImage, size: (usize, usize)) -> Result<RgbImage> {
    Preprocess { size: Some(size) }
        .plan(&Camera::uncalibrated(), img.width, img.height)?
        .rgb(img)
}

impl Preprocess {
    /// The paper's test-time preprocessing: undistort, then resize and crop to 256 x 192.
    pub fn paper() -> Self {
        Preprocess {
            size: Some(PAPER_SIZE),
        }
    }

    /// The intrinsics of the output frames for input images of `width x height` taken with
    /// `camera` (cheap: builds no undistortion map).
    ///
    /// # Errors
    /// As [`Preprocess::plan`].
    pub fn output_camera(&self, camera: &Camera, width: usize, height: usize) -> Result<Camera> {
        Ok(self.geometry(camera, width, height)?.camera)
    }

    /// Prepares the per-pixel maps and filters for input images of `width x height`.
    ///
    /// # Errors
    /// [`Error::Invalid`] for an empty input or target size, or when `camera.size` is known
    /// and differs from `width x height`.
    pub fn plan(&self, camera: &Camera, width: usize, height: usize) -> Result<Plan> {
        let g = self.geometry(camera, width, height)?;
        let undistort = camera
            .distortion
            .filter(|_| camera.is_distorted())
            .map(|d| undistort_map(camera, &d, width, height));
        let resize = g.resize.map(|r| {
            let (w_out, h_out) = g.output;
            Resize {
                cols: axis_taps(width, w_out, r.scale, r.crop_x),
                rows: axis_taps(height, h_out, r.scale, r.crop_y),
                foot_cols: axis_footprints(width, w_out, r.scale, r.crop_x),
                foot_rows: axis_footprints(height, h_out, r.scale, r.crop_y),
            }
        });
        Ok(Plan {
            input: (width, height),
            output: g.output,
            camera: g.camera,
            undistort,
            resize,
        })
    }

    fn geometry(&self, camera: &Camera, width: usize, height: usize) -> Result<Geometry> {
        if width == 0 || height == 0 {
            return Err(Error::Invalid(format!(
                "preprocess: empty input image {width}x{height}"
            )));
        }
        if let Some((w, h)) = camera.size {
            if (w as usize, h as usize) != (width, height) {
                return Err(Error::Invalid(format!(
                    "preprocess: the camera intrinsics are for {w}x{h} images, the input is {width}x{height}"
                )));
            }
        }
        let mut out = Camera {
            distortion: None,
            size: Some((width as u32, height as u32)),
            ..*camera
        };
        let Some((wt, ht)) = self.size else {
            return Ok(Geometry {
                output: (width, height),
                camera: out,
                resize: None,
            });
        };
        if wt == 0 || ht == 0 || wt > u32::MAX as usize || ht > u32::MAX as usize {
            return Err(Error::Invalid(format!(
                "preprocess: target size {wt}x{ht} must be positive"
            )));
        }
        if (wt, ht) == (width, height) {
            return Ok(Geometry {
                output: (width, height),
                camera: out,
                resize: None,
            });
        }
        let scale = (wt as f64 / width as f64).max(ht as f64 / height as f64);
        // Non-negative by the choice of scale, up to rounding in the covering dimension.
        let crop_x = ((width as f64 * scale - wt as f64) / 2.0).max(0.0);
        let crop_y = ((height as f64 * scale - ht as f64) / 2.0).max(0.0);
        out.fx = camera.fx * scale;
        out.fy = camera.fy * scale;
        out.cx = (camera.cx + 0.5) * scale - 0.5 - crop_x;
        out.cy = (camera.cy + 0.5) * scale - 0.5 - crop_y;
        out.size = Some((wt as u32, ht as u32));
        Ok(Geometry {
            output: (wt, ht),
            camera: out,
            resize: Some(ResizeGeometry {
                scale,
                crop_x,
                crop_y,
            }),
        })
    }
}

struct Geometry {
    output: (usize, usize),
    camera: Camera,
    resize: Option<ResizeGeometry>,
}

#[derive(Clone, Copy)]
struct ResizeGeometry {
    scale: f64,
    crop_x: f64,
    crop_y: f64,
}

/// One output sample along an axis: `sum_k weights[k] * input[start + k]`.
struct Taps {
    start: usize,
    weights: Vec<f32>,
}

/// The input samples an output pixel's footprint touches along an axis, and its centre.
#[derive(Clone, Copy)]
struct Footprint {
    first: usize,
    last: usize,
    /// Footprint centre in input pixel-centre coordinates.
    centre: f64,
}

struct Resize {
    cols: Vec<Taps>,
    rows: Vec<Taps>,
    foot_cols: Vec<Footprint>,
    foot_rows: Vec<Footprint>,
}

/// Precomputed preprocessing for one input size and camera (see the module docs).
pub struct Plan {
    input: (usize, usize),
    output: (usize, usize),
    camera: Camera,
    /// Distorted source position (pixel-centre coordinates) of every undistorted pixel.
    undistort: Option<Vec<[f32; 2]>>,
    resize: Option<Resize>,
}

impl Plan {
    /// Input `(width, height)` this plan accepts.
    pub fn input_size(&self) -> (usize, usize) {
        self.input
    }

    /// Output `(width, height)`.
    pub fn output_size(&self) -> (usize, usize) {
        self.output
    }

    /// Intrinsics of the output images (no distortion).
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    fn check(
        &self,
        what: &str,
        width: usize,
        height: usize,
        len: usize,
        channels: usize,
    ) -> Result<()> {
        let (w, h) = self.input;
        if (width, height) != (w, h) || len != w * h * channels {
            return Err(Error::Invalid(format!(
                "preprocess: {what} is {width}x{height} ({len} samples), the plan is for {w}x{h}"
            )));
        }
        Ok(())
    }

    /// Undistorts, resizes and crops a colour image.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the image is not of the plan's input size.
    pub fn rgb(&self, img: &RgbImage) -> Result<RgbImage> {
        self.check("colour image", img.width, img.height, img.data.len(), 3)?;
        if self.undistort.is_none() && self.resize.is_none() {
            return Ok(img.clone());
        }
        let (w, h) = self.input;
        let mut data: Vec<f32> = img.data.iter().map(|&v| f32::from(v)).collect();
        if let Some(map) = &self.undistort {
            data = remap_bilinear::<3>(&data, w, h, map);
        }
        if let Some(r) = &self.resize {
            data = resample::<3>(&data, w, h, &r.cols, &r.rows);
        }
        let (wo, ho) = self.output;
        Ok(RgbImage {
            width: wo,
            height: ho,
            data: data
                .iter()
                .map(|&v| (v.clamp(0.0, 255.0) + 0.5) as u8)
                .collect(),
        })
    }

    /// Undistorts, resizes and crops a depth map (`width * height` values, any unit,
    /// `0.0` = invalid, row by row); values are copied, never averaged.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the map is not of the plan's input size.
    pub fn depth(&self, depth: &[f32]) -> Result<Vec<f32>> {
        let (w, h) = self.input;
        self.check("depth map", w, h, depth.len(), 1)?;
        let mut out = match &self.undistort {
            Some(map) => remap_nearest(depth, w, h, map),
            None => depth.to_vec(),
        };
        if let Some(r) = &self.resize {
            out = nearest_valid(&out, w, &r.foot_cols, &r.foot_rows);
        }
        Ok(out)
    }
}

/// Applies the radial-tangential distortion `k1 k2 p1 p2 k3` (OpenCV convention) to the
/// normalised image coordinates `(x, y)`.
pub fn distort(d: &[f64; 5], x: f64, y: f64) -> (f64, f64) {
    let [k1, k2, p1, p2, k3] = *d;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

fn undistort_map(camera: &Camera, d: &[f64; 5], width: usize, height: usize) -> Vec<[f32; 2]> {
    let mut map = Vec::with_capacity(width * height);
    for v in 0..height {
        let y = (v as f64 - camera.cy) / camera.fy;
        for u in 0..width {
            let x = (u as f64 - camera.cx) / camera.fx;
            let (xd, yd) = distort(d, x, y);
            map.push([
                (camera.fx * xd + camera.cx) as f32,
                (camera.fy * yd + camera.cy) as f32,
            ]);
        }
    }
    map
}

/// Whether a source coordinate is inside the image, counting the outer half pixel.
fn inside(x: f32, n: usize) -> bool {
    x >= -0.5 && x <= n as f32 - 0.5
}

fn remap_bilinear<const C: usize>(src: &[f32], w: usize, h: usize, map: &[[f32; 2]]) -> Vec<f32> {
    let mut out = vec![0.0f32; map.len() * C];
    let (xmax, ymax) = ((w - 1) as f32, (h - 1) as f32);
    for (o, &[x, y]) in out.chunks_exact_mut(C).zip(map) {
        if !(inside(x, w) && inside(y, h)) {
            continue;
        }
        let (x, y) = (x.clamp(0.0, xmax), y.clamp(0.0, ymax));
        let x0 = (x.floor() as usize).min(w.saturating_sub(2));
        let y0 = (y.floor() as usize).min(h.saturating_sub(2));
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        for (c, oc) in o.iter_mut().enumerate() {
            let s = |xx: usize, yy: usize| src[(yy * w + xx) * C + c];
            let top = s(x0, y0) + fx * (s(x1, y0) - s(x0, y0));
            let bottom = s(x0, y1) + fx * (s(x1, y1) - s(x0, y1));
            *oc = top + fy * (bottom - top);
        }
    }
    out
}

fn remap_nearest(src: &[f32], w: usize, h: usize, map: &[[f32; 2]]) -> Vec<f32> {
    map.iter()
        .map(|&[x, y]| {
            if inside(x, w) && inside(y, h) {
                let xi = (x.round().max(0.0) as usize).min(w - 1);
                let yi = (y.round().max(0.0) as usize).min(h - 1);
                src[yi * w + xi]
            } else {
                0.0
            }
        })
        .collect()
}

/// Output pixel `i` covers the input interval `[(i + crop) / s, (i + 1 + crop) / s)` in edge
/// coordinates (input pixel `k` covers `[k, k + 1)`).
fn footprint(i: usize, n_in: usize, scale: f64, crop: f64) -> (f64, f64) {
    let a = ((i as f64 + crop) / scale).clamp(0.0, n_in as f64);
    let b = ((i as f64 + 1.0 + crop) / scale).clamp(0.0, n_in as f64);
    (a, b)
}

fn axis_taps(n_in: usize, n_out: usize, scale: f64, crop: f64) -> Vec<Taps> {
    (0..n_out)
        .map(|i| {
            if scale <= 1.0 {
                // Area filter: each input sample weighted by its overlap with the footprint.
                let (a, b) = footprint(i, n_in, scale, crop);
                let first = (a.floor() as usize).min(n_in - 1);
                let last = ((b.ceil() as usize).max(first + 1)).min(n_in);
                let mut weights: Vec<f64> = (first..last)
                    .map(|k| (b.min(k as f64 + 1.0) - a.max(k as f64)).max(0.0))
                    .collect();
                let sum: f64 = weights.iter().sum();
                if sum > 0.0 {
                    weights.iter_mut().for_each(|w| *w /= sum);
                } else {
                    weights = vec![1.0];
                }
                Taps {
                    start: first,
                    weights: weights.iter().map(|&w| w as f32).collect(),
                }
            } else {
                // Bilinear: the output centre's source position in pixel-centre coordinates.
                let x = ((i as f64 + 0.5 + crop) / scale - 0.5).clamp(0.0, (n_in - 1) as f64);
                if n_in == 1 {
                    return Taps {
                        start: 0,
                        weights: vec![1.0],
                    };
                }
                let k = (x.floor() as usize).min(n_in - 2);
                let f = x - k as f64;
                Taps {
                    start: k,
                    weights: vec![(1.0 - f) as f32, f as f32],
                }
            }
        })
        .collect()
}

fn axis_footprints(n_in: usize, n_out: usize, scale: f64, crop: f64) -> Vec<Footprint> {
    (0..n_out)
        .map(|i| {
            let (a, b) = footprint(i, n_in, scale, crop);
            let first = (a.floor() as usize).min(n_in - 1);
            let last = (b.ceil() as usize).saturating_sub(1).clamp(first, n_in - 1);
            Footprint {
                first,
                last,
                centre: (a + b) / 2.0 - 0.5,
            }
        })
        .collect()
}

/// Separable resampling: rows first, then columns, `C` interleaved channels.
fn resample<const C: usize>(
    src: &[f32],
    w: usize,
    h: usize,
    cols: &[Taps],
    rows: &[Taps],
) -> Vec<f32> {
    let wo = cols.len();
    let mut horiz = vec![0.0f32; wo * h * C];
    for y in 0..h {
        let row = &src[y * w * C..(y + 1) * w * C];
        let out = &mut horiz[y * wo * C..(y + 1) * wo * C];
        for (o, t) in out.chunks_exact_mut(C).zip(cols) {
            for (k, &wt) in t.weights.iter().enumerate() {
                let s = &row[(t.start + k) * C..(t.start + k + 1) * C];
                for c in 0..C {
                    o[c] += wt * s[c];
                }
            }
        }
    }
    let mut out = vec![0.0f32; wo * rows.len() * C];
    for (o_row, t) in out.chunks_exact_mut(wo * C).zip(rows) {
        for (k, &wt) in t.weights.iter().enumerate() {
            let s_row = &horiz[(t.start + k) * wo * C..(t.start + k + 1) * wo * C];
            for (o, s) in o_row.iter_mut().zip(s_row) {
                *o += wt * s;
            }
        }
    }
    out
}

/// Each output pixel takes the valid (non-zero, finite) sample nearest its footprint centre;
/// ties go to the first in row-major order.
fn nearest_valid(src: &[f32], w: usize, cols: &[Footprint], rows: &[Footprint]) -> Vec<f32> {
    let mut out = Vec::with_capacity(cols.len() * rows.len());
    for fy in rows {
        for fx in cols {
            let mut best = 0.0f32;
            let mut best_d = f64::INFINITY;
            for y in fy.first..=fy.last {
                let dy = y as f64 - fy.centre;
                for x in fx.first..=fx.last {
                    let v = src[y * w + x];
                    if v == 0.0 || !v.is_finite() {
                        continue;
                    }
                    let dx = x as f64 - fx.centre;
                    let d = dx * dx + dy * dy;
                    if d < best_d {
                        best_d = d;
                        best = v;
                    }
                }
            }
            out.push(best);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A colour image with a Gaussian blob (sigma in pixels) centred at `(u, v)`.
    fn blob(w: usize, h: usize, u: f64, v: f64, sigma: f64) -> RgbImage {
        let mut img = RgbImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let r2 = (x as f64 - u).powi(2) + (y as f64 - v).powi(2);
                let val = (250.0 * (-r2 / (2.0 * sigma * sigma)).exp()).round() as u8;
                let i = (y * w + x) * 3;
                img.data[i..i + 3].copy_from_slice(&[val, val / 2, 0]);
            }
        }
        img
    }

    /// Intensity-weighted centroid of the red channel.
    fn centroid(img: &RgbImage) -> (f64, f64) {
        let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
        for y in 0..img.height {
            for x in 0..img.width {
                let v = img.pixel(x, y)[0] as f64;
                s += v;
                su += v * x as f64;
                sv += v * y as f64;
            }
        }
        (su / s, sv / s)
    }

    #[test]
    fn intrinsics_follow_the_pixel_centre_formula() {
        let cam = Camera {
            size: Some((640, 480)),
            ..Camera::pinhole(517.3, 516.5, 318.6, 255.3)
        };
        let c = Preprocess::paper().output_camera(&cam, 640, 480).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(c.fx, 517.3 * 0.4) && close(c.fy, 516.5 * 0.4));
        assert!(close(c.cx, 319.1 * 0.4 - 0.5) && close(c.cy, 255.8 * 0.4 - 0.5));
        assert_eq!(c.size, Some((256, 192)));
        // 640 x 480 into 200 x 200: s = 200 / 480, crop_x = (640 s - 200) / 2.
        let p = Preprocess {
            size: Some((200, 200)),
        };
        let c = p.output_camera(&cam, 640, 480).unwrap();
        let s = 200.0 / 480.0;
        assert!(close(
            c.cx,
            (318.6 + 0.5) * s - 0.5 - (640.0 * s - 200.0) / 2.0
        ));
        assert!(close(c.cy, (255.3 + 0.5) * s - 0.5));
        // The camera's declared size must match the input.
        assert!(p.output_camera(&cam, 320, 240).is_err());
        assert!(Preprocess { size: Some((0, 5)) }
            .output_camera(&Camera::pinhole(1.0, 1.0, 0.0, 0.0), 4, 4)
            .is_err());
    }

    /// A 3D point projected with the input camera, drawn as a blob, preprocessed, must
    /// appear where the output camera projects it: smaller and larger targets, crops in x
    /// and in y, and the negative-fy synthetic camera.
    #[test]
    fn resized_and_cropped_point_projects_to_the_right_place() {
        let cases = [
            // (camera, input size, target size)
            (
                Camera::pinhole(150.0, 151.0, 79.3, 61.1),
                (160, 120),
                (64, 48),
            ),
            (
                Camera::pinhole(150.0, 151.0, 79.3, 61.1),
                (160, 120),
                (50, 50),
            ),
            (
                Camera::pinhole(150.0, 151.0, 79.3, 61.1),
                (160, 120),
                (100, 40),
            ),
            (
                Camera::pinhole(120.3, -120.0, 79.5, 59.5),
                (160, 120),
                (64, 48),
            ),
            (
                Camera::pinhole(120.3, -120.0, 79.5, 59.5),
                (160, 120),
                (250, 210),
            ),
            (
                Camera::pinhole(150.0, 151.0, 79.3, 61.1),
                (160, 120),
                (331, 200),
            ),
        ];
        let points = [[0.11, -0.07, 1.3], [-0.05, 0.04, 0.9]];
        for (cam, (w, h), target) in cases {
            let prep = Preprocess { size: Some(target) };
            let plan = prep.plan(&cam, w, h).unwrap();
            assert_eq!(plan.output_size(), target);
            let out_cam = *plan.camera();
            assert_eq!(out_cam.fy.signum(), cam.fy.signum());
            for [x, y, z] in points {
                let (u, v) = (cam.fx * x / z + cam.cx, cam.fy * y / z + cam.cy);
                let out = plan.rgb(&blob(w, h, u, v, 4.0)).unwrap();
                assert_eq!((out.width, out.height), target);
                let (cu, cv) = centroid(&out);
                let (eu, ev) = (
                    out_cam.fx * x / z + out_cam.cx,
                    out_cam.fy * y / z + out_cam.cy,
                );
                assert!(
                    (cu - eu).abs() < 0.1 && (cv - ev).abs() < 0.1,
                    "{cam:?} -> {target:?}: blob at ({cu:.3}, {cv:.3}), projection ({eu:.3}, {ev:.3})"
                );
            }
        }
    }

    #[test]
    fn downscaling_is_anti_aliased_and_keeps_the_mean() {
        // A one-pixel checkerboard averages to flat grey under a 2x box reduction;
        // point sampling would give pure black or white.
        let mut img = RgbImage::new(64, 48);
        for y in 0..48 {
            for x in 0..64 {
                let v = if (x + y) % 2 == 0 { 200 } else { 40 };
                let i = (y * 64 + x) * 3;
                img.data[i..i + 3].copy_from_slice(&[v, v, v]);
            }
        }
        let plan = Preprocess {
            size: Some((32, 24)),
        }
        .plan(&Camera::pinhole(50.0, 50.0, 31.5, 23.5), 64, 48)
        .unwrap();
        let out = plan.rgb(&img).unwrap();
        assert!(out.data.iter().all(|&v| v == 120), "{:?}", &out.data[..12]);
    }

    #[test]
    fn depth_is_never_averaged_and_invalid_stays_invalid() {
        let (w, h) = (40, 30);
        let mut depth = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                depth[y * w + x] = match x {
                    0..=12 => 1.0,
                    13..=19 => 3.0,
                    _ if y < 10 => 0.0,
                    _ => 2.5,
                };
            }
        }
        let cam = Camera::pinhole(40.0, 40.0, 19.5, 14.5);
        for target in [(16, 12), (15, 15), (97, 70)] {
            let plan = Preprocess { size: Some(target) }.plan(&cam, w, h).unwrap();
            let out = plan.depth(&depth).unwrap();
            assert_eq!(out.len(), target.0 * target.1);
            assert!(out.iter().all(|&d| [0.0, 1.0, 3.0, 2.5].contains(&d)));
            for &v in &[1.0, 3.0, 2.5, 0.0] {
                assert!(out.contains(&v), "{target:?}: value {v} lost");
            }
        }
        // A footprint that touches valid and invalid samples takes the valid one; one
        // that only touches invalid samples stays invalid.
        let holes: Vec<f32> = (0..w * h)
            .map(|i| if (i % w) % 2 == 0 { 0.0 } else { 1.5 })
            .collect();
        let out = Preprocess {
            size: Some((20, 15)),
        }
        .plan(&cam, w, h)
        .unwrap()
        .depth(&holes)
        .unwrap();
        assert!(out.iter().all(|&d| d == 1.5));
        let out = Preprocess {
            size: Some((80, 60)),
        }
        .plan(&cam, w, h)
        .unwrap()
        .depth(&holes)
        .unwrap();
        assert!(out.contains(&0.0) && out.contains(&1.5));
    }

    #[test]
    fn distortion_follows_the_opencv_model() {
        // Hand-computed: r² = 0.5, radial = 1 + 0.1 * 0.5 = 1.05.
        let (xd, yd) = distort(&[0.1, 0.0, 0.01, 0.02, 0.0], 0.5, 0.5);
        let want_x = 0.5 * 1.05 + 2.0 * 0.01 * 0.25 + 0.02 * (0.5 + 0.5);
        let want_y = 0.5 * 1.05 + 0.01 * (0.5 + 0.5) + 2.0 * 0.02 * 0.25;
        assert!((xd - want_x).abs() < 1e-15 && (yd - want_y).abs() < 1e-15);
        let (xd, yd) = distort(&[0.0, 0.0, 0.0, 0.0, 0.3], 0.0, -2.0);
        assert!(xd == 0.0 && (yd - (-2.0 * (1.0 + 0.3 * 64.0))).abs() < 1e-12);
    }

    /// Distorts a smooth synthetic image with the model (by inverting it numerically at
    /// every distorted pixel), then undistorts it: the result is the original.
    #[test]
    fn undistort_recovers_a_distorted_image() {
        let (w, h) = (160, 120);
        // tum-fr1's coefficients at a quarter of its resolution.
        let d = [0.2624, -0.9531, -0.0054, 0.0026, 1.1633];
        let cam = Camera {
            distortion: Some(d),
            ..Camera::pinhole(129.3, 129.1, 79.4, 63.6)
        };
        let truth = |u: f64, v: f64| 128.0 + 90.0 * (u / 9.0).sin() * (v / 11.0).cos();
        let mut distorted = RgbImage::new(w, h);
        for vd in 0..h {
            for ud in 0..w {
                let xd = (ud as f64 - cam.cx) / cam.fx;
                let yd = (vd as f64 - cam.cy) / cam.fy;
                // Fixed-point inversion of the model.
                let (mut x, mut y) = (xd, yd);
                for _ in 0..100 {
                    let (dx, dy) = distort(&d, x, y);
                    x += xd - dx;
                    y += yd - dy;
                }
                let (cx, cy) = distort(&d, x, y);
                assert!((cx - xd).abs() < 1e-10 && (cy - yd).abs() < 1e-10);
                let val = truth(cam.fx * x + cam.cx, cam.fy * y + cam.cy).round() as u8;
                let i = (vd * w + ud) * 3;
                distorted.data[i..i + 3].copy_from_slice(&[val, 255 - val, 7]);
            }
        }
        let plan = Preprocess::default().plan(&cam, w, h).unwrap();
        assert_eq!(plan.camera().distortion, None);
        assert_eq!((plan.camera().fx, plan.camera().cx), (cam.fx, cam.cx));
        let out = plan.rgb(&distorted).unwrap();
        let (mut worst_fixed, mut worst_raw) = (0.0f64, 0.0f64);
        let mut compared = 0;
        for v in 0..h {
            for u in 0..w {
                // Only where the distorted source lies inside the image.
                let x = (u as f64 - cam.cx) / cam.fx;
                let y = (v as f64 - cam.cy) / cam.fy;
                let (xd, yd) = distort(&d, x, y);
                let (us, vs) = (cam.fx * xd + cam.cx, cam.fy * yd + cam.cy);
                let inside = |c: f64, n: usize, m: f64| c >= -0.5 + m && c <= n as f64 - 0.5 - m;
                if !inside(us, w, 0.0) || !inside(vs, h, 0.0) {
                    assert_eq!(out.pixel(u, v), &[0, 0, 0][..], "({u}, {v}) outside");
                }
                if !inside(us, w, 1.5) || !inside(vs, h, 1.5) {
                    continue;
                }
                compared += 1;
                let want = truth(u as f64, v as f64);
                let p = out.pixel(u, v);
                worst_fixed = worst_fixed
                    .max((p[0] as f64 - want).abs())
                    .max((p[1] as f64 - (255.0 - want.round())).abs());
                worst_raw = worst_raw.max((distorted.pixel(u, v)[0] as f64 - want).abs());
            }
        }
        assert!(compared > w * h * 3 / 4, "{compared}");
        assert!(worst_fixed < 3.0, "undistorted image off by {worst_fixed}");
        assert!(
            worst_raw > 15.0,
            "the distortion is too weak to test: {worst_raw}"
        );

        // Depth goes through the same map with nearest sampling: only input values appear.
        let depth: Vec<f32> = (0..w * h).map(|i| 1.0 + ((i % w) / 10) as f32).collect();
        let out = plan.depth(&depth).unwrap();
        assert!(out.iter().all(|&v| v == 0.0 || depth.contains(&v)));
        assert!(plan.depth(&depth[1..]).is_err());
        assert!(plan.rgb(&RgbImage::new(w, h - 1)).is_err());
    }
}
