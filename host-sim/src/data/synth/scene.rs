//! Scene generation: the room, its materials and posters, the furniture, the camera path
//! and the lights, all drawn from one seed.

use super::geometry::{v3, Group, Hit, Obb, Surface, World, V3};
use super::lighting::LightRig;
use super::lightmap::LightMaps;
use super::path::CameraPath;
use super::texture::{random_colour, Material, Pattern, Poster};
use crate::data::camera::Camera;
use crate::data::trajectory::Stamped;
use crate::rng::Rng;
use crate::{Error, Pose, Result};
use core::f64::consts::{FRAC_PI_2, PI, TAU};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
use std::sync::OnceLock;

/// Frame rate of every sequence (frame `i` is at `t = i / FPS` seconds).
pub const FPS: f64 = 30.0;
/// Focal length per image width: `fx = fy = FOCAL_PER_WIDTH * W` (ICL-NUIM: 481.2 at 640).
pub const FOCAL_PER_WIDTH: f64 = 0.751875;
/// The closest any surface may come to the camera along its view (depth, metres), as
/// checked on a coarse ray grid over one loop of the path; 0.1 m above the 0.6 m goal so
/// the rays between the grid's samples keep to it as well.
pub const MIN_VIEW_DEPTH: f64 = 0.7;
/// The closest furniture may come to the camera centre (metres).
pub const MIN_CLEARANCE: f64 = 0.5;
/// Light-map grid spacing: the footprint of one pixel at this depth (metres), within
/// [`LIGHTMAP_SPACING_RANGE`].
pub const LIGHTMAP_DEPTH: f64 = 2.0;
/// Bounds of the light-map grid spacing (metres).
pub const LIGHTMAP_SPACING_RANGE: (f64, f64) = (0.002, 0.05);
/// Largest supported image side.
pub const MAX_SIDE: usize = 8192;

/// A generated scene: geometry, materials, camera path, lights and the camera model.
#[derive(Clone, Debug)]
pub struct Scene {
    seed: u64,
    pub(crate) world: World,
    /// Room faces `0..6` (see [`Surface::Room`]), then furniture materials.
    pub(crate) materials: Vec<Material>,
    pub(crate) path: CameraPath,
    pub(crate) lights: LightRig,
    /// Visibility maps of the fixed lights, built on first use.
    fixed_maps: OnceLock<LightMaps>,
    camera: Camera,
    width: usize,
    height: usize,
    pub(crate) depth_noise: bool,
}

impl Scene {
    /// Generates the scene of `seed` for images of `width x height` pixels (the geometry,
    /// path and lights depend on the seed only, not on the image size).
    ///
    /// # Errors
    /// [`Error::Usage`] when a side is 0 or larger than [`MAX_SIDE`].
    pub fn generate(seed: u64, width: usize, height: usize) -> Result<Scene> {
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(Error::Usage(format!(
                "image size {width}x{height}: each side must be 1..={MAX_SIDE} pixels"
            )));
        }
        let mut rng = Rng::new(seed);
        let room = v3(
            rng.range(6.0, 9.0),
            rng.range(5.0, 7.5),
            rng.range(2.6, 3.2),
        );
        let path = CameraPath::generate(&mut rng, room);
        let mut materials = room_materials(&mut rng, room);
        let groups = furnish(&mut rng, room, &path, &mut materials);
        let world = World { size: room, groups };
        let lights = LightRig::generate(&mut rng, room, |p| world.clearance(p));
        let f = FOCAL_PER_WIDTH * width as f64;
        let mut camera = Camera::pinhole(
            f,
            f,
            (width as f64 - 1.0) / 2.0,
            (height as f64 - 1.0) / 2.0,
        );
        camera.size = Some((width as u32, height as u32));
        Ok(Scene {
            seed,
            world,
            materials,
            path,
            lights,
            fixed_maps: OnceLock::new(),
            camera,
            width,
            height,
            depth_noise: false,
        })
    }

    /// The same scene with Kinect-like depth noise switched on or off (see the module docs).
    pub fn with_depth_noise(mut self, on: bool) -> Scene {
        self.depth_noise = on;
        self
    }

    /// The seed the scene was generated from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Image size `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The pinhole camera (with its image size and the TUM depth scale 5000).
    pub fn camera(&self) -> Camera {
        self.camera
    }

    /// Room extent in metres (`x`, `y`, height).
    pub fn room_size(&self) -> [f64; 3] {
        [self.world.size.x, self.world.size.y, self.world.size.z]
    }

    /// Seconds after which the camera path repeats.
    pub fn loop_seconds(&self) -> f64 {
        self.path.period
    }

    /// The `global` condition's factor on displayed intensity at frame `i` (0.3..1.6).
    pub fn global_factor(&self, i: usize) -> f64 {
        self.lights.global_factor(Scene::timestamp(i))
    }

    /// Timestamp of frame `i` (seconds).
    pub fn timestamp(i: usize) -> f64 {
        i as f64 / FPS
    }

    /// Camera centre and camera-to-world rotation at frame `i`, in the renderer's types.
    pub(crate) fn camera_frame(&self, i: usize) -> (V3, super::geometry::M3) {
        let t = Scene::timestamp(i);
        (self.path.position(t), self.path.rotation(t))
    }

    /// Camera-to-world pose of frame `i` (optical frame: x right, y down, z forward).
    pub fn pose(&self, i: usize) -> Pose {
        let (o, r) = self.camera_frame(i);
        let c = r.cols;
        let m = Matrix3::new(
            c[0].x, c[1].x, c[2].x, c[0].y, c[1].y, c[2].y, c[0].z, c[1].z, c[2].z,
        );
        Pose::from_parts(
            Translation3::new(o.x, o.y, o.z),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
        )
    }

    /// Ground truth of the first `frames` frames.
    pub fn ground_truth(&self, frames: usize) -> Vec<Stamped> {
        (0..frames)
            .map(|i| Stamped {
                t: Scene::timestamp(i),
                pose: self.pose(i),
            })
            .collect()
    }

    /// The fixed lights' visibility maps (built on the first call, in parallel).
    pub(crate) fn fixed_maps(&self) -> &LightMaps {
        self.fixed_maps.get_or_init(|| {
            let (lo, hi) = LIGHTMAP_SPACING_RANGE;
            let spacing = (LIGHTMAP_DEPTH / self.camera.fx).clamp(lo, hi);
            LightMaps::build(&self.world, self.lights.fixed(), spacing)
        })
    }

    /// Material and surface coordinates (metres) of a hit.
    #[inline]
    pub(crate) fn surface(&self, hit: &Hit) -> (&Material, f64, f64) {
        match hit.surface {
            Surface::Room(face) => {
                let p = hit.p;
                let (u, v) = match face {
                    0 | 1 => (p.y, p.z),
                    2 | 3 => (p.x, p.z),
                    _ => (p.x, p.y),
                };
                (&self.materials[face], u, v)
            }
            Surface::Part(g, i, face) => {
                let b = &self.world.groups[g].parts[i];
                let l = b.to_local(hit.p) + b.h + b.tex_offset;
                let (u, v) = match face / 2 {
                    0 => (l.y, l.z),
                    1 => (l.x, l.z),
                    _ => (l.x, l.y),
                };
                (&self.materials[b.material], u, v)
            }
        }
    }
}

fn pick<T: Copy>(rng: &mut Rng, items: &[(f64, T)]) -> T {
    let total: f64 = items.iter().map(|i| i.0).sum();
    let mut x = rng.unit() * total;
    for &(w, it) in items {
        if x < w {
            return it;
        }
        x -= w;
    }
    items[items.len() - 1].1
}

fn random_dir(rng: &mut Rng) -> (f64, f64) {
    let a = match rng.below(4) {
        0 => 0.0,
        1 => FRAC_PI_2,
        2 => 0.25 * PI,
        _ => rng.range(0.0, PI),
    };
    (libm::cos(a), libm::sin(a))
}

#[derive(Clone, Copy)]
enum Kind {
    Blotches,
    Stripes,
    Bricks,
    SquareTiles,
    Checker,
    Marble,
    Planks,
    CeilingPanels,
}

fn material(rng: &mut Rng, kind: Kind) -> Material {
    let pattern = match kind {
        Kind::Blotches => Pattern::Blotches {
            scale: rng.range(0.25, 0.8),
        },
        Kind::Stripes => Pattern::Stripes {
            period: rng.range(0.06, 0.4),
            duty: rng.range(0.3, 0.7),
            dir: random_dir(rng),
        },
        Kind::Bricks => Pattern::Tiles {
            w: rng.range(0.2, 0.3),
            h: rng.range(0.065, 0.1),
            mortar: rng.range(0.008, 0.015),
            brick: true,
            mortar_rgb: random_colour(rng, 0.3, 0.9),
        },
        Kind::SquareTiles => {
            let s = rng.range(0.15, 0.6);
            Pattern::Tiles {
                w: s,
                h: s * rng.range(0.8, 1.25),
                mortar: rng.range(0.005, 0.015),
                brick: rng.chance(0.3),
                mortar_rgb: random_colour(rng, 0.1, 0.9),
            }
        }
        Kind::Checker => Pattern::Checker {
            cell: rng.range(0.12, 0.45),
            dir: random_dir(rng),
        },
        Kind::Marble => Pattern::Marble {
            period: rng.range(0.08, 0.3),
            dir: random_dir(rng),
            warp: rng.range(2.0, 5.0),
        },
        Kind::Planks => Pattern::Planks {
            w: rng.range(0.8, 2.0),
            h: rng.range(0.1, 0.22),
            gap: rng.range(0.004, 0.008),
            grain: rng.range(0.008, 0.02),
        },
        Kind::CeilingPanels => {
            let s = rng.range(0.5, 0.62);
            Pattern::Tiles {
                w: s,
                h: s,
                mortar: rng.range(0.015, 0.03),
                brick: false,
                mortar_rgb: random_colour(rng, 0.05, 0.5),
            }
        }
    };
    Material::random(rng, pattern)
}

/// Materials of the six room faces, with posters on the walls.
fn room_materials(rng: &mut Rng, room: V3) -> Vec<Material> {
    let wall_kinds = [
        (0.25, Kind::Blotches),
        (0.2, Kind::Stripes),
        (0.2, Kind::Bricks),
        (0.15, Kind::Marble),
        (0.1, Kind::Checker),
        (0.1, Kind::SquareTiles),
    ];
    let mut out = Vec::with_capacity(6);
    for face in 0..4 {
        let kind = pick(rng, &wall_kinds);
        let mut m = material(rng, kind);
        let length = if face < 2 { room.y } else { room.x };
        let want = 1 + rng.below(3);
        for _ in 0..12 {
            if m.posters.len() >= want {
                break;
            }
            let (w, h) = (rng.range(0.4, 1.2), rng.range(0.4, 1.0));
            let lo = (
                rng.range(0.2, (length - w - 0.2).max(0.21)),
                rng.range(1.0, 2.1) - 0.5 * h,
            );
            let clash = m.posters.iter().any(|p| {
                lo.0 < p.hi.0 + 0.1 && p.lo.0 < lo.0 + w + 0.1 && lo.1 < p.hi.1 && p.lo.1 < lo.1 + h
            });
            if !clash && lo.0 + w < length - 0.1 {
                m.posters.push(Poster::random(rng, lo, w, h));
            }
        }
        out.push(m);
    }
    let floor = pick(
        rng,
        &[
            (0.45, Kind::Planks),
            (0.3, Kind::SquareTiles),
            (0.25, Kind::Checker),
        ],
    );
    out.push(material(rng, floor));
    let ceiling = pick(rng, &[(0.6, Kind::CeilingPanels), (0.4, Kind::Blotches)]);
    out.push(material(rng, ceiling));
    out
}

/// Furniture materials.
const FURNITURE_KINDS: [(f64, Kind); 6] = [
    (0.3, Kind::Planks),
    (0.2, Kind::Blotches),
    (0.15, Kind::Stripes),
    (0.1, Kind::Checker),
    (0.1, Kind::Marble),
    (0.15, Kind::SquareTiles),
];

/// Camera centres and view rays (depth-1 directions) sampled over one loop of the path.
struct ViewSamples {
    views: Vec<(V3, Vec<V3>)>,
}

impl ViewSamples {
    fn new(path: &CameraPath) -> ViewSamples {
        let n = 300;
        // A square grid out to tan(33.6 deg) both ways: covers the 4:3 field of view and more
        // vertically, so the check holds for any aspect ratio up to 1:1.
        let k = 0.5 / FOCAL_PER_WIDTH;
        let g = 9;
        let views = (0..n)
            .map(|i| {
                let t = path.period * i as f64 / n as f64;
                let r = path.rotation(t);
                let dirs = (0..g * g)
                    .map(|j| {
                        let a = -k + 2.0 * k * (j % g) as f64 / (g - 1) as f64;
                        let b = -k + 2.0 * k * (j / g) as f64 / (g - 1) as f64;
                        r.apply(v3(a, b, 1.0))
                    })
                    .collect();
                (path.position(t), dirs)
            })
            .collect();
        ViewSamples { views }
    }

    /// Whether the camera keeps its clearance from `g` and sees it no closer than
    /// [`MIN_VIEW_DEPTH`].
    fn accepts(&self, g: &Group) -> bool {
        for (o, dirs) in &self.views {
            // A hit at depth < MIN_VIEW_DEPTH lies within MIN_VIEW_DEPTH / cos(45 deg) of o.
            if g.bounds.distance(*o) > 1.5 * MIN_VIEW_DEPTH {
                continue;
            }
            for b in &g.parts {
                if b.distance(*o) < MIN_CLEARANCE {
                    return false;
                }
                for d in dirs {
                    if let Some((t, _, _)) = b.intersect(*o, *d) {
                        if t < MIN_VIEW_DEPTH {
                            return false;
                        }
                    }
                }
            }
        }
        true
    }
}

/// A furniture part in the piece's frame: centre, half extents, extra yaw, material slot.
struct Part {
    c: V3,
    h: V3,
    yaw: f64,
    slot: usize,
}

fn part(c: V3, h: V3, slot: usize) -> Part {
    Part {
        c,
        h,
        yaw: 0.0,
        slot,
    }
}

/// Small boxes standing on a surface at height `z` within `x` in [-hx, hx], `y` in [-hy, hy].
fn objects_on(rng: &mut Rng, parts: &mut Vec<Part>, z: f64, hx: f64, hy: f64, n: usize) {
    for _ in 0..n {
        let h = v3(
            rng.range(0.04, 0.15).min(hx),
            rng.range(0.04, 0.15).min(hy),
            rng.range(0.04, 0.18),
        );
        let c = v3(
            rng.range(-hx + h.x, hx - h.x),
            rng.range(-hy + h.y, hy - h.y),
            z + h.z,
        );
        parts.push(Part {
            c,
            h,
            yaw: rng.range(-0.6, 0.6),
            slot: 1 + rng.below(2),
        });
    }
}

/// Parts of a random piece, in a frame with the origin on the floor (or at the wall foot)
/// below the piece's centre, local `y` pointing into the room; and whether it stands
/// against a wall.
fn random_piece(rng: &mut Rng, room: V3) -> (Vec<Part>, bool) {
    let mut parts = Vec::new();
    let max_top = room.z - 0.95;
    match rng.below(10) {
        0..=2 => {
            // Cabinet, maybe with a top slab and drawer-like fronts (via its material).
            let h = v3(
                rng.range(0.3, 0.8),
                rng.range(0.18, 0.3),
                rng.range(0.25, 0.6),
            );
            parts.push(part(v3(0.0, 0.0, h.z), h, 0));
            if rng.chance(0.5) {
                let t = v3(h.x + 0.02, h.y + 0.02, 0.02);
                parts.push(part(v3(0.0, 0.0, 2.0 * h.z + t.z), t, 1));
            }
            let top = parts.iter().map(|p| p.c.z + p.h.z).fold(0.0, f64::max);
            let n = rng.below(3);
            objects_on(rng, &mut parts, top, h.x, h.y, n);
            (parts, true)
        }
        3 | 4 => {
            // Open shelf: back, sides, boards, and books.
            let hx = rng.range(0.3, 0.6);
            let hy = rng.range(0.15, 0.22);
            let height = rng.range(1.3, 2.1).min(max_top);
            let th = 0.02;
            parts.push(part(
                v3(0.0, -hy + th, 0.5 * height),
                v3(hx, th, 0.5 * height),
                0,
            ));
            for s in [-1.0, 1.0] {
                parts.push(part(
                    v3(s * (hx - th), 0.0, 0.5 * height),
                    v3(th, hy, 0.5 * height),
                    0,
                ));
            }
            let boards = 3 + rng.below(3);
            for b in 0..boards {
                let z = 0.05 + (height - 0.1) * b as f64 / (boards - 1) as f64;
                parts.push(part(v3(0.0, 0.0, z), v3(hx - 2.0 * th, hy - th, 0.018), 1));
                if b + 1 < boards {
                    let gap = (height - 0.1) / (boards - 1) as f64 - 0.06;
                    let mut x = -hx + 2.0 * th + 0.02;
                    while x < hx - 0.2 && rng.chance(0.85) {
                        let w = rng.range(0.01, 0.04);
                        let bh = rng.range(0.4, 0.9) * 0.5 * gap;
                        parts.push(part(
                            v3(x + w, rng.range(-0.03, 0.0), z + 0.018 + bh),
                            v3(w, hy - th - 0.03, bh),
                            1 + rng.below(2),
                        ));
                        x += 2.0 * w + rng.range(0.0, 0.05);
                    }
                }
            }
            (parts, true)
        }
        5 | 6 => {
            // Table with legs and things on it.
            let top = v3(rng.range(0.4, 0.8), rng.range(0.3, 0.5), 0.025);
            let height = rng.range(0.7, 0.78);
            parts.push(part(v3(0.0, 0.0, height - top.z), top, 0));
            let leg = rng.range(0.025, 0.04);
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                parts.push(part(
                    v3(
                        sx * (top.x - leg - 0.03),
                        sy * (top.y - leg - 0.03),
                        0.5 * (height - 2.0 * top.z),
                    ),
                    v3(leg, leg, 0.5 * (height - 2.0 * top.z)),
                    1,
                ));
            }
            let n = rng.below(4);
            objects_on(rng, &mut parts, height, top.x - 0.05, top.y - 0.05, n);
            (parts, rng.chance(0.3))
        }
        7 | 8 => {
            // A stack of crates.
            let n = 1 + rng.below(3);
            let mut z = 0.0;
            let mut s = rng.range(0.18, 0.32);
            for _ in 0..n {
                let h = v3(s, s * rng.range(0.8, 1.2), s * rng.range(0.7, 1.0));
                parts.push(Part {
                    c: v3(rng.range(-0.03, 0.03), rng.range(-0.03, 0.03), z + h.z),
                    h,
                    yaw: rng.range(-0.3, 0.3),
                    slot: rng.below(3),
                });
                z += 2.0 * h.z;
                s *= rng.range(0.6, 0.9);
            }
            (parts, rng.chance(0.4))
        }
        _ => {
            // A board on the wall with things on it.
            let h = v3(rng.range(0.3, 0.7), rng.range(0.1, 0.15), 0.02);
            let z = rng.range(0.9, 1.7).min(max_top - 0.45);
            parts.push(part(v3(0.0, 0.0, z), h, 0));
            let n = 1 + rng.below(3);
            objects_on(rng, &mut parts, z + h.z, h.x, h.y, n);
            (parts, true)
        }
    }
}

/// Places furniture: random pieces, kept when they fit in the room, do not overlap earlier
/// pieces and keep the camera's clearance and minimum view depth over the whole path.
fn furnish(
    rng: &mut Rng,
    room: V3,
    path: &CameraPath,
    materials: &mut Vec<Material>,
) -> Vec<Group> {
    let views = ViewSamples::new(path);
    // At most 14 groups (direction bins hold up to 32).
    let target = 8 + rng.below(7);
    let mut groups: Vec<Group> = Vec::new();
    for _ in 0..300 {
        if groups.len() >= target {
            break;
        }
        let (parts, at_wall) = random_piece(rng, room);
        // Half extents of the piece's footprint along its local x and y (parts may be yawed).
        let reach = |p: &Part, along_x: bool| {
            let (c, s) = (libm::cos(p.yaw).abs(), libm::sin(p.yaw).abs());
            if along_x {
                p.c.x.abs() + c * p.h.x + s * p.h.y
            } else {
                p.c.y.abs() + s * p.h.x + c * p.h.y
            }
        };
        let extent = parts.iter().map(|p| reach(p, true)).fold(0.0, f64::max);
        let depth = parts.iter().map(|p| reach(p, false)).fold(0.0, f64::max);
        let (origin, yaw) = if at_wall {
            // Walls: 0 x = 0 (behind the camera), 1 x = Lx (faced), 2 y = 0, 3 y = Ly.
            let wall = pick(rng, &[(0.1, 0usize), (0.35, 1), (0.275, 2), (0.275, 3)]);
            let jitter = if rng.chance(0.3) {
                rng.range(-0.06, 0.06)
            } else {
                0.0
            };
            let along_len = if wall < 2 { room.y } else { room.x };
            if along_len < 2.0 * extent + 0.3 {
                continue;
            }
            let s = rng.range(extent + 0.15, along_len - extent - 0.15);
            let off = depth + 0.01 + extent * jitter.abs();
            let (o, yaw) = match wall {
                0 => (v3(off, s, 0.0), -FRAC_PI_2),
                1 => (v3(room.x - off, s, 0.0), FRAC_PI_2),
                2 => (v3(s, off, 0.0), 0.0),
                _ => (v3(s, room.y - off, 0.0), PI),
            };
            (o, yaw + jitter)
        } else {
            let o = v3(
                rng.range(0.5, room.x - 0.5),
                rng.range(0.5, room.y - 0.5),
                0.0,
            );
            let yaw = if rng.chance(0.5) {
                rng.range(0.0, TAU)
            } else {
                FRAC_PI_2 * rng.below(4) as f64
            };
            (o, yaw)
        };
        let (c, s) = (libm::cos(yaw), libm::sin(yaw));
        let base = materials.len();
        let obbs: Vec<Obb> = parts
            .iter()
            .map(|p| {
                let wc = origin + v3(c * p.c.x - s * p.c.y, s * p.c.x + c * p.c.y, p.c.z);
                let y = yaw + p.yaw;
                Obb::new(
                    wc,
                    p.h,
                    libm::cos(y),
                    libm::sin(y),
                    base + p.slot,
                    V3::default(),
                )
            })
            .collect();
        let g = Group::new(obbs);
        let b = g.bounds;
        let inside = b.min.x >= 0.0
            && b.min.y >= 0.0
            && b.min.z >= -1e-9
            && b.max.x <= room.x
            && b.max.y <= room.y
            && b.max.z <= room.z - 0.9;
        let overlaps = groups.iter().any(|o| {
            o.bounds.overlaps_xy(&b, 0.05) && o.bounds.min.z < b.max.z && b.min.z < o.bounds.max.z
        });
        if !inside || overlaps || !views.accepts(&g) {
            continue;
        }
        let mut g = g;
        for p in g.parts.iter_mut() {
            p.tex_offset = v3(
                rng.range(0.0, 50.0),
                rng.range(0.0, 50.0),
                rng.range(0.0, 50.0),
            );
        }
        for _ in 0..3 {
            let kind = pick(rng, &FURNITURE_KINDS);
            materials.push(material(rng, kind));
        }
        groups.push(g);
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_furnished_and_keep_the_view_depth() {
        for seed in [1u64, 2, 3] {
            let s = Scene::generate(seed, 64, 48).unwrap();
            assert!(
                s.world.groups.len() >= 5,
                "seed {seed}: {} groups",
                s.world.groups.len()
            );
            let views = ViewSamples::new(&s.path);
            // Room and furniture together, on the sample grid: nothing closer than the limit.
            for (o, dirs) in &views.views {
                for d in dirs {
                    let h = s.world.cast(*o, *d);
                    assert!(h.t >= MIN_VIEW_DEPTH, "seed {seed}: depth {}", h.t);
                }
            }
            for g in &s.world.groups {
                assert!(g.parts.iter().all(|b| b.material < s.materials.len()));
            }
        }
        assert!(Scene::generate(1, 0, 5).is_err());
    }
}
