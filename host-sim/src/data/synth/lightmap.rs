//! Shadow maps of the fixed lights in surface space ("light maps").
//!
//! The fixed lights and the geometry never move, so whether a surface point sees a fixed
//! light does not depend on the frame. Every face of the room and of every furniture box
//! gets a grid of points with a spacing near the footprint of a pixel at 2 m; one shadow ray
//! per grid point and fixed light decides its visibility, and a pixel reads the bilinear
//! interpolation of the four grid points around its surface point. Shadow edges come out
//! softened over one grid cell (the fixed lights act as small soft lights), and a frame
//! costs no shadow rays for them.

use super::geometry::{v3, DirBins, Surface, World, V3};
use super::lighting::PointLight;
use rayon::prelude::*;

/// Grid points of one face: `nu x nv`, spaced `du x dv` metres, starting at `offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FaceGrid {
    offset: usize,
    nu: usize,
    nv: usize,
    du: f64,
    dv: f64,
}

/// Where a surface point falls in the maps: the lower-left grid point, the row stride and
/// the bilinear weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texel {
    index: usize,
    stride: usize,
    fu: f64,
    fv: f64,
}

/// Per-light visibility grids over every face of a world.
#[derive(Clone, Debug, PartialEq)]
pub struct LightMaps {
    part_base: Vec<usize>,
    faces: Vec<FaceGrid>,
    /// One grid set per light: 255 lit, 0 shadowed.
    vis: Vec<Vec<u8>>,
}

/// Face `face` of the room: its normal and a point from face coordinates `(u, v)`.
fn room_face(size: V3, face: usize, u: f64, v: f64) -> (V3, V3) {
    let far = face % 2 == 1;
    let at = |a: usize| if far { size.get(a) } else { 0.0 };
    let s = if far { -1.0 } else { 1.0 };
    match face / 2 {
        0 => (v3(at(0), u, v), v3(s, 0.0, 0.0)),
        1 => (v3(u, at(1), v), v3(0.0, s, 0.0)),
        _ => (v3(u, v, at(2)), v3(0.0, 0.0, s)),
    }
}

/// Extent `(u, v)` of a face: room faces use world coordinates, box faces the box frame.
fn extent(h: V3, axis: usize) -> (f64, f64) {
    match axis {
        0 => (2.0 * h.y, 2.0 * h.z),
        1 => (2.0 * h.x, 2.0 * h.z),
        _ => (2.0 * h.x, 2.0 * h.y),
    }
}

impl LightMaps {
    /// Builds the maps of `lights` over `world` with grid spacing about `spacing` metres.
    pub fn build(world: &World, lights: &[PointLight], spacing: f64) -> LightMaps {
        let size = world.size;
        let mut part_base = Vec::with_capacity(world.groups.len());
        let mut n_parts = 0;
        for g in &world.groups {
            part_base.push(n_parts);
            n_parts += g.parts.len();
        }
        // Face list: the six room faces, then six per box.
        let mut extents: Vec<(f64, f64)> = (0..6)
            .map(|f| match f / 2 {
                0 => (size.y, size.z),
                1 => (size.x, size.z),
                _ => (size.x, size.y),
            })
            .collect();
        for g in &world.groups {
            for b in &g.parts {
                extents.extend((0..6).map(|f| extent(b.h, f / 2)));
            }
        }
        let mut faces = Vec::with_capacity(extents.len());
        let mut offset = 0;
        for (eu, ev) in extents {
            let nu = ((eu / spacing).ceil() as usize + 1).max(2);
            let nv = ((ev / spacing).ceil() as usize + 1).max(2);
            faces.push(FaceGrid {
                offset,
                nu,
                nv,
                du: eu / (nu - 1) as f64,
                dv: ev / (nv - 1) as f64,
            });
            offset += nu * nv;
        }
        let parts: Vec<_> = world.groups.iter().flat_map(|g| g.parts.iter()).collect();
        let bins: Vec<DirBins> = lights
            .iter()
            .map(|l| DirBins::new(l.pos, &world.groups))
            .collect();
        // Each face's points, all lights interleaved; faces in parallel, joined in order.
        let per_face: Vec<Vec<u8>> = faces
            .par_iter()
            .enumerate()
            .map(|(fi, g)| {
                let mut out = Vec::with_capacity(g.nu * g.nv * lights.len());
                for j in 0..g.nv {
                    for i in 0..g.nu {
                        let (u, v) = (i as f64 * g.du, j as f64 * g.dv);
                        let (p, n) = if fi < 6 {
                            room_face(size, fi, u, v)
                        } else {
                            let b = parts[(fi - 6) / 6];
                            let face = (fi - 6) % 6;
                            let mut l = match face / 2 {
                                0 => v3(0.0, u, v),
                                1 => v3(u, 0.0, v),
                                _ => v3(u, v, 0.0),
                            };
                            let mut ln = v3(0.0, 0.0, 0.0);
                            let s = if face % 2 == 1 { 1.0 } else { -1.0 };
                            match face / 2 {
                                0 => {
                                    l.x = b.h.x * (1.0 + s);
                                    ln.x = s;
                                }
                                1 => {
                                    l.y = b.h.y * (1.0 + s);
                                    ln.y = s;
                                }
                                _ => {
                                    l.z = b.h.z * (1.0 + s);
                                    ln.z = s;
                                }
                            }
                            (b.c + b.dir_to_world(l - b.h), b.dir_to_world(ln))
                        };
                        for (light, bins) in lights.iter().zip(&bins) {
                            let to = light.pos - p;
                            let lit = n.dot(to) > 0.0 && {
                                let groups = bins.candidates(-to);
                                groups == 0
                                    || !world.occluded_among(p + n * 1e-4, light.pos, groups)
                            };
                            out.push(if lit { 255 } else { 0 });
                        }
                    }
                }
                out
            })
            .collect();
        let mut vis = vec![Vec::with_capacity(offset); lights.len()];
        for face in &per_face {
            for point in face.chunks_exact(lights.len().max(1)) {
                for (v, &x) in vis.iter_mut().zip(point) {
                    v.push(x);
                }
            }
        }
        LightMaps {
            part_base,
            faces,
            vis,
        }
    }

    /// Where the hit point `p` on `surface` falls in the maps.
    #[inline]
    pub fn locate(&self, world: &World, surface: Surface, p: V3) -> Texel {
        let (fi, u, v) = match surface {
            Surface::Room(f) => {
                let (u, v) = match f / 2 {
                    0 => (p.y, p.z),
                    1 => (p.x, p.z),
                    _ => (p.x, p.y),
                };
                (f, u, v)
            }
            Surface::Part(g, i, f) => {
                let b = &world.groups[g].parts[i];
                let l = b.to_local(p) + b.h;
                let (u, v) = match f / 2 {
                    0 => (l.y, l.z),
                    1 => (l.x, l.z),
                    _ => (l.x, l.y),
                };
                (6 + 6 * (self.part_base[g] + i) + f, u, v)
            }
        };
        let g = &self.faces[fi];
        let su = (u / g.du).clamp(0.0, (g.nu - 1) as f64);
        let sv = (v / g.dv).clamp(0.0, (g.nv - 1) as f64);
        let iu = (su as usize).min(g.nu - 2);
        let iv = (sv as usize).min(g.nv - 2);
        Texel {
            index: g.offset + iv * g.nu + iu,
            stride: g.nu,
            fu: su - iu as f64,
            fv: sv - iv as f64,
        }
    }

    /// Visibility of light `light` at `t`, in [0, 1].
    #[inline]
    pub fn visibility(&self, light: usize, t: &Texel) -> f64 {
        let m = &self.vis[light];
        let a = m[t.index] as f64;
        let b = m[t.index + 1] as f64;
        let c = m[t.index + t.stride] as f64;
        let d = m[t.index + t.stride + 1] as f64;
        let top = a + (b - a) * t.fu;
        let bottom = c + (d - c) * t.fu;
        (top + (bottom - top) * t.fv) * (1.0 / 255.0)
    }
}

#[cfg(test)]
mod tests {
    use super::super::geometry::{Group, Obb};
    use super::*;

    #[test]
    fn maps_agree_with_shadow_rays_away_from_shadow_edges() {
        let world = World {
            size: v3(6.0, 5.0, 3.0),
            groups: vec![Group::new(vec![Obb::new(
                v3(3.0, 2.5, 0.5),
                v3(0.5, 0.4, 0.5),
                libm::cos(0.3),
                libm::sin(0.3),
                0,
                V3::default(),
            )])],
        };
        let light = PointLight {
            pos: v3(2.0, 2.0, 2.5),
            power: 1.0,
        };
        let maps = LightMaps::build(&world, &[light], 0.02);
        let mut rng = crate::rng::Rng::new(2);
        let (mut agree, mut total) = (0, 0);
        for _ in 0..3000 {
            // Random rays from a viewpoint; compare the map with a direct shadow ray.
            let o = v3(0.5, 0.5, 1.5);
            let d = v3(
                rng.range(0.2, 1.0),
                rng.range(0.2, 1.0),
                rng.range(-1.0, 0.3),
            );
            let hit = world.cast(o, d);
            let t = maps.locate(&world, hit.surface, hit.p);
            let vis = maps.visibility(0, &t);
            let to = light.pos - hit.p;
            let direct = hit.n.dot(to) > 0.0 && !world.occluded(hit.p + hit.n * 1e-4, light.pos);
            if vis == 0.0 || vis == 1.0 {
                total += 1;
                if (vis == 1.0) == direct {
                    agree += 1;
                }
            }
        }
        assert!(total > 2500, "{total}");
        assert!(agree as f64 > 0.995 * total as f64, "{agree} of {total}");
        // The box's shadow falls on the floor beyond it, away from the light.
        let p = v3(4.0, 3.0, 0.0);
        let t = maps.locate(&world, Surface::Room(4), p);
        assert_eq!(maps.visibility(0, &t), 0.0);
        let t = maps.locate(&world, Surface::Room(4), v3(1.0, 1.0, 0.0));
        assert_eq!(maps.visibility(0, &t), 1.0);
    }
}
