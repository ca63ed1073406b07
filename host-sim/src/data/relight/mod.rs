//! Relighting a calibrated RGB-D sequence from its own depth (`host-sim relight`): every
//! frame of one teach run becomes a set of training pairs for the CAT, the original frame
//! as the canonical target and the same frame under other light as inputs.
//!
//! ```text
//! host-sim relight --dataset host-sim/tests/data/tum-fr1-rpy-head --camera tum-fr1 \
//!     --out data/relit --size 320x240 --seed 1 --seeds 3
//! host-sim train --data data/relit --config micro --out models/relit   # --features train
//! ```
//!
//! The model works on plain buffers: an 8-bit RGB image, its depth in metres (along the
//! optical axis, registered to the colour image), the intrinsics (pinhole with optional
//! radial-tangential distortion) and the camera-to-world pose of the frame; [`write`]
//! relights a whole sequence to disk, `host_sim::commands::relight` is the command and
//! `host_sim::report::relight` draws the example panels.
//!
//! # Lighting model
//! **Geometry** ([`geometry`]). Pixel `(u, v)` sees along the ray `(x, y, 1)`, `(x, y)` its
//! undistorted normalised coordinates. Depth becomes inverse depth `w = 1 / z`; pixels
//! without a measurement are filled by push-pull (a pyramid of 2x2 means of the samples;
//! coarse to fine, each empty pixel takes the bilinear value of the level above, then
//! 30 Gauss-Seidel sweeps of the 4-neighbour mean over the empty pixels of the level, so
//! that the fill approaches the harmonic interpolation of the hole's border, which is
//! the plane itself for a hole in a plane), then `w` is smoothed by an edge-aware
//! separable box filter of half width `r = W / 64` pixels (10 at 640) that averages the
//! samples `i - j`, `i + j` in pairs, and only pairs that both lie within 4 % of the
//! centre's `w` (the same surface). A plane's inverse depth is linear in `(x, y)`, so the
//! filter leaves planes exact, next to depth edges too, and evens out the depth
//! sensor's quantisation steps. Points are `P = (x, y, 1) / w`. The normal is
//! `n = t_v x t_u`, turned to face the camera (`n . P < 0`), from tangents
//! `t_u = P(u + s) - P(u - s)` (and the same along `v`) at the step `s = W / 128`
//! (at least 1); where the three samples are not on one surface
//! (`|w(u - s) + w(u + s) - 2 w(u)| > 0.04 w(u)`: a depth edge) the one-sided difference to
//! the neighbour on the centre's surface is used; without either, the view direction.
//!
//! **Albedo** ([`shade`]). The original light is unknown. The 8-bit image is assumed to
//! be gamma-encoded, `I_lin = (I / 255)^2.2`, and to be albedo times a colourless shading
//! that is smooth at the scale `R = max(W, H) / 12`: `I_lin = A S`. The shading is
//! estimated as `S^ = (exp((1 - b) m + b g) - e) / rho`, with `g = box_R(box_R(log(Y +
//! e)))` (two box filters) the local and `m` the frame's mean log luminance (so
//! `exp(...) - e` is a geometric mean of `Y`), `b = 0.5`, the mean albedo `rho = 0.4`
//! and `e = 1e-3`, and `A = clamp(I_lin / max(S^, e / rho), 0, 1)`. With `b = 0.5` half of the
//! slow variation stays in the albedo: a large dark object is not made as bright as a
//! white wall, and a dark corner of the original light is not fully undone. What this
//! cannot separate (the original shadows, highlights and shading finer than `R`) stays
//! in `A`. To keep these errors small the original light is never subtracted: it stays
//! in the result as a dimmed term, and only the new lights go through `A`.
//!
//! **Radiance** of a condition at pixel `p` and time `t` (seconds since the sequence's
//! first frame):
//! ```text
//! L(p) = g(t) [ alpha(t) I_lin(p) + A(p) E(p) ]
//! E(p) = sum_l  P_l(t) c_l(p) max(0, n . w_l) V_l(p) / (r_l^2 + d0^2)
//! ```
//! with `w_l` the unit direction to light `l` at distance `r_l`, `c_l` a spot's cone
//! factor (1 for a point light), `V_l` the light's visibility (0 in shadow),
//! `d0 = 0.15 D` a softening distance and `D` the scene's median depth. The lights'
//! intensities are scaled by `E0 D^2`, `E0` the mean irradiance of the original light
//! (the frames' geometric mean luminance over `rho`), so a light at the distance `D`
//! gives about the original brightness.
//!
//! **Shadows**: the segment from `P` to the light (clipped at 0.1 m in front of the
//! camera) is projected into the image, clipped to it, and sampled evenly there, at
//! most 64 samples at least a pixel apart, skipping the first 1.5 pixels; inverse depth
//! is linear along the image segment, so each sample's depth `z_ray` is exact. The light
//! is blocked when the depth map has a surface in front of a sample:
//! `z_ray - z_map` in `(0.01 z_ray, 0.5 m)`, surfaces being assumed 0.5 m thick (the
//! depth map shows only their front). `z_map` is bilinear in `w` among the four pixels
//! around the sample when they lie on one surface, else the nearest pixel's, so depth
//! edges are not blurred into surfaces that are not there. The part of the ray outside
//! the image counts as unblocked (nothing is known there); the 1 % bias keeps noise from
//! shadowing a surface by itself, and shortens shadows where a ray grazes an edge.
//!
//! **Lights** ([`rig`], all drawn from the seed): the scene is measured on up to eight
//! frames spread over the sequence (mean camera centre `C`, per-axis median surface
//! point `X`, median depth `D`, `E0`). Two point lights move through the scene's world
//! frame (the ground-truth poses bring them into each camera frame, so they stay put in
//! the scene as the camera moves) on Lissajous curves `c_k + a_k sin(2 pi t / T_k +
//! phi_k)` per axis, centred at `C + lambda (X - C)` (`lambda` in 0.35..0.65, plus up to
//! `0.25 D` per axis), amplitudes `0.25..0.5 D`, periods 4-9 s (3-7 s along z), intensity
//! `1..2.5 E0 D^2` times a flicker `0.8 + 0.6 sin(...)` (periods 2-6 s). The
//! flashlight sits 3-12 cm above and up to 8 cm beside the optical centre (so it casts
//! thin shadows), its axis within 0.08 rad of the optical axis, full inside 10-16 degrees,
//! a smooth falloff to 6-15 % spill at 30-42 degrees, intensity `0.7..1.3 E0 D^2`.
//!
//! **Conditions** ([`condition`]), the renderer's names where they fit:
//! - `static`: the original frame, unchanged (the canonical condition, the target);
//! - `local`: `alpha(t) = 0.25 + 0.2 sin(...)` (0.05-0.45, periods 3-8 s) of the original
//!   light plus the two moving lights (strong enough that per-frame affine brightness
//!   compensation loses relocalization on most seeds of the real fixture);
//! - `global`: the original image times `g(t)^2.2`, `g(t) = 0.3 (1.6 / 0.3)^s(t)` in
//!   displayed intensity with `s(t)` a sum of two waves (periods 1.5-7 s), as the
//!   renderer's `global`;
//! - `local_global`: `local` times `g(t)^2.2`;
//! - `flashlight`: 2-6 % of the original light plus the flashlight;
//! - `light`, `dark`: the paper's affine maps `I' = 1.5 I + 0.1` and `I' = 0.8 I - 0.2` on
//!   the 8-bit image in `[0, 1]`, clamped (as the renderer's), after everything else;
//! - camera modifiers, alone (on the original light) or after a lighting
//!   (`local-noise`): `gain` (exposure `x 1.6..3` or `/ 1.6..3`, log-uniform, clipping),
//!   `white_balance` (red and blue gains `exp(+-u)`, `|u|` in 0.15..0.4, green `exp(v)`,
//!   `|v| < 0.1`, normalised to keep luminance), `noise` (Gaussian in linear units,
//!   `sigma^2 = s_r^2 + k x`, `s_r` 0.002-0.008, `k` 0.0005-0.003), `response` (another
//!   response curve `c(x^(1 / gamma))`, `gamma` 1.6-2.8, contrast `c(y) = y + m (y^2 (3 -
//!   2 y) - y)`, `|m|` 0.3-0.9 either sign), `gamma` (display values raised to 1.25-2 or
//!   its inverse).
//!
//! **Camera** ([`sensor`]): `x = gain wb_c L + sigma(x) N(0, 1)`, `y =
//! response(x)^display_gamma`, `v = round(255 clamp(y, 0, 1))`, then the affine map. The
//! neutral camera inverts the linearisation, so `alpha = 1`, no light and no modifier
//! give back the input bytes.
//!
//! # Determinism
//! The rig comes from the seed alone (and the scene measurement); the noise of a frame
//! from the seed, the frame's index in the source sequence and the condition's name, so
//! a frame relit alone, with another stride or among other conditions gets the same
//! bytes. Elementary functions are `libm`'s; frames are independent, so threads do not
//! change the output.

pub mod condition;
pub mod geometry;
pub mod output;
pub mod rig;
pub mod sensor;
pub mod shade;
pub mod write;

#[cfg(test)]
mod tests;

pub use condition::{Condition, Modifier, DEFAULT_CONDITIONS};
pub use geometry::{Geometry, GeometryParams, Rays};
pub use rig::{BoundsBuilder, LightsAt, Rig, SceneBounds};
pub use sensor::Sensor;
pub use shade::{AlbedoParams, Linear, ShadowParams, INPUT_GAMMA};
pub use write::{relight, Example, RelightConfig, RelightSummary};

use crate::data::image::RgbImage;
use crate::data::synth::Lighting;
use crate::rng::{mix, Rng};

/// The parameters of the model that are not random.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Params {
    /// Depth to surfaces.
    pub geometry: GeometryParams,
    /// Image to albedo.
    pub albedo: AlbedoParams,
    /// Shadow rays.
    pub shadows: ShadowParams,
}

impl Params {
    /// The defaults for images `width` pixels wide.
    pub fn for_width(width: usize) -> Params {
        Params {
            geometry: GeometryParams::for_width(width),
            albedo: AlbedoParams::default(),
            shadows: ShadowParams::default(),
        }
    }
}

/// One frame ready to be relit: the original image, its geometry and albedo.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The original image.
    pub rgb: RgbImage,
    /// Surfaces from its depth.
    pub geometry: Geometry,
    /// Linear image and albedo.
    pub linear: Linear,
}

/// The relit images of one frame, and what the panels show of how they were made.
#[derive(Clone, Debug, PartialEq)]
pub struct Relit {
    /// One image per condition, in the order asked.
    pub images: Vec<RgbImage>,
    /// Fraction of the moving lights' irradiance taken by shadows, per pixel, when a
    /// condition used them.
    pub local_shadow: Option<Vec<f32>>,
    /// The same for the flashlight.
    pub flash_shadow: Option<Vec<f32>>,
}

/// The seed of the noise of frame `index` under the condition named `name`.
fn noise_seed(seed: u64, index: u64, name: &str) -> u64 {
    name.bytes()
        .fold(mix(seed, index), |h, b| mix(h, u64::from(b)))
}

impl Frame {
    /// Prepares `rgb` with its `depth` (metres, `0` = none, row-major like `rgb`).
    /// `None` when no pixel has a depth measurement.
    ///
    /// # Panics
    /// When `rgb`, `depth` and `rays` differ in size.
    pub fn new(rays: &Rays, rgb: RgbImage, depth: &[f32], params: &Params) -> Option<Frame> {
        assert_eq!(
            (rgb.width, rgb.height),
            (rays.width(), rays.height()),
            "image and rays differ in size"
        );
        let geometry = Geometry::new(rays, depth, &params.geometry)?;
        let linear = Linear::new(&rgb, &params.albedo);
        Some(Frame {
            rgb,
            geometry,
            linear,
        })
    }

    /// The frame under each of `conditions` with `lights` (the rig's lights at this
    /// frame), noise seeded by the rig's seed, `index` (the frame's index in its source
    /// sequence) and the condition's name.
    pub fn relight(
        &self,
        rays: &Rays,
        rig: &Rig,
        lights: &LightsAt,
        index: u64,
        conditions: &[Condition],
        params: &Params,
    ) -> Relit {
        let needs = |l: &[Lighting]| conditions.iter().any(|c| l.contains(&c.lighting));
        let (geo, edge) = (&self.geometry, params.geometry.edge);
        let local = needs(&[Lighting::Local, Lighting::LocalGlobal])
            .then(|| shade::irradiance(geo, rays, &lights.moving, &params.shadows, edge));
        let flash = needs(&[Lighting::Flashlight]).then(|| {
            shade::irradiance(
                geo,
                rays,
                std::slice::from_ref(&lights.flashlight),
                &params.shadows,
                edge,
            )
        });
        let lin = &self.linear;
        let radiance = |keep: f32, e: Option<&Vec<f32>>, scale: f32| -> Vec<f32> {
            let mut out: Vec<f32> = lin.image.iter().map(|&v| scale * keep * v).collect();
            if let Some(e) = e {
                for (k, o) in out.iter_mut().enumerate() {
                    *o += scale * lin.albedo[k] * e[k / 3];
                }
            }
            out
        };
        let images = conditions
            .iter()
            .map(|c| {
                let mut img = if c.lighting == Lighting::Static && c.modifiers.is_empty() {
                    self.rgb.clone()
                } else {
                    let l = match c.lighting {
                        Lighting::Static => lin.image.clone(),
                        Lighting::Global => radiance(1.0, None, lights.global),
                        Lighting::Local => radiance(lights.room, local.as_ref().map(|x| &x.0), 1.0),
                        Lighting::LocalGlobal => {
                            radiance(lights.room, local.as_ref().map(|x| &x.0), lights.global)
                        }
                        Lighting::Flashlight => {
                            radiance(lights.flash_ambient, flash.as_ref().map(|x| &x.0), 1.0)
                        }
                    };
                    let mut rng = Rng::new(noise_seed(rig.seed, index, &c.name()));
                    RgbImage {
                        width: self.rgb.width,
                        height: self.rgb.height,
                        data: rig.sensor(c).record(&l, &mut rng),
                    }
                };
                if let Some(a) = c.affine {
                    img.data.iter_mut().for_each(|v| *v = a.apply(*v));
                }
                img
            })
            .collect();
        Relit {
            images,
            local_shadow: local.map(|x| x.1),
            flash_shadow: flash.map(|x| x.1),
        }
    }
}
