//! The seeded lights and camera of one relighting: what the scene looks like from a few
//! of its frames ([`SceneBounds`]), moving point lights in the scene's frame, the
//! camera-mounted flashlight, the time-varying factors, and the camera modifiers.

use super::condition::{Condition, Modifier};
use super::geometry::{Geometry, Rays};
use super::sensor::{Noise, Response, Sensor};
use super::shade::{Light, Linear, Spot, INPUT_GAMMA};
use crate::data::synth::lighting::{Wave, GLOBAL_RANGE};
use crate::rng::{mix, Rng};
use crate::Pose;
use nalgebra::Point3;

/// Every this many pixels (in both directions) a sample is taken for [`SceneBounds`].
const BOUNDS_GRID: usize = 8;

/// The scale and place of a scene, from the depth and poses of some of its frames: what
/// the lights are placed and scaled by.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SceneBounds {
    /// Mean camera centre (world frame).
    pub camera_centre: [f64; 3],
    /// Per-axis median of the measured surface points (world frame).
    pub scene_centre: [f64; 3],
    /// Median measured depth (metres).
    pub median_depth: f64,
    /// Geometric mean over the frames of the original light's mean irradiance
    /// ([`Linear::irradiance`]).
    pub irradiance: f64,
}

/// Collects samples for [`SceneBounds`].
#[derive(Clone, Debug, Default)]
pub struct BoundsBuilder {
    cameras: Vec<[f64; 3]>,
    points: [Vec<f64>; 3],
    depths: Vec<f64>,
    log_irradiance: Vec<f64>,
}

impl BoundsBuilder {
    /// Adds a frame: its camera-to-world `pose`, the measured pixels of `geo` on a grid,
    /// its original light's irradiance.
    pub fn add(&mut self, rays: &Rays, geo: &Geometry, lin: &Linear, pose: &Pose) {
        let c = pose.translation.vector;
        self.cameras.push([c.x, c.y, c.z]);
        for v in (0..geo.height).step_by(BOUNDS_GRID) {
            for u in (0..geo.width).step_by(BOUNDS_GRID) {
                let i = v * geo.width + u;
                if !geo.measured[i] {
                    continue;
                }
                let p = geo.point(rays, i).map(f64::from);
                let q = pose * Point3::new(p[0], p[1], p[2]);
                for (axis, list) in self.points.iter_mut().enumerate() {
                    list.push(q[axis]);
                }
                self.depths.push(p[2]);
            }
        }
        self.log_irradiance
            .push(f64::from(lin.irradiance.max(1e-6)).ln());
    }

    /// The bounds, or `None` without any measured sample.
    pub fn finish(mut self) -> Option<SceneBounds> {
        if self.depths.is_empty() {
            return None;
        }
        let n = self.cameras.len() as f64;
        let mut camera_centre = [0.0; 3];
        for c in &self.cameras {
            for k in 0..3 {
                camera_centre[k] += c[k] / n;
            }
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let [mut px, mut py, mut pz] = std::mem::take(&mut self.points);
        Some(SceneBounds {
            camera_centre,
            scene_centre: [median(&mut px), median(&mut py), median(&mut pz)],
            median_depth: median(&mut self.depths),
            irradiance: (self.log_irradiance.iter().sum::<f64>() / n).exp(),
        })
    }
}

/// A point light moving on a Lissajous curve through the scene (world frame).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MovingLight {
    /// x, y, z of the path.
    pub path: [Wave; 3],
    /// Intensity before flicker.
    pub power: f64,
    /// Intensity factor over time.
    pub flicker: Wave,
}

/// The camera-mounted flashlight (camera frame).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Flashlight {
    /// Offset from the optical centre (metres).
    pub offset: [f32; 3],
    /// Its cone.
    pub spot: Spot,
    /// Intensity.
    pub power: f32,
    /// Factor on the original light (what is left of the room's light).
    pub ambient: f32,
}

/// Everything random of one relighting, drawn from its seed.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Rig {
    /// The seed.
    pub seed: u64,
    /// What the lights are placed and scaled by.
    pub bounds: SceneBounds,
    /// Softening distance of every light's falloff (metres).
    pub d0: f64,
    /// Moving lights of `local` and `local_global`.
    pub moving: Vec<MovingLight>,
    /// Factor on the original light in `local` and `local_global`.
    pub room: Wave,
    /// The two waves of the global factor.
    pub global: [Wave; 2],
    /// The flashlight.
    pub flashlight: Flashlight,
    /// `gain`.
    pub gain: f32,
    /// `white_balance`.
    pub white_balance: [f32; 3],
    /// `noise`.
    pub noise: Noise,
    /// `response`.
    pub response: Response,
    /// `gamma`.
    pub display_gamma: f32,
}

/// The lights of a rig at one frame, in that frame's camera coordinates.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LightsAt {
    /// Moving lights.
    pub moving: Vec<Light>,
    /// Factor on the original light in `local` and `local_global`.
    pub room: f32,
    /// Factor on radiance in `global` and `local_global`.
    pub global: f32,
    /// The flashlight.
    pub flashlight: Light,
    /// Factor on the original light in `flashlight`.
    pub flash_ambient: f32,
}

/// Either `lo..hi` or, with probability one half, `1/hi..1/lo`, log-uniformly.
fn either_side(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    let x = rng.range(lo.ln(), hi.ln()).exp();
    if rng.chance(0.5) {
        x
    } else {
        1.0 / x
    }
}

impl Rig {
    /// Draws a rig from `seed` for a scene of `bounds` (see the module documentation of
    /// [`super`] for the ranges).
    pub fn generate(seed: u64, bounds: SceneBounds) -> Rig {
        let d = bounds.median_depth;
        let e0 = bounds.irradiance;
        let mut rng = Rng::new(mix(seed, 0x6c69_6768_7473)); // "lights"
        let mut moving = Vec::new();
        for _ in 0..2 {
            let lambda = rng.range(0.35, 0.65);
            let path = std::array::from_fn(|k| {
                let c = bounds.camera_centre[k]
                    + lambda * (bounds.scene_centre[k] - bounds.camera_centre[k])
                    + rng.range(-0.25, 0.25) * d;
                let a = rng.range(0.25, 0.5) * d;
                let periods = if k == 2 { (3.0, 7.0) } else { (4.0, 9.0) };
                Wave::random(&mut rng, c, a, periods)
            });
            moving.push(MovingLight {
                path,
                power: rng.range(1.0, 2.5) * e0 * d * d,
                flicker: Wave::random(&mut rng, 0.8, 0.6, (2.0, 6.0)),
            });
        }
        let room = Wave::random(&mut rng, 0.25, 0.2, (3.0, 8.0));
        let global = [
            Wave::random(&mut rng, 0.0, 0.65, (4.0, 7.0)),
            Wave::random(&mut rng, 0.0, 0.35, (1.5, 3.0)),
        ];
        let deg = |a: f64| (a.to_radians().cos()) as f32;
        let dir = [rng.range(-0.08, 0.08), rng.range(-0.08, 0.08), 1.0];
        let norm = (dir[0] * dir[0] + dir[1] * dir[1] + 1.0).sqrt();
        let flashlight = Flashlight {
            offset: [
                rng.range(-0.08, 0.08) as f32,
                rng.range(-0.12, -0.03) as f32,
                0.0,
            ],
            spot: Spot {
                dir: dir.map(|v| (v / norm) as f32),
                cos_inner: deg(rng.range(10.0, 16.0)),
                cos_outer: deg(rng.range(30.0, 42.0)),
                spill: rng.range(0.06, 0.15) as f32,
            },
            power: (rng.range(0.7, 1.3) * e0 * d * d) as f32,
            ambient: rng.range(0.02, 0.06) as f32,
        };
        let mut cam = Rng::new(mix(seed, 0x6361_6d65_7261)); // "camera"
        let gain = either_side(&mut cam, 1.6, 3.0) as f32;
        let u = either_side(&mut cam, (0.15f64).exp(), (0.4f64).exp()).ln();
        let tint = cam.range(-0.1, 0.1);
        let wb = [u.exp(), tint.exp(), (-u).exp()];
        let y = 0.299 * wb[0] + 0.587 * wb[1] + 0.114 * wb[2];
        let noise = Noise {
            read: cam.range(0.002, 0.008) as f32,
            shot: cam.range(0.0005, 0.003) as f32,
        };
        let response = Response {
            gamma: cam.range(1.6, 2.8) as f32,
            contrast: (cam.range(0.3, 0.9) * if cam.chance(0.5) { 1.0 } else { -1.0 }) as f32,
        };
        let display_gamma = either_side(&mut cam, 1.25, 2.0) as f32;
        Rig {
            seed,
            bounds,
            d0: 0.15 * d,
            moving,
            room,
            global,
            flashlight,
            gain,
            white_balance: wb.map(|v| (v / y) as f32),
            noise,
            response,
            display_gamma,
        }
    }

    /// The displayed-intensity global factor at `t`: `lo (hi / lo)^s` over the
    /// renderer's range `GLOBAL_RANGE`, `s = clamp(0.5 + 0.5 (w1(t) + w2(t)), 0, 1)`.
    pub fn global_factor(&self, t: f64) -> f64 {
        let s = (0.5 + 0.5 * (self.global[0].at(t) + self.global[1].at(t))).clamp(0.0, 1.0);
        let (lo, hi) = GLOBAL_RANGE;
        lo * libm::pow(hi / lo, s)
    }

    /// The lights at time `t` (seconds since the sequence's first frame) for a camera at
    /// `pose` (camera to world).
    pub fn at(&self, t: f64, pose: &Pose) -> LightsAt {
        let to_cam = pose.inverse();
        let d0 = self.d0 as f32;
        let moving = self
            .moving
            .iter()
            .map(|m| {
                let w = Point3::new(m.path[0].at(t), m.path[1].at(t), m.path[2].at(t));
                let c = to_cam * w;
                Light {
                    pos: [c.x as f32, c.y as f32, c.z as f32],
                    power: (m.power * m.flicker.at(t)) as f32,
                    d0,
                    spot: None,
                }
            })
            .collect();
        let f = &self.flashlight;
        LightsAt {
            moving,
            room: self.room.at(t) as f32,
            global: libm::powf(self.global_factor(t) as f32, INPUT_GAMMA),
            flashlight: Light {
                pos: f.offset,
                power: f.power,
                d0,
                spot: Some(f.spot),
            },
            flash_ambient: f.ambient,
        }
    }

    /// The camera of `cond`: [`Sensor::NEUTRAL`] with this rig's value for each modifier.
    pub fn sensor(&self, cond: &Condition) -> Sensor {
        let mut s = Sensor::NEUTRAL;
        for m in &cond.modifiers {
            match m {
                Modifier::Gain => s.gain = self.gain,
                Modifier::WhiteBalance => s.white_balance = self.white_balance,
                Modifier::Noise => s.noise = Some(self.noise),
                Modifier::Response => s.response = self.response,
                Modifier::Gamma => s.display_gamma = self.display_gamma,
            }
        }
        s
    }
}
