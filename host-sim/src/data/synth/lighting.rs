//! Illumination conditions and the time-varying light rig of a scene.

use super::geometry::{v3, V3};
use crate::rng::Rng;
use crate::{Error, Result};
use core::f64::consts::TAU;

/// The lighting a condition renders with (before any affine map).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Lighting {
    /// Canonical: ambient plus the fixed lights at constant intensity.
    Static,
    /// Fixed lights with varying intensity plus moving point lights.
    Local,
    /// Static lighting times a scene-wide factor that changes over time.
    Global,
    /// `Local` times the global factor.
    LocalGlobal,
    /// A spot light on the camera plus dim ambient.
    Flashlight,
}

impl Lighting {
    /// All lightings, in a fixed order.
    pub const ALL: [Lighting; 5] = [
        Lighting::Static,
        Lighting::Local,
        Lighting::Global,
        Lighting::LocalGlobal,
        Lighting::Flashlight,
    ];

    /// The name used on the command line and as folder name.
    pub fn name(self) -> &'static str {
        match self {
            Lighting::Static => "static",
            Lighting::Local => "local",
            Lighting::Global => "global",
            Lighting::LocalGlobal => "local_global",
            Lighting::Flashlight => "flashlight",
        }
    }
}

/// The paper's affine intensity maps, on intensities in [0, 1], clamped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Affine {
    /// `I' = 1.5 I + 0.1`.
    Light,
    /// `I' = 0.8 I - 0.2`.
    Dark,
}

impl Affine {
    /// `(gain, offset)`.
    pub fn coefficients(self) -> (f64, f64) {
        match self {
            Affine::Light => (1.5, 0.1),
            Affine::Dark => (0.8, -0.2),
        }
    }

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Affine::Light => "light",
            Affine::Dark => "dark",
        }
    }

    /// Maps one 8-bit value: `round(255 * clamp(gain * v / 255 + offset, 0, 1))`.
    pub fn apply(self, v: u8) -> u8 {
        let (a, b) = self.coefficients();
        let x = (a * (v as f64 / 255.0) + b).clamp(0.0, 1.0);
        (x * 255.0 + 0.5) as u8
    }
}

/// One rendered condition: a lighting and optionally an affine map of its 8-bit images.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Condition {
    /// The lighting.
    pub lighting: Lighting,
    /// The affine map applied afterwards, if any.
    pub affine: Option<Affine>,
}

impl Condition {
    /// A condition without affine map.
    pub const fn plain(lighting: Lighting) -> Condition {
        Condition {
            lighting,
            affine: None,
        }
    }

    /// The default list: static, local, global, local_global, flashlight, light, dark.
    pub fn defaults() -> Vec<Condition> {
        let mut v: Vec<Condition> = Lighting::ALL.iter().map(|&l| Condition::plain(l)).collect();
        for a in [Affine::Light, Affine::Dark] {
            v.push(Condition {
                lighting: Lighting::Static,
                affine: Some(a),
            });
        }
        v
    }

    /// The folder name: the lighting, `light` / `dark` for static with an affine map, else
    /// `<lighting>-<affine>` (for example `global-dark`).
    pub fn name(&self) -> String {
        match (self.lighting, self.affine) {
            (l, None) => l.name().to_string(),
            (Lighting::Static, Some(a)) => a.name().to_string(),
            (l, Some(a)) => format!("{}-{}", l.name(), a.name()),
        }
    }

    /// Parses a name as written by [`Condition::name`] (also `static-light`, `static-dark`).
    ///
    /// # Errors
    /// [`Error::Usage`] listing the valid names.
    pub fn parse(text: &str) -> Result<Condition> {
        let t = text.trim();
        let lighting = |s: &str| Lighting::ALL.into_iter().find(|l| l.name() == s);
        let affine = |s: &str| {
            [Affine::Light, Affine::Dark]
                .into_iter()
                .find(|a| a.name() == s)
        };
        if let Some(l) = lighting(t) {
            return Ok(Condition::plain(l));
        }
        if let Some(a) = affine(t) {
            return Ok(Condition {
                lighting: Lighting::Static,
                affine: Some(a),
            });
        }
        if let Some((l, a)) = t.rsplit_once('-') {
            if let (Some(l), Some(a)) = (lighting(l), affine(a)) {
                return Ok(Condition {
                    lighting: l,
                    affine: Some(a),
                });
            }
        }
        Err(Error::Usage(format!(
            "unknown condition {text:?}: expected one of static, local, global, local_global, \
             flashlight, light, dark, or <lighting>-light / <lighting>-dark (e.g. global-dark)"
        )))
    }

    /// Parses a comma-separated list; empty entries and duplicates are errors.
    ///
    /// # Errors
    /// [`Error::Usage`] naming the bad entry.
    pub fn parse_list(text: &str) -> Result<Vec<Condition>> {
        crate::convert::parse_condition_list(text, Condition::parse, Condition::name)
    }
}

/// A point light: position and intensity (irradiance at 1 m, in the renderer's units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointLight {
    /// World position.
    pub pos: V3,
    /// Intensity.
    pub power: f64,
}

/// A smooth oscillation `c + a sin(2 pi t / period + phase)` (also used by `relight`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Wave {
    /// Centre value.
    pub c: f64,
    /// Amplitude.
    pub a: f64,
    /// Period, seconds.
    pub period: f64,
    /// Phase, radians.
    pub phase: f64,
}

impl Wave {
    /// Centre `c`, amplitude `a`, period uniform in `periods`, phase uniform in `[0, 2 pi)`.
    pub fn random(rng: &mut Rng, c: f64, a: f64, periods: (f64, f64)) -> Wave {
        Wave {
            c,
            a,
            period: rng.range(periods.0, periods.1),
            phase: rng.range(0.0, TAU),
        }
    }

    /// The value at time `t` (seconds).
    pub fn at(&self, t: f64) -> f64 {
        self.c + self.a * libm::sin(TAU * t / self.period + self.phase)
    }
}

/// A light moving on a Lissajous curve through the room.
#[derive(Clone, Debug, PartialEq)]
struct MovingLight {
    path: [Wave; 3],
    power: f64,
    flicker: Wave,
}

/// Ambient irradiance of the static lighting (scaled by `0.85 + 0.15 n_z`).
pub const AMBIENT: f64 = 0.2;
/// Ambient in `local` relative to static.
pub const LOCAL_AMBIENT: f64 = 0.5;
/// Ambient of `flashlight`.
pub const FLASH_AMBIENT: f64 = 0.035;
/// Flashlight intensity.
pub const FLASH_POWER: f64 = 9.0;
/// Flashlight cone: full intensity inside this half angle (degrees) ...
pub const FLASH_INNER_DEG: f64 = 12.0;
/// ... falling smoothly to the spill level at this half angle.
pub const FLASH_OUTER_DEG: f64 = 38.0;
/// Fraction of the flashlight's intensity outside its cone.
pub const FLASH_SPILL: f64 = 0.12;
/// Softening distance of the inverse-square falloff: `1 / (r^2 + d0^2)`.
pub const FALLOFF_D0: f64 = 0.3;
/// Range of the global factor on displayed intensity.
pub const GLOBAL_RANGE: (f64, f64) = (0.3, 1.6);

/// The lights of a scene and how they vary with time.
#[derive(Clone, Debug, PartialEq)]
pub struct LightRig {
    fixed: Vec<PointLight>,
    fixed_mod: Vec<Wave>,
    moving: Vec<MovingLight>,
    global: [Wave; 2],
}

/// The lights at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct LightsAt {
    /// Fixed lights (static intensity).
    pub fixed: Vec<PointLight>,
    /// Intensity factor of each fixed light in `local`.
    pub fixed_factor: Vec<f64>,
    /// Moving lights (position and intensity now).
    pub moving: Vec<PointLight>,
    /// Global factor on radiance (the square of the displayed-intensity factor).
    pub global: f64,
}

impl LightRig {
    /// Random lights for a room of extent `room`; `clearance(p)` is the distance from `p` to
    /// the nearest furniture (0 inside).
    pub fn generate(rng: &mut Rng, room: V3, clearance: impl Fn(V3) -> f64) -> LightRig {
        let n_fixed = 2 + rng.below(2);
        let mut fixed = Vec::new();
        while fixed.len() < n_fixed {
            let p = v3(
                rng.range(0.15, 0.85) * room.x,
                rng.range(0.15, 0.85) * room.y,
                room.z - rng.range(0.3, 0.6),
            );
            if clearance(p) > 0.1 {
                fixed.push(PointLight {
                    pos: p,
                    power: rng.range(2.0, 3.2) * 2.5 / n_fixed as f64,
                });
            }
        }
        let fixed_mod = (0..n_fixed)
            .map(|_| Wave::random(rng, 0.55, 0.5, (3.0, 8.0)))
            .collect();
        let mut moving = Vec::new();
        for _ in 0..2 {
            // A Lissajous curve through the room that keeps 0.15 m from the furniture over
            // the first 200 s (after 20 failed draws: a flat one just below the ceiling).
            let mut light = None;
            for attempt in 0..=20 {
                let ax = (0.5 * room.x - 0.6) * rng.range(0.6, 1.0);
                let ay = (0.5 * room.y - 0.6) * rng.range(0.6, 1.0);
                let (zc, az) = if attempt < 20 {
                    let zc = rng.range(1.3, room.z - 0.6);
                    (
                        zc,
                        rng.range(0.1, 0.4).min(room.z - 0.25 - zc).min(zc - 0.8),
                    )
                } else {
                    (room.z - 0.35, 0.05)
                };
                let m = MovingLight {
                    path: [
                        Wave::random(rng, 0.5 * room.x, ax, (5.0, 11.0)),
                        Wave::random(rng, 0.5 * room.y, ay, (5.0, 11.0)),
                        Wave::random(rng, zc, az, (3.0, 7.0)),
                    ],
                    power: rng.range(4.0, 7.0),
                    flicker: Wave::random(rng, 0.8, 0.6, (2.0, 6.0)),
                };
                let ok = (0..2000).all(|k| {
                    let t = k as f64 * 0.1;
                    clearance(v3(m.path[0].at(t), m.path[1].at(t), m.path[2].at(t))) >= 0.15
                });
                if ok || attempt == 20 {
                    light = Some(m);
                    break;
                }
            }
            moving.extend(light);
        }
        let global = [
            Wave::random(rng, 0.0, 0.65, (4.0, 7.0)),
            Wave::random(rng, 0.0, 0.35, (1.5, 3.0)),
        ];
        LightRig {
            fixed,
            fixed_mod,
            moving,
            global,
        }
    }

    /// The fixed lights.
    pub fn fixed(&self) -> &[PointLight] {
        &self.fixed
    }

    /// The displayed-intensity global factor at time `t`, in [`GLOBAL_RANGE`].
    pub fn global_factor(&self, t: f64) -> f64 {
        let s = 0.5 + 0.5 * (self.global[0].at(t) + self.global[1].at(t));
        let (lo, hi) = GLOBAL_RANGE;
        libm::exp(libm::log(lo) + s.clamp(0.0, 1.0) * (libm::log(hi) - libm::log(lo)))
    }

    /// Everything at time `t`.
    pub fn at(&self, t: f64) -> LightsAt {
        let g = self.global_factor(t);
        LightsAt {
            fixed: self.fixed.clone(),
            fixed_factor: self.fixed_mod.iter().map(|w| w.at(t)).collect(),
            moving: self
                .moving
                .iter()
                .map(|m| PointLight {
                    pos: v3(m.path[0].at(t), m.path[1].at(t), m.path[2].at(t)),
                    power: m.power * m.flicker.at(t),
                })
                .collect(),
            global: g * g,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_names_are_rejected() {
        for c in Condition::defaults() {
            assert_eq!(Condition::parse(&c.name()).unwrap(), c);
        }
        let c = Condition::parse("global-dark").unwrap();
        assert_eq!(
            (c.lighting, c.affine),
            (Lighting::Global, Some(Affine::Dark))
        );
        assert_eq!(c.name(), "global-dark");
        assert_eq!(Condition::parse("static-light").unwrap().name(), "light");
        let l = Condition::parse_list("static,local_global,flashlight-light").unwrap();
        assert_eq!(l.len(), 3);
        for bad in ["sunny", "global-bright", "", "local+global"] {
            let e = Condition::parse(bad).unwrap_err().to_string();
            assert!(e.contains("unknown condition"), "{e}");
        }
        assert!(Condition::parse_list("static,light,static-light")
            .unwrap_err()
            .to_string()
            .contains("twice"));
        assert!(Condition::parse_list("static,,local").is_err());
    }

    #[test]
    fn affine_maps_clamp_and_round() {
        assert_eq!(Affine::Light.apply(0), 26); // 0.1 * 255 = 25.5
        assert_eq!(Affine::Light.apply(200), 255);
        assert_eq!(Affine::Dark.apply(0), 0);
        assert_eq!(Affine::Dark.apply(255), 153); // 0.6 * 255
    }

    #[test]
    fn global_factor_spans_its_range_smoothly() {
        let rig = LightRig::generate(&mut Rng::new(5), v3(7.0, 6.0, 3.0), |_| 1.0);
        let g: Vec<f64> = (0..3000)
            .map(|i| rig.global_factor(i as f64 / 30.0))
            .collect();
        let (lo, hi) = g
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(lo >= 0.3 - 1e-9 && hi <= 1.6 + 1e-9);
        assert!(lo < 0.45 && hi > 1.2, "{lo} {hi}");
        let max_step = g
            .windows(2)
            .map(|w| (w[1] / w[0]).ln().abs())
            .fold(0.0, f64::max);
        assert!(max_step < 0.1, "{max_step}");
    }
}
