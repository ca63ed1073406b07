//! Shading: linearisation of the 8-bit image, the albedo estimate, and the irradiance
//! of point and spot lights with cast shadows marched through the depth map.

use super::geometry::{dot, normalize, Geometry, Rays};
use crate::data::image::{bilinear, box_blur, RgbImage};

/// Gamma assumed to encode the 8-bit input images: `I_lin = (v / 255)^GAMMA`.
pub const INPUT_GAMMA: f32 = 2.2;

/// `(v / 255)^INPUT_GAMMA` for every 8-bit value.
pub fn linear_table() -> [f32; 256] {
    let mut t = [0.0f32; 256];
    for (v, x) in t.iter_mut().enumerate() {
        *x = libm::powf(v as f32 / 255.0, INPUT_GAMMA);
    }
    t
}

/// How the albedo is separated from the unknown original shading.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AlbedoParams {
    /// Half width of the two box-filter passes over log luminance, as a fraction of the
    /// larger image side.
    pub radius: f32,
    /// How much of the local shading estimate is divided out (0: none, the image scaled
    /// is the albedo; 1: all of it).
    pub strength: f32,
    /// Mean albedo assumed for the frame.
    pub mean_albedo: f32,
}

impl Default for AlbedoParams {
    fn default() -> Self {
        AlbedoParams {
            radius: 1.0 / 12.0,
            strength: 0.5,
            mean_albedo: 0.4,
        }
    }
}

/// Small constant inside the logarithm of luminance (linear units).
const LOG_EPS: f32 = 1e-3;

/// One frame in linear units and its intrinsic decomposition.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// The image in linear units, RGB interleaved.
    pub image: Vec<f32>,
    /// Albedo estimate in `[0, 1]`, RGB interleaved.
    pub albedo: Vec<f32>,
    /// Mean irradiance of the original light in the albedo's units: the geometric mean
    /// of the linear luminance over the mean albedo.
    pub irradiance: f32,
}

impl Linear {
    /// Linearises `rgb` and estimates its albedo:
    /// `S(p) = (exp((1 - b) m + b g(p)) - e) / rho` with `g` the box-filtered
    /// `log(Y + e)` around `p`, `m` its frame mean (so `exp(...) - e` is a geometric mean
    /// of the luminance `Y`), `b` the strength, `rho` the mean albedo and `e = 1e-3`;
    /// `A = clamp(I_lin / max(S, e / rho), 0, 1)`.
    pub fn new(rgb: &RgbImage, params: &AlbedoParams) -> Linear {
        let table = linear_table();
        let (w, h) = (rgb.width, rgb.height);
        let image: Vec<f32> = rgb.data.iter().map(|&v| table[usize::from(v)]).collect();
        let log_y: Vec<f32> = image
            .chunks_exact(3)
            .map(|p| libm::logf(luminance(p) + LOG_EPS))
            .collect();
        let mean_log = log_y.iter().map(|&v| f64::from(v)).sum::<f64>() / log_y.len().max(1) as f64;
        let r = ((w.max(h) as f32 * params.radius) as usize).max(1);
        let local = box_blur(&box_blur(&log_y, w, h, r), w, h, r);
        let b = params.strength;
        let albedo = image
            .chunks_exact(3)
            .zip(&local)
            .flat_map(|(p, &g)| {
                let geo_mean = libm::expf((1.0 - b) * mean_log as f32 + b * g) - LOG_EPS;
                let s = geo_mean.max(LOG_EPS) / params.mean_albedo;
                [
                    (p[0] / s).clamp(0.0, 1.0),
                    (p[1] / s).clamp(0.0, 1.0),
                    (p[2] / s).clamp(0.0, 1.0),
                ]
            })
            .collect();
        Linear {
            width: w,
            height: h,
            image,
            albedo,
            irradiance: (libm::expf(mean_log as f32) - LOG_EPS).max(LOG_EPS) / params.mean_albedo,
        }
    }
}

/// BT.601 luma weights on a linear RGB triple.
pub fn luminance(p: &[f32]) -> f32 {
    0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
}

/// A light in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Light {
    /// Position (camera frame, metres).
    pub pos: [f32; 3],
    /// Radiant intensity: irradiance at 1 m on a surface facing the light.
    pub power: f32,
    /// Softening distance of the falloff `1 / (r^2 + d0^2)` (metres).
    pub d0: f32,
    /// A spot's cone; `None`: a point light.
    pub spot: Option<Spot>,
}

/// The cone of a spot light.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Spot {
    /// Unit axis (camera frame).
    pub dir: [f32; 3],
    /// Full intensity inside this half angle (cosine).
    pub cos_inner: f32,
    /// Down to `spill` at and beyond this half angle (cosine).
    pub cos_outer: f32,
    /// Fraction of the intensity outside the cone.
    pub spill: f32,
}

impl Spot {
    /// The cone factor for the unit direction `d` from the light to a point:
    /// `spill + (1 - spill) smoothstep(cos_outer, cos_inner, dir . d)`.
    pub fn factor(&self, d: [f32; 3]) -> f32 {
        let c = dot(self.dir, d);
        let t = ((c - self.cos_outer) / (self.cos_inner - self.cos_outer)).clamp(0.0, 1.0);
        self.spill + (1.0 - self.spill) * t * t * (3.0 - 2.0 * t)
    }
}

/// How shadow rays are marched through the depth map.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ShadowParams {
    /// Most samples per ray (they are spread evenly over the ray's image length, at
    /// least a pixel apart).
    pub max_steps: usize,
    /// A sample is blocked when the depth map's surface lies in front of it by more than
    /// this fraction of its depth ...
    pub bias: f32,
    /// ... and by less than this thickness (metres): surfaces are assumed this thick.
    pub thickness: f32,
    /// Samples closer than this (pixels) to the shaded pixel are skipped.
    pub skip_px: f32,
    /// Points closer to the camera than this (metres) end a ray (the depth map knows
    /// nothing behind the camera).
    pub near: f32,
}

impl Default for ShadowParams {
    fn default() -> Self {
        ShadowParams {
            max_steps: 64,
            bias: 0.01,
            thickness: 0.5,
            skip_px: 1.5,
            near: 0.1,
        }
    }
}

/// The inverse depth of `geo` at `(u, v)`: bilinear among the four pixels around it
/// when they lie on one surface (within `edge` of each other), else the nearest pixel's,
/// so that depth edges are not blurred into surfaces that are not there.
fn surface_at(geo: &Geometry, u: f32, v: f32, edge: f32) -> f32 {
    let (w, h) = (geo.width, geo.height);
    let (x, y) = (u.clamp(0.0, (w - 1) as f32), v.clamp(0.0, (h - 1) as f32));
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let d = &geo.inv_depth;
    let q = [
        d[y0 * w + x0],
        d[y0 * w + x1],
        d[y1 * w + x0],
        d[y1 * w + x1],
    ];
    let (lo, hi) = q
        .iter()
        .fold((f32::MAX, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
    if hi - lo <= edge * lo {
        bilinear(d, w, h, x, y)
    } else {
        d[((y + 0.5) as usize).min(h - 1) * w + ((x + 0.5) as usize).min(w - 1)]
    }
}

/// Whether the segment from camera-frame point `p` to the light at `l` is unblocked by
/// the surfaces of `geo` (see the module documentation of [`super`]); `edge` is the
/// relative inverse-depth step of a depth edge ([`super::GeometryParams::edge`]).
pub fn visible(
    geo: &Geometry,
    rays: &Rays,
    p: [f32; 3],
    l: [f32; 3],
    sp: &ShadowParams,
    edge: f32,
) -> bool {
    let (p, mut l) = (p.map(f64::from), l.map(f64::from));
    let near = f64::from(sp.near);
    if p[2] <= near {
        return true;
    }
    if l[2] < near {
        // Clip at the near plane.
        let s = (p[2] - near) / (p[2] - l[2]);
        l = [p[0] + s * (l[0] - p[0]), p[1] + s * (l[1] - p[1]), near];
    }
    let (a, b) = ([p[0] / p[2], p[1] / p[2]], [l[0] / l[2], l[1] / l[2]]);
    // The part of the segment inside the image's normalised bounds.
    let s_max = clip(a, b, rays.bounds());
    let (ua, va) = rays.project(a[0], a[1]);
    let (ub, vb) = rays.project(b[0], b[1]);
    let (du, dv) = (ub - ua, vb - va);
    let len = (du * du + dv * dv).sqrt() * s_max;
    if !len.is_finite() || len < f64::from(sp.skip_px) {
        return true;
    }
    let steps = (len as usize).clamp(1, sp.max_steps);
    let (wa, wb) = (1.0 / p[2], 1.0 / l[2]);
    let (w, h) = (geo.width as f64, geo.height as f64);
    for k in 1..=steps {
        let frac = k as f64 / steps as f64;
        if frac * len < f64::from(sp.skip_px) {
            continue;
        }
        let s = s_max * frac;
        let (x, y) = (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]));
        let (u, v) = rays.project(x, y);
        if !(u > -0.5 && v > -0.5 && u < w - 0.5 && v < h - 0.5) {
            return true;
        }
        let ray_w = wa + s * (wb - wa);
        let map_w = f64::from(surface_at(geo, u as f32, v as f32, edge));
        // Surface in front of the ray point (by more than the bias, less than the
        // thickness): z_ray - z_map in (bias z_ray, thickness).
        let (z_ray, z_map) = (1.0 / ray_w, 1.0 / map_w);
        let gap = z_ray - z_map;
        if gap > f64::from(sp.bias) * z_ray && gap < f64::from(sp.thickness) {
            return false;
        }
    }
    true
}

/// The largest `s` in `[0, 1]` with `a + s (b - a)` inside `[x_min, x_max] x [y_min,
/// y_max]`, for `a` inside (Liang-Barsky, one end).
fn clip(a: [f64; 2], b: [f64; 2], [x0, x1, y0, y1]: [f64; 4]) -> f64 {
    let mut s = 1.0f64;
    for (p, d, lo, hi) in [(a[0], b[0] - a[0], x0, x1), (a[1], b[1] - a[1], y0, y1)] {
        if d > 0.0 {
            s = s.min((hi - p) / d);
        } else if d < 0.0 {
            s = s.min((lo - p) / d);
        }
    }
    s.clamp(0.0, 1.0)
}

/// The irradiance every pixel receives from `lights` (with shadows), and the fraction of
/// it that shadows took away (0 where unshadowed), for the panels.
pub fn irradiance(
    geo: &Geometry,
    rays: &Rays,
    lights: &[Light],
    sp: &ShadowParams,
    edge: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = geo.width * geo.height;
    let (mut e, mut shadowed) = (vec![0.0f32; n], vec![0.0f32; n]);
    for i in 0..n {
        let p = geo.point(rays, i);
        let nrm = geo.normals[i];
        let (mut lit, mut blocked) = (0.0f32, 0.0f32);
        for light in lights {
            let d = [
                light.pos[0] - p[0],
                light.pos[1] - p[1],
                light.pos[2] - p[2],
            ];
            let r2 = dot(d, d);
            let Some(omega) = normalize(d) else { continue };
            let cos = dot(nrm, omega);
            if cos <= 0.0 {
                continue;
            }
            let cone = light
                .spot
                .map_or(1.0, |s| s.factor([-omega[0], -omega[1], -omega[2]]));
            let value = light.power * cone * cos / (r2 + light.d0 * light.d0);
            if visible(geo, rays, p, light.pos, sp, edge) {
                lit += value;
            } else {
                blocked += value;
            }
        }
        e[i] = lit;
        if lit + blocked > 0.0 {
            shadowed[i] = blocked / (lit + blocked);
        }
    }
    (e, shadowed)
}
