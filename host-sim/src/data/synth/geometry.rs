//! Ray casting against the scene: the room (an axis-aligned box seen from inside) and
//! furniture made of boxes, each rotated about the vertical axis.
//!
//! World frame: `x`, `y` horizontal, `z` up, metres; the room spans `[0, size]` on each axis.

use std::ops::{Add, Mul, Neg, Sub};

/// A 3-vector of `f64` (small and `Copy`, for the inner loops).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct V3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// Shorthand constructor.
pub const fn v3(x: f64, y: f64, z: f64) -> V3 {
    V3 { x, y, z }
}

impl V3 {
    /// Dot product.
    #[inline]
    pub fn dot(self, o: V3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// Cross product.
    #[inline]
    pub fn cross(self, o: V3) -> V3 {
        v3(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    /// Euclidean length.
    #[inline]
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// Component `i` (0 = x, 1 = y, 2 = z).
    #[inline]
    pub fn get(self, i: usize) -> f64 {
        match i {
            0 => self.x,
            1 => self.y,
            _ => self.z,
        }
    }
}

impl Add for V3 {
    type Output = V3;
    #[inline]
    fn add(self, o: V3) -> V3 {
        v3(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        v3(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl Mul<f64> for V3 {
    type Output = V3;
    #[inline]
    fn mul(self, s: f64) -> V3 {
        v3(self.x * s, self.y * s, self.z * s)
    }
}
impl Neg for V3 {
    type Output = V3;
    #[inline]
    fn neg(self) -> V3 {
        v3(-self.x, -self.y, -self.z)
    }
}

/// A rotation as its three columns (camera-to-world: right, down, forward).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M3 {
    /// The columns.
    pub cols: [V3; 3],
}

impl M3 {
    /// `M v`.
    #[inline]
    pub fn apply(&self, v: V3) -> V3 {
        self.cols[0] * v.x + self.cols[1] * v.y + self.cols[2] * v.z
    }
}

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: V3,
    /// Upper corner.
    pub max: V3,
}

impl Aabb {
    /// Whether the ray `o + t d`, `t` in `(t0, t1)`, meets the box; `inv` is `1 / d` per axis.
    #[inline]
    pub fn hit(&self, o: V3, inv: V3, t0: f64, t1: f64) -> bool {
        let (mut lo, mut hi) = (t0, t1);
        for a in 0..3 {
            let ta = (self.min.get(a) - o.get(a)) * inv.get(a);
            let tb = (self.max.get(a) - o.get(a)) * inv.get(a);
            lo = lo.max(ta.min(tb));
            hi = hi.min(ta.max(tb));
        }
        lo <= hi
    }

    /// The smallest box holding both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb {
            min: v3(
                self.min.x.min(o.min.x),
                self.min.y.min(o.min.y),
                self.min.z.min(o.min.z),
            ),
            max: v3(
                self.max.x.max(o.max.x),
                self.max.y.max(o.max.y),
                self.max.z.max(o.max.z),
            ),
        }
    }

    /// Whether the two boxes overlap in `x` and `y` after growing this one by `margin`.
    pub fn overlaps_xy(&self, o: &Aabb, margin: f64) -> bool {
        self.min.x - margin < o.max.x
            && o.min.x < self.max.x + margin
            && self.min.y - margin < o.max.y
            && o.min.y < self.max.y + margin
    }

    /// Distance from `p` to the box (0 inside).
    pub fn distance(&self, p: V3) -> f64 {
        let d = |a: usize| {
            (self.min.get(a) - p.get(a))
                .max(p.get(a) - self.max.get(a))
                .max(0.0)
        };
        v3(d(0), d(1), d(2)).norm()
    }
}

/// A box with half extents `h` about centre `c`, rotated by a yaw angle about the vertical.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    /// Centre (world).
    pub c: V3,
    /// Half extents along the box's own axes.
    pub h: V3,
    /// cos of the yaw angle.
    pub cos: f64,
    /// sin of the yaw angle.
    pub sin: f64,
    /// Index of the box's material.
    pub material: usize,
    /// Offset added to the box's local coordinates before texturing (decorrelates boxes).
    pub tex_offset: V3,
}

impl Obb {
    /// A box from centre, half extents and yaw (cos, sin).
    pub fn new(c: V3, h: V3, cos: f64, sin: f64, material: usize, tex_offset: V3) -> Obb {
        Obb {
            c,
            h,
            cos,
            sin,
            material,
            tex_offset,
        }
    }

    /// A world direction in the box frame.
    #[inline]
    pub fn dir_to_local(&self, d: V3) -> V3 {
        v3(
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
            d.z,
        )
    }

    /// A box-frame direction in the world.
    #[inline]
    pub fn dir_to_world(&self, d: V3) -> V3 {
        v3(
            self.cos * d.x - self.sin * d.y,
            self.sin * d.x + self.cos * d.y,
            d.z,
        )
    }

    /// A world point in the box frame (origin at the centre).
    #[inline]
    pub fn to_local(&self, p: V3) -> V3 {
        self.dir_to_local(p - self.c)
    }

    /// The first entry of the ray `o + t d` (`t > 1e-9`): `(t, axis, sign of the face normal)`.
    #[inline]
    pub fn intersect(&self, o: V3, d: V3) -> Option<(f64, usize, f64)> {
        let lo = self.to_local(o);
        let ld = self.dir_to_local(d);
        let (mut t_in, mut t_out) = (f64::NEG_INFINITY, f64::INFINITY);
        let (mut axis, mut sign) = (0, 1.0);
        for a in 0..3 {
            let (oa, da, ha) = (lo.get(a), ld.get(a), self.h.get(a));
            if da == 0.0 {
                if oa.abs() > ha {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / da;
            let (t1, t2) = ((-ha - oa) * inv, (ha - oa) * inv);
            let (near, far, s) = if t1 < t2 {
                (t1, t2, -1.0)
            } else {
                (t2, t1, 1.0)
            };
            if near > t_in {
                t_in = near;
                axis = a;
                sign = s;
            }
            t_out = t_out.min(far);
        }
        (t_in <= t_out && t_in > 1e-9).then_some((t_in, axis, sign))
    }

    /// Whether the segment `o + t d`, `t` in `(0, t_max)`, passes through the box.
    #[inline]
    pub fn blocks(&self, o: V3, d: V3, t_max: f64) -> bool {
        let lo = self.to_local(o);
        let ld = self.dir_to_local(d);
        let (mut t_in, mut t_out) = (0.0f64, t_max);
        for a in 0..3 {
            let (oa, da, ha) = (lo.get(a), ld.get(a), self.h.get(a));
            if da == 0.0 {
                if oa.abs() > ha {
                    return false;
                }
                continue;
            }
            let inv = 1.0 / da;
            let (t1, t2) = ((-ha - oa) * inv, (ha - oa) * inv);
            t_in = t_in.max(t1.min(t2));
            t_out = t_out.min(t1.max(t2));
            if t_in > t_out {
                return false;
            }
        }
        true
    }

    /// The world-axis bounding box.
    pub fn bounds(&self) -> Aabb {
        let hx = self.cos.abs() * self.h.x + self.sin.abs() * self.h.y;
        let hy = self.sin.abs() * self.h.x + self.cos.abs() * self.h.y;
        let e = v3(hx, hy, self.h.z);
        Aabb {
            min: self.c - e,
            max: self.c + e,
        }
    }

    /// Distance from a world point to the box (0 inside).
    pub fn distance(&self, p: V3) -> f64 {
        let l = self.to_local(p);
        let d = |a: usize| (l.get(a).abs() - self.h.get(a)).max(0.0);
        v3(d(0), d(1), d(2)).norm()
    }
}

/// Parts per cluster inside a [`Group`].
const CLUSTER: usize = 4;

/// Boxes that belong together (one piece of furniture and what stands on it), with their
/// bound, and bounds of runs of `CLUSTER` (4) consecutive parts (parts are generated in
/// spatial order, so a ray skips most of a shelf full of books).
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// World bound of all parts.
    pub bounds: Aabb,
    /// The parts.
    pub parts: Vec<Obb>,
    clusters: Vec<Aabb>,
}

fn bound_of(parts: &[Obb]) -> Aabb {
    parts
        .iter()
        .skip(1)
        .fold(parts[0].bounds(), |b, p| b.union(&p.bounds()))
}

impl Group {
    /// A group from its parts (at least one).
    pub fn new(parts: Vec<Obb>) -> Group {
        Group {
            bounds: bound_of(&parts),
            clusters: parts.chunks(CLUSTER).map(bound_of).collect(),
            parts,
        }
    }

    /// Calls `f(index, part)` for the parts whose cluster the ray `o + t d`, `t` in
    /// `(0, t_max)`, meets (`inv = 1 / d`), until `f` returns true; returns whether it did.
    #[inline]
    fn visit(&self, o: V3, inv: V3, t_max: f64, mut f: impl FnMut(usize, &Obb) -> bool) -> bool {
        let single = self.clusters.len() == 1;
        for (c, bound) in self.clusters.iter().enumerate() {
            if !single && !bound.hit(o, inv, 0.0, t_max) {
                continue;
            }
            let first = c * CLUSTER;
            let end = (first + CLUSTER).min(self.parts.len());
            for (i, part) in self.parts[first..end].iter().enumerate() {
                if f(first + i, part) {
                    return true;
                }
            }
        }
        false
    }
}

/// Bins per side of each cube face in [`DirBins`].
const BINS: usize = 16;

/// Which furniture groups can lie in each direction seen from one point: a cube map of
/// `6 x 16 x 16` direction bins, each with a bit mask of groups (at most 32). A ray from
/// the point only needs testing against the groups of its direction's bin; the answer is
/// exact, only faster.
#[derive(Clone, Debug, PartialEq)]
pub struct DirBins {
    origin: V3,
    masks: Vec<u32>,
}

/// The cube face and in-face bin of direction `d`.
#[inline]
fn dir_bin(d: V3) -> usize {
    let (ax, ay, az) = (d.x.abs(), d.y.abs(), d.z.abs());
    let (face, m, u, v) = if ax >= ay && ax >= az {
        (usize::from(d.x < 0.0), ax, d.y, d.z)
    } else if ay >= az {
        (2 + usize::from(d.y < 0.0), ay, d.z, d.x)
    } else {
        (4 + usize::from(d.z < 0.0), az, d.x, d.y)
    };
    if m == 0.0 {
        return 0;
    }
    let cell = |c: f64| (((c / m + 1.0) * 0.5 * BINS as f64) as usize).min(BINS - 1);
    (face * BINS + cell(u)) * BINS + cell(v)
}

impl DirBins {
    /// Bins for rays leaving `origin` (`groups.len() <= 32`).
    pub fn new(origin: V3, groups: &[Group]) -> DirBins {
        let mut masks = vec![0u32; 6 * BINS * BINS];
        for (gi, g) in groups.iter().enumerate().take(32) {
            let bit = 1u32 << gi;
            let b = g.bounds;
            let inside = (0..3).all(|a| {
                b.min.get(a) - 1e-6 <= origin.get(a) && origin.get(a) <= b.max.get(a) + 1e-6
            });
            let corners: Vec<V3> = (0..8)
                .map(|k| {
                    v3(
                        if k & 1 == 0 { b.min.x } else { b.max.x },
                        if k & 2 == 0 { b.min.y } else { b.max.y },
                        if k & 4 == 0 { b.min.z } else { b.max.z },
                    ) - origin
                })
                .collect();
            for face in 0..6 {
                let (a, sign) = (face / 2, if face % 2 == 0 { 1.0 } else { -1.0 });
                // In-face axes, in the order `dir_bin` uses.
                let (ua, va) = match a {
                    0 => (1, 2),
                    1 => (2, 0),
                    _ => (0, 1),
                };
                let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
                let mut any = false;
                let mut add = |q: V3, m: f64| {
                    let (u, v) = (q.get(ua) / m, q.get(va) / m);
                    lo = (lo.0.min(u), lo.1.min(v));
                    hi = (hi.0.max(u), hi.1.max(v));
                    any = true;
                };
                let eps = 1e-6;
                if inside {
                    add(v3(0.0, 0.0, 0.0), 1.0);
                    lo = (-1.0, -1.0);
                    hi = (1.0, 1.0);
                } else {
                    for q in &corners {
                        let m = sign * q.get(a);
                        if m >= eps {
                            add(*q, m);
                        }
                    }
                    // Where the box crosses the plane m = eps, its projection runs off to
                    // infinity: add the crossing points of its edges.
                    for i in 0..8usize {
                        for bit_axis in [1usize, 2, 4] {
                            let j = i | bit_axis;
                            if j == i {
                                continue;
                            }
                            let (p, q) = (corners[i], corners[j]);
                            let (mp, mq) = (sign * p.get(a), sign * q.get(a));
                            if (mp - eps) * (mq - eps) < 0.0 {
                                let t = (eps - mp) / (mq - mp);
                                add(p + (q - p) * t, eps);
                            }
                        }
                    }
                }
                if !any {
                    continue;
                }
                let cell = |c: f64| {
                    (((c.clamp(-1.0, 1.0) + 1.0) * 0.5 * BINS as f64) as usize).min(BINS - 1)
                };
                if lo.0 > 1.0 || lo.1 > 1.0 || hi.0 < -1.0 || hi.1 < -1.0 {
                    continue;
                }
                for i in cell(lo.0)..=cell(hi.0) {
                    for j in cell(lo.1)..=cell(hi.1) {
                        masks[(face * BINS + i) * BINS + j] |= bit;
                    }
                }
            }
        }
        DirBins { origin, masks }
    }

    /// The groups a ray from the origin along `d` may meet.
    #[inline]
    pub fn candidates(&self, d: V3) -> u32 {
        self.masks[dir_bin(d)]
    }

    /// The point the bins are for.
    pub fn origin(&self) -> V3 {
        self.origin
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    /// A room face: 0 `x = 0`, 1 `x = Lx`, 2 `y = 0`, 3 `y = Ly`, 4 floor, 5 ceiling.
    Room(usize),
    /// A furniture box: group, part, and the face `2 axis + (1 if the normal points along
    /// +axis)` in the box frame.
    Part(usize, usize, usize),
}

/// A ray hit: parameter, point, unit normal facing the ray, and the surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (for camera rays with unit optical-axis component, the depth `z`).
    pub t: f64,
    /// World point.
    pub p: V3,
    /// Unit outward normal of the surface.
    pub n: V3,
    /// Which surface.
    pub surface: Surface,
}

/// The static geometry of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// Room extent (metres); the room is `[0, size]`.
    pub size: V3,
    /// Furniture.
    pub groups: Vec<Group>,
}

impl World {
    /// Casts a ray from a point inside the room (`d` need not be unit length).
    pub fn cast(&self, o: V3, d: V3) -> Hit {
        self.cast_among(o, d, u32::MAX)
    }

    /// [`World::cast`] testing only the groups in the bit mask `groups` (from [`DirBins`]).
    #[inline]
    pub fn cast_among(&self, o: V3, d: V3, groups: u32) -> Hit {
        let mut best_t = f64::INFINITY;
        let mut face = 0;
        for a in 0..3 {
            let da = d.get(a);
            let (t, f) = if da > 0.0 {
                ((self.size.get(a) - o.get(a)) / da, 2 * a + 1)
            } else if da < 0.0 {
                (-o.get(a) / da, 2 * a)
            } else {
                continue;
            };
            if t < best_t {
                best_t = t;
                face = f;
            }
        }
        let mut surface = Surface::Room(face);
        let mut n = [v3(1.0, 0.0, 0.0), v3(0.0, 1.0, 0.0), v3(0.0, 0.0, 1.0)][face / 2];
        if face % 2 == 1 {
            n = -n;
        }
        let inv = v3(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
        let mut bits = groups;
        while bits != 0 {
            let gi = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let Some(g) = self.groups.get(gi) else { break };
            if !g.bounds.hit(o, inv, 0.0, best_t) {
                continue;
            }
            g.visit(o, inv, best_t, |pi, part| {
                if let Some((t, axis, sign)) = part.intersect(o, d) {
                    if t < best_t {
                        best_t = t;
                        surface = Surface::Part(gi, pi, 2 * axis + usize::from(sign > 0.0));
                        let mut ln = v3(0.0, 0.0, 0.0);
                        match axis {
                            0 => ln.x = sign,
                            1 => ln.y = sign,
                            _ => ln.z = sign,
                        }
                        n = part.dir_to_world(ln);
                    }
                }
                false
            });
        }
        Hit {
            t: best_t,
            p: o + d * best_t,
            n,
            surface,
        }
    }

    /// Whether furniture blocks the segment from `p` to `q` (the room, being convex, never does).
    pub fn occluded(&self, p: V3, q: V3) -> bool {
        self.occluded_among(p, q, u32::MAX)
    }

    /// [`World::occluded`] testing only the groups in the bit mask `groups`.
    #[inline]
    pub fn occluded_among(&self, p: V3, q: V3, groups: u32) -> bool {
        let d = q - p;
        let inv = v3(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
        let mut bits = groups;
        while bits != 0 {
            let gi = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let Some(g) = self.groups.get(gi) else { break };
            if g.bounds.hit(p, inv, 0.0, 1.0) && g.visit(p, inv, 1.0, |_, b| b.blocks(p, d, 1.0)) {
                return true;
            }
        }
        false
    }

    /// Distance from `p` to the nearest furniture box (0 inside one; infinite without any).
    pub fn clearance(&self, p: V3) -> f64 {
        self.groups
            .iter()
            .filter(|g| g.bounds.distance(p) < 1.0)
            .flat_map(|g| g.parts.iter().map(|b| b.distance(p)))
            .fold(f64::INFINITY, f64::min)
            .min(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box(yaw: f64) -> Obb {
        Obb::new(
            v3(2.0, 2.0, 0.5),
            v3(0.5, 0.25, 0.5),
            libm::cos(yaw),
            libm::sin(yaw),
            0,
            V3::default(),
        )
    }

    #[test]
    fn room_and_box_hits_have_the_right_distance_and_normal() {
        let w = World {
            size: v3(4.0, 5.0, 3.0),
            groups: vec![Group::new(vec![unit_box(0.0)])],
        };
        // Towards +x from inside: the far wall at x = 4.
        let h = w.cast(v3(1.0, 4.0, 1.5), v3(2.0, 0.0, 0.0));
        assert_eq!(h.surface, Surface::Room(1));
        assert!((h.t - 1.5).abs() < 1e-12 && h.n == v3(-1.0, 0.0, 0.0));
        // Down onto the floor.
        let h = w.cast(v3(1.0, 4.0, 1.5), v3(0.0, 0.0, -1.0));
        assert_eq!(h.surface, Surface::Room(4));
        assert!((h.p.z).abs() < 1e-12 && h.n == v3(0.0, 0.0, 1.0));
        // Into the box face x = 1.5 from the -x side.
        let h = w.cast(v3(0.5, 2.0, 0.5), v3(1.0, 0.0, 0.0));
        assert_eq!(h.surface, Surface::Part(0, 0, 0));
        assert!((h.t - 1.0).abs() < 1e-12 && h.n == v3(-1.0, 0.0, 0.0));
        // The box occludes a segment through it but not one beside it.
        assert!(w.occluded(v3(0.5, 2.0, 0.5), v3(3.5, 2.0, 0.5)));
        assert!(!w.occluded(v3(0.5, 3.0, 0.5), v3(3.5, 3.0, 0.5)));
        assert!(!w.occluded(v3(0.5, 2.0, 0.5), v3(1.4, 2.0, 0.5)));
        assert_eq!(w.clearance(v3(2.0, 2.1, 0.2)), 0.0);
        assert!((w.clearance(v3(2.0, 2.0, 1.3)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn direction_bins_never_drop_a_group_a_ray_meets() {
        let mut rng = crate::rng::Rng::new(4);
        let groups: Vec<Group> = (0..12)
            .map(|_| {
                let c = v3(
                    rng.range(0.5, 5.5),
                    rng.range(0.5, 4.5),
                    rng.range(0.2, 2.0),
                );
                let h = v3(
                    rng.range(0.05, 0.6),
                    rng.range(0.05, 0.6),
                    rng.range(0.05, 0.6),
                );
                let yaw = rng.range(0.0, 6.0);
                Group::new(vec![Obb::new(
                    c,
                    h,
                    libm::cos(yaw),
                    libm::sin(yaw),
                    0,
                    V3::default(),
                )])
            })
            .collect();
        let w = World {
            size: v3(6.0, 5.0, 3.0),
            groups,
        };
        for k in 0..6 {
            let o = v3(
                rng.range(0.1, 5.9),
                rng.range(0.1, 4.9),
                rng.range(0.1, 2.9),
            );
            let bins = DirBins::new(o, &w.groups);
            let mut culled = 0;
            for _ in 0..4000 {
                let d = v3(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                );
                let mask = bins.candidates(d);
                culled += 12 - mask.count_ones();
                assert_eq!(w.cast(o, d), w.cast_among(o, d, mask), "origin {k}");
                let q = o + d * 2.0;
                assert_eq!(w.occluded(o, q), w.occluded_among(o, q, mask));
            }
            assert!(culled > 4000 * 6, "origin {k}: bins cull little ({culled})");
        }
    }

    #[test]
    fn rotated_box_is_hit_where_its_rotated_face_is() {
        // Rotated by 90 degrees the box is 0.5 wide in x: the face is at x = 1.75.
        let b = unit_box(core::f64::consts::FRAC_PI_2);
        let (t, _, _) = b.intersect(v3(0.0, 2.0, 0.5), v3(1.0, 0.0, 0.0)).unwrap();
        assert!((t - 1.75).abs() < 1e-12, "{t}");
        let bb = b.bounds();
        assert!((bb.min.x - 1.75).abs() < 1e-12 && (bb.max.y - 2.5).abs() < 1e-12);
        assert!((b.distance(v3(0.75, 2.0, 0.5)) - 1.0).abs() < 1e-12);
        assert!(b.intersect(v3(0.0, 2.6, 0.5), v3(1.0, 0.0, 0.0)).is_none());
    }
}
