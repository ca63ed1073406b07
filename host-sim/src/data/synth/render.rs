//! Rendering one frame: one ray cast per pixel gives the geometry (depth, normal, albedo),
//! then every requested lighting is shaded from it.

use super::geometry::{v3, DirBins, Surface, M3, V3};
use super::lighting::{
    Condition, Lighting, LightsAt, PointLight, AMBIENT, FALLOFF_D0, FLASH_AMBIENT, FLASH_INNER_DEG,
    FLASH_OUTER_DEG, FLASH_POWER, FLASH_SPILL, LOCAL_AMBIENT,
};
use super::lightmap::LightMaps;
use super::scene::Scene;
use crate::data::image::{DepthImage, RgbImage};
use crate::rng::{mix, Rng};

/// Depth PNG value per metre (TUM).
pub const DEPTH_SCALE: f64 = 5000.0;
/// Kinect-like axial noise (Nguyen, Izadi & Lovell 2012): `sigma_z(z) = A + B (z - Z0)^2` m.
pub const NOISE_A: f64 = 0.0012;
/// See [`NOISE_A`].
pub const NOISE_B: f64 = 0.0019;
/// See [`NOISE_A`].
pub const NOISE_Z0: f64 = 0.4;

/// The images of one frame: one RGB image per requested condition (in request order) and
/// the depth image they share.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    /// RGB images, one per condition.
    pub rgb: Vec<RgbImage>,
    /// Depth (value / 5000 = metres, 0 = no measurement).
    pub depth: DepthImage,
}

/// Standard deviation of the depth noise at depth `z` (metres).
pub fn depth_sigma(z: f64) -> f64 {
    NOISE_A + NOISE_B * (z - NOISE_Z0) * (z - NOISE_Z0)
}

/// Encodes a depth in metres as a 16-bit TUM value; 0 (no measurement) when it does not fit.
#[inline]
pub fn encode_depth(z: f64) -> u16 {
    let v = z * DEPTH_SCALE + 0.5;
    if (1.0..65536.0).contains(&v) {
        v as u16
    } else {
        0
    }
}

/// Linear radiance to an 8-bit display value (display gamma 2: `255 sqrt(L)`, clamped).
#[inline]
fn display(l: f64) -> u8 {
    (l.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}

#[inline]
fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Irradiance from a point light at `p` with normal `n` (Lambert, softened inverse square,
/// cast shadows through the furniture).
#[inline]
fn point_irradiance(scene: &Scene, p: V3, n: V3, light: &PointLight, bins: &DirBins) -> f64 {
    let l = light.pos - p;
    let r2 = l.dot(l);
    let cos = n.dot(l);
    if cos <= 0.0 {
        return 0.0;
    }
    let cos = cos / r2.sqrt();
    let groups = bins.candidates(-l);
    if groups != 0 && scene.world.occluded_among(p + n * 1e-4, light.pos, groups) {
        return 0.0;
    }
    light.power * cos / (r2 + FALLOFF_D0 * FALLOFF_D0)
}

/// Sub-pixel offsets added to the pixel centre in the edge supersampling: a triangle of
/// radius 0.35 px (angles 15, 135, 255 degrees), so with the centre four samples.
const SUBSAMPLES: [(f64, f64); 3] = [(0.338, 0.091), (-0.247, 0.247), (-0.091, -0.338)];

/// Everything shared by the samples of one frame.
struct FrameCtx<'a> {
    scene: &'a Scene,
    o: V3,
    rot: M3,
    ifx: f64,
    ify: f64,
    cx: f64,
    cy: f64,
    lights: LightsAt,
    cam_bins: DirBins,
    moving_bins: Vec<DirBins>,
    lightings: Vec<Lighting>,
    fixed_maps: Option<&'a LightMaps>,
    need_local: bool,
    need_flash: bool,
    cos_outer: f64,
    cos_inner: f64,
}

/// One camera ray's result: depth, an id of what it saw (surface and which lights reach
/// it), and the linear radiance under each of the frame's lightings.
struct Sample {
    z: f64,
    key: u64,
    radiance: [[f64; 3]; 5],
}

impl FrameCtx<'_> {
    /// Shades the camera ray through image point `(px, py)` (pixel units).
    fn sample(&self, px: f64, py: f64) -> Sample {
        let scene = self.scene;
        let d = self.rot.apply(v3(
            (px - self.cx) * self.ifx,
            (py - self.cy) * self.ify,
            1.0,
        ));
        let hit = scene
            .world
            .cast_among(self.o, d, self.cam_bins.candidates(d));
        let z = hit.t;
        let dn = d.norm();
        let (n, p) = (hit.n, hit.p);
        let cos_view = (-n.dot(d) / dn).clamp(0.0, 1.0);
        // Pixel footprint: z / fx across, stretched on slanted surfaces (cos^-0.75, between
        // the geometric mean and the long axis of the pixel's elliptical footprint).
        let c = cos_view.max(0.05);
        let fp = z * self.ifx / (c.sqrt() * c.sqrt().sqrt());
        let (mat, u, v) = scene.surface(&hit);
        let alb = mat.albedo(u, v, fp);
        let sky = 0.85 + 0.15 * n.z;
        let mut key = match hit.surface {
            Surface::Room(f) => f as u64,
            Surface::Part(g, i, f) => 8 + ((g as u64 * 4096 + i as u64) * 8 + f as u64),
        };
        let (mut e_static, mut e_local) = (0.0, 0.0);
        if let Some(maps) = self.fixed_maps {
            let texel = maps.locate(&scene.world, hit.surface, p);
            let fixed = self.lights.fixed.iter().zip(&self.lights.fixed_factor);
            for (j, (l, f)) in fixed.enumerate() {
                let to = l.pos - p;
                let cos = n.dot(to);
                if cos > 0.0 {
                    let r2 = to.dot(to);
                    let e = maps.visibility(j, &texel) * l.power * cos
                        / r2.sqrt()
                        / (r2 + FALLOFF_D0 * FALLOFF_D0);
                    e_static += e;
                    e_local += e * f;
                }
            }
        }
        // Moving lights' visibility goes into the key: their hard shadow edges are
        // supersampled like silhouettes.
        let mut bit = 32;
        let mut lit = |e: f64| {
            if e > 0.0 {
                key |= 1 << bit;
            }
            bit += 1;
            e
        };
        e_static += AMBIENT * sky;
        if self.need_local {
            for (l, bins) in self.lights.moving.iter().zip(&self.moving_bins) {
                e_local += lit(point_irradiance(scene, p, n, l, bins));
            }
            e_local += AMBIENT * LOCAL_AMBIENT * sky;
        }
        let e_flash = if self.need_flash {
            // The light sits at the camera centre: it lights exactly what the camera sees
            // (no cast shadows are visible), with a cone about the optical axis.
            let cos_axis = 1.0 / dn;
            let spot = FLASH_SPILL
                + (1.0 - FLASH_SPILL) * smoothstep(self.cos_outer, self.cos_inner, cos_axis);
            let r2 = z * z * dn * dn;
            FLASH_AMBIENT * sky + FLASH_POWER * spot * cos_view / (r2 + FALLOFF_D0 * FALLOFF_D0)
        } else {
            0.0
        };
        let mut radiance = [[0.0; 3]; 5];
        for (r, l) in radiance.iter_mut().zip(&self.lightings) {
            let e = match l {
                Lighting::Static => e_static,
                Lighting::Global => e_static * self.lights.global,
                Lighting::Local => e_local,
                Lighting::LocalGlobal => e_local * self.lights.global,
                Lighting::Flashlight => e_flash,
            };
            *r = [alb[0] * e, alb[1] * e, alb[2] * e];
        }
        Sample { z, key, radiance }
    }
}

/// Renders frame `i` of `scene` under each of `conditions` (in that order).
///
/// One ray per pixel centre gives depth and shading; pixels whose ray sees a different
/// surface or different light visibility than a neighbour's (silhouettes, shadow edges) are
/// re-shaded as the mean of the centre and three more sub-samples, so edges do not crawl
/// as the camera moves. Depth always comes from the pixel centre.
pub fn render_conditions(scene: &Scene, i: usize, conditions: &[Condition]) -> RenderedFrame {
    render_conditions_shifted(scene, i, conditions, 0.0)
}

/// As [`render_conditions`], with the camera moved `shift` metres along its own `x` axis
/// (to the right): the right camera of a rectified stereo pair with baseline `shift`. The
/// lights, shading and depth noise are frame `i`'s; depth is the shifted camera's.
pub fn render_conditions_shifted(
    scene: &Scene,
    i: usize,
    conditions: &[Condition],
    shift: f64,
) -> RenderedFrame {
    let (w, h) = scene.size();
    let cam = scene.camera();
    let (o, rot) = scene.camera_frame(i);
    // Exactly the unshifted centre for 0 (no signed-zero change).
    let o = if shift == 0.0 {
        o
    } else {
        o + rot.apply(v3(shift, 0.0, 0.0))
    };
    let lights = scene.lights.at(Scene::timestamp(i));
    // Distinct lightings, in a fixed order, and what they need.
    let mut lightings: Vec<Lighting> = conditions.iter().map(|c| c.lighting).collect();
    lightings.sort();
    lightings.dedup();
    let has = |l: Lighting| lightings.contains(&l);
    let need_local = has(Lighting::Local) || has(Lighting::LocalGlobal);
    let groups = &scene.world.groups;
    let ctx = FrameCtx {
        scene,
        o,
        rot,
        ifx: 1.0 / cam.fx,
        ify: 1.0 / cam.fy,
        cx: cam.cx,
        cy: cam.cy,
        cam_bins: DirBins::new(o, groups),
        moving_bins: if need_local {
            lights
                .moving
                .iter()
                .map(|l| DirBins::new(l.pos, groups))
                .collect()
        } else {
            Vec::new()
        },
        lights,
        fixed_maps: (need_local || has(Lighting::Static) || has(Lighting::Global))
            .then(|| scene.fixed_maps()),
        need_local,
        need_flash: has(Lighting::Flashlight),
        cos_outer: libm::cos(FLASH_OUTER_DEG.to_radians()),
        cos_inner: libm::cos(FLASH_INNER_DEG.to_radians()),
        lightings,
    };
    let nl = ctx.lightings.len();
    let mut buffers: Vec<Vec<u8>> = vec![vec![0u8; w * h * 3]; nl];
    let mut depth = DepthImage::new(w, h);
    let mut keys = vec![0u64; w * h];
    let mut noise = Rng::new(mix(scene.seed() ^ 0x6465_7074_685f_6e7a, i as u64));
    let put = |buffers: &mut [Vec<u8>], k: usize, radiance: &[[f64; 3]; 5], scale: f64| {
        for (buf, r) in buffers.iter_mut().zip(radiance) {
            for c in 0..3 {
                buf[3 * k + c] = display(r[c] * scale);
            }
        }
    };
    // Centre radiance, kept for the edge pass.
    let mut centre = vec![[0.0f32; 3]; w * h * nl];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            let s = ctx.sample(x as f64, y as f64);
            put(&mut buffers, k, &s.radiance, 1.0);
            for (j, r) in s.radiance.iter().take(nl).enumerate() {
                centre[k * nl + j] = [r[0] as f32, r[1] as f32, r[2] as f32];
            }
            keys[k] = s.key;
            let z = if scene.depth_noise {
                s.z + depth_sigma(s.z) * noise.normal()
            } else {
                s.z
            };
            depth.data[k] = encode_depth(z);
        }
    }
    // Edge pixels: a key differing from the right or lower neighbour marks both.
    let mut edge = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            if x + 1 < w && keys[k] != keys[k + 1] {
                edge[k] = true;
                edge[k + 1] = true;
            }
            if y + 1 < h && keys[k] != keys[k + w] {
                edge[k] = true;
                edge[k + w] = true;
            }
        }
    }
    for (k, _) in edge.iter().enumerate().filter(|(_, &e)| e) {
        let (x, y) = ((k % w) as f64, (k / w) as f64);
        let mut sum = [[0.0; 3]; 5];
        for (acc, r) in sum.iter_mut().zip(&centre[k * nl..(k + 1) * nl]) {
            *acc = [r[0] as f64, r[1] as f64, r[2] as f64];
        }
        for (dx, dy) in SUBSAMPLES {
            let s = ctx.sample(x + dx, y + dy);
            for (acc, r) in sum.iter_mut().zip(&s.radiance).take(nl) {
                for c in 0..3 {
                    acc[c] += r[c];
                }
            }
        }
        put(&mut buffers, k, &sum, 1.0 / (1 + SUBSAMPLES.len()) as f64);
    }
    let rgb = conditions
        .iter()
        .map(|c| {
            let j = ctx
                .lightings
                .iter()
                .position(|&l| l == c.lighting)
                .unwrap_or(0);
            let mut data = buffers[j].clone();
            if let Some(aff) = c.affine {
                let lut: [u8; 256] = core::array::from_fn(|v| aff.apply(v as u8));
                for v in data.iter_mut() {
                    *v = lut[*v as usize];
                }
            }
            RgbImage {
                width: w,
                height: h,
                data,
            }
        })
        .collect();
    RenderedFrame { rgb, depth }
}

/// Renders frame `i` of `scene` under one condition: `(rgb, depth)`.
pub fn render_frame(scene: &Scene, i: usize, condition: Condition) -> (RgbImage, DepthImage) {
    let mut f = render_conditions(scene, i, &[condition]);
    (f.rgb.remove(0), f.depth)
}
