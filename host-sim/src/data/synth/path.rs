//! The hand-held camera path: smooth, periodic sums of sinusoids in position and in
//! yaw / pitch / roll.
//!
//! With `s = t / period`, every coordinate is `c + sum_k a_k sin(2 pi k s + phi_k)` with
//! integer `k`, so the path is infinitely smooth and repeats after one period (longer
//! sequences revisit places). Low harmonics (k = 1..3) give the walk; a few harmonics near
//! 1-2.5 Hz with millimetre / sub-degree amplitude give hand shake. The period is chosen so
//! the mean speed is about 0.3 m/s (ETHL/syn1: 9 m in 880 frames at 30 Hz).
//!
//! The camera walks inside a box that keeps it at least 1.0 m from the wall behind it and
//! 1.4 m from the side walls, and 2.4 m from the wall it faces; it looks roughly along `+x`
//! (yaw within about +-45 degrees of it) and a little down, so it sees the facing wall, the
//! side walls, the furniture along them and the floor.

use super::geometry::{v3, M3, V3};
use crate::rng::Rng;
use core::f64::consts::TAU;

/// One harmonic `amp * sin(2 pi k s + phase)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Term {
    k: f64,
    amp: f64,
    phase: f64,
}

fn series(terms: &[Term], s: f64) -> f64 {
    terms
        .iter()
        .map(|t| t.amp * libm::sin(TAU * t.k * s + t.phase))
        .sum()
}

/// A periodic camera path (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraPath {
    /// Seconds per loop.
    pub period: f64,
    centre: V3,
    pos: [Vec<Term>; 3],
    yaw0: f64,
    yaw: Vec<Term>,
    pitch0: f64,
    pitch: Vec<Term>,
    roll: Vec<Term>,
}

/// Mean speed range (m/s).
const SPEED: (f64, f64) = (0.27, 0.33);

impl CameraPath {
    /// A random path inside a room of extent `room` (metres, `x`-length at least 4.8,
    /// `y`-width at least 3.6).
    pub fn generate(rng: &mut Rng, room: V3) -> CameraPath {
        let lo = v3(1.0, 1.4, 1.15);
        let hi = v3(room.x - 2.4, room.y - 1.4, 1.65);
        let centre = (lo + hi) * 0.5;
        let shake_reserve = 0.02;
        let mut pos: [Vec<Term>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let phase = |rng: &mut Rng| rng.range(0.0, TAU);
        for (a, terms) in pos.iter_mut().enumerate() {
            let budget = 0.5 * (hi.get(a) - lo.get(a)) - shake_reserve;
            // Main harmonic: 1 for x, 1 or 2 for y (ellipse or figure eight), 2 for height.
            let main_k = match a {
                0 => 1.0,
                1 if rng.chance(0.5) => 1.0,
                _ => 2.0,
            };
            let a1 = budget * rng.range(0.55, 0.75);
            let a2 = budget * rng.range(0.1, 0.2);
            let a3 = (budget - a1 - a2) * rng.range(0.3, 0.9);
            let other = if main_k == 1.0 { 2.0 } else { 1.0 };
            terms.push(Term {
                k: main_k,
                amp: a1,
                phase: phase(rng),
            });
            terms.push(Term {
                k: other,
                amp: a2,
                phase: phase(rng),
            });
            terms.push(Term {
                k: 3.0,
                amp: a3,
                phase: phase(rng),
            });
        }
        let mut path = CameraPath {
            period: 1.0,
            centre,
            pos,
            yaw0: rng.range(-0.3, 0.3),
            yaw: Vec::new(),
            pitch0: rng.range(-0.3, -0.15),
            pitch: Vec::new(),
            roll: Vec::new(),
        };
        // Period from the arc length of the walk, for the chosen mean speed.
        let n = 4000;
        let length: f64 = (0..n)
            .map(|i| {
                let s0 = i as f64 / n as f64;
                let s1 = (i + 1) as f64 / n as f64;
                (path.position_s(s1) - path.position_s(s0)).norm()
            })
            .sum();
        let period = length / rng.range(SPEED.0, SPEED.1);
        path.period = period;
        // Hand shake: harmonics near 1.1 and 2.3 Hz.
        let shake_k =
            |hz: f64, rng: &mut Rng| (hz * period + rng.range(-0.5, 0.5)).round().max(4.0);
        for terms in path.pos.iter_mut() {
            for (hz, amp) in [(1.1, 0.004), (2.3, 0.002)] {
                let k = shake_k(hz, rng);
                terms.push(Term {
                    k,
                    amp: amp * rng.range(0.5, 1.0),
                    phase: phase(rng),
                });
            }
        }
        // Orientation: yaw swings by up to ~0.5 rad, pitch and roll gently.
        let yaw_room = 0.8 - path.yaw0.abs();
        let y1 = rng.range(0.5, 0.8) * yaw_room;
        let y2 = rng.range(0.1, 0.25) * yaw_room;
        path.yaw = vec![
            Term {
                k: 1.0,
                amp: y1,
                phase: phase(rng),
            },
            Term {
                k: 2.0,
                amp: y2,
                phase: phase(rng),
            },
        ];
        path.pitch = vec![
            Term {
                k: 1.0,
                amp: rng.range(0.04, 0.1),
                phase: phase(rng),
            },
            Term {
                k: 3.0,
                amp: rng.range(0.02, 0.05),
                phase: phase(rng),
            },
        ];
        path.roll = vec![Term {
            k: 2.0,
            amp: rng.range(0.01, 0.04),
            phase: phase(rng),
        }];
        for (terms, amp) in [
            (&mut path.yaw, 0.003),
            (&mut path.pitch, 0.003),
            (&mut path.roll, 0.002),
        ] {
            for hz in [1.3, 2.1] {
                let k = shake_k(hz, rng);
                terms.push(Term {
                    k,
                    amp: amp * rng.range(0.5, 1.0),
                    phase: phase(rng),
                });
            }
        }
        path
    }

    fn position_s(&self, s: f64) -> V3 {
        self.centre
            + v3(
                series(&self.pos[0], s),
                series(&self.pos[1], s),
                series(&self.pos[2], s),
            )
    }

    /// Camera centre at time `t` (seconds).
    pub fn position(&self, t: f64) -> V3 {
        self.position_s(t / self.period)
    }

    /// Camera-to-world rotation at time `t`: columns right, down, forward (optical frame).
    pub fn rotation(&self, t: f64) -> M3 {
        let s = t / self.period;
        let yaw = self.yaw0 + series(&self.yaw, s);
        let pitch = self.pitch0 + series(&self.pitch, s);
        let roll = series(&self.roll, s);
        let (sy, cy) = (libm::sin(yaw), libm::cos(yaw));
        let (sp, cp) = (libm::sin(pitch), libm::cos(pitch));
        let (sr, cr) = (libm::sin(roll), libm::cos(roll));
        let f = v3(cp * cy, cp * sy, sp);
        let r0 = v3(sy, -cy, 0.0);
        let d0 = f.cross(r0);
        let r = r0 * cr + d0 * sr;
        let d = d0 * cr - r0 * sr;
        M3 { cols: [r, d, f] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_is_smooth_periodic_and_at_walking_speed() {
        let room = v3(7.0, 6.0, 2.8);
        let p = CameraPath::generate(&mut Rng::new(11), room);
        assert!(p.period > 10.0, "{}", p.period);
        let dt = 1.0 / 30.0;
        let n = (p.period / dt) as usize;
        let mut len = 0.0;
        let mut max_step: f64 = 0.0;
        let mut max_rot: f64 = 0.0;
        for i in 0..n {
            let (a, b) = (p.position(i as f64 * dt), p.position((i + 1) as f64 * dt));
            let step = (b - a).norm();
            len += step;
            max_step = max_step.max(step);
            let (ra, rb) = (p.rotation(i as f64 * dt), p.rotation((i + 1) as f64 * dt));
            let c = ra.cols[2].dot(rb.cols[2]).min(1.0);
            max_rot = max_rot.max(libm::acos(c));
            // Inside the walking box.
            assert!(a.x >= 0.99 && a.x <= room.x - 2.39 && a.y >= 1.39 && a.y <= room.y - 1.39);
        }
        let speed = len / (n as f64 * dt);
        assert!((0.25..0.4).contains(&speed), "{speed}");
        assert!(max_step < 0.03, "{max_step}");
        assert!(max_rot < 0.03, "{max_rot}");
        assert!((p.position(p.period) - p.position(0.0)).norm() < 1e-9);
        // Orthonormal, right-handed optical frame (x right, y down, z forward).
        let r = p.rotation(3.0);
        let [x, y, z] = r.cols;
        assert!((x.cross(y) - z).norm() < 1e-12 && (x.norm() - 1.0).abs() < 1e-12);
        assert!(y.z < 0.0, "image down points down in the world");
    }
}
