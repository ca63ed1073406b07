//! Deterministic helpers for tests and benchmarks: a small RNG and an analytic renderer of
//! a textured box room (exact depth, band-limited texture), so tracking can be checked
//! against known motion without any dataset.

use crate::camera::PinholeCamera;
use crate::lie::Se3;
use crate::math::Vec3;

/// SplitMix64: a tiny, well-mixed, seedable generator.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-7);
        let u2 = self.uniform();
        libm::sqrtf(-2.0 * libm::logf(u1)) * libm::cosf(2.0 * core::f32::consts::PI * u2)
    }
}

/// A smooth path through the test room: frame `i` at 30 Hz, about 1 m forward in 90
/// frames while swaying and turning (camera to world).
pub fn room_path(i: usize) -> Se3 {
    let s = i as f32 / 30.0;
    Se3::new(
        crate::lie::So3::exp(Vec3::new(
            0.1 * libm::sinf(s),
            0.3 + 0.4 * libm::sinf(0.7 * s),
            0.05 * libm::cosf(s),
        )),
        Vec3::new(
            0.5 * libm::sinf(0.8 * s),
            0.2 * libm::sinf(1.3 * s),
            -1.0 + 0.3 * s,
        ),
    )
}

/// Half-extents of the test room (metres), centred at the origin.
pub const ROOM: [f32; 3] = [2.0, 1.5, 3.0];

/// Spatial frequency scale of the solid texture.
const TEXTURE_SCALE: f32 = 1.0;

fn texture(h: [f32; 3]) -> f32 {
    // A solid (3-D) texture, so intensity is continuous across the room's corners, and
    // band-limited (spatial frequencies at most ~11 rad/m) so that bilinear interpolation
    // is nearly exact at the test resolution and tracking can be checked to 1e-4 m.
    let s = libm::sinf;
    let [x, y, z] = h.map(|v| v * TEXTURE_SCALE);
    0.5 + 0.2 * s(3.1 * x + 2.2 * y + 1.3) * s(2.3 * z - 2.9 * y + 0.7)
        + 0.15 * s(5.3 * x + 4.1 * z - 3.3 * y)
        + 0.1 * s(-8.0 * z + 7.0 * x + 5.1 * y + 2.0)
        + 0.05 * s(11.0 * y + 2.0 * s(3.0 * x + 2.0 * z))
}

/// Casts the ray through pixel coordinates `(u, v)`: returns the depth along the optical
/// axis and the texture value at the hit.
fn cast(cam: &PinholeCamera, camera_to_world: &Se3, u: f32, v: f32) -> (f32, f32) {
    let o = camera_to_world.translation;
    let d = camera_to_world.rotation * Vec3::new((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0);
    let mut best_t = f32::INFINITY;
    for (&half, (&oa, &da)) in ROOM
        .iter()
        .zip(o.to_array().iter().zip(d.to_array().iter()))
    {
        if da.abs() < 1e-9 {
            continue;
        }
        for sgn in [1.0f32, -1.0] {
            let t = (sgn * half - oa) / da;
            if t > 0.0 && t < best_t {
                best_t = t;
            }
        }
    }
    // The ray's optical-axis component is 1, so the ray parameter is the depth.
    (best_t, texture((o + d * best_t).to_array()))
}

/// Samples per pixel side for anti-aliasing (the pixel is the box-filtered average, like a
/// real sensor, so frames agree with each other up to interpolation error).
const SUPERSAMPLE: usize = 4;

/// Quantizes `[0, 1]` intensities to 8 bits, rounding to nearest.
pub fn to_u8(gray: &[f32]) -> impl Iterator<Item = u8> + '_ {
    gray.iter()
        .map(|&g| (g.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
}

/// Renders the room seen from `camera_to_world` into `gray` (intensity in `[0, 1]`) and
/// `depth` (metres along the optical axis, at the pixel centre), each `width * height`.
///
/// # Panics
/// When `gray` or `depth` holds fewer than `width * height` samples (a test helper: the
/// caller sizes both).
pub fn render_room(
    cam: &PinholeCamera,
    camera_to_world: &Se3,
    width: usize,
    height: usize,
    gray: &mut [f32],
    depth: &mut [f32],
) {
    let n = SUPERSAMPLE as f32;
    for y in 0..height {
        for x in 0..width {
            let mut sum = 0.0;
            for sy in 0..SUPERSAMPLE {
                for sx in 0..SUPERSAMPLE {
                    let u = x as f32 - 0.5 + (sx as f32 + 0.5) / n;
                    let v = y as f32 - 0.5 + (sy as f32 + 0.5) / n;
                    sum += cast(cam, camera_to_world, u, v).1;
                }
            }
            let i = y * width + x;
            gray[i] = (sum / (n * n)).clamp(0.0, 1.0);
            depth[i] = cast(cam, camera_to_world, x as f32, y as f32).0;
        }
    }
}
