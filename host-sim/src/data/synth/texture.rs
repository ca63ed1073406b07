//! Procedural, band-limited surface textures.
//!
//! Every texture is a function of 2-D surface coordinates in metres and of the pixel
//! footprint `fp` (the width in metres one pixel covers at that point). Detail finer than
//! about two pixels is faded out (noise octaves) or edge-smoothed over one footprint
//! (stripes, checks, tiles, poster shapes), so a surface point looks the same from nearby
//! poses and the images do not alias as the camera moves.

use super::hash::{lattice, lattice_finish, LATTICE_KX, LATTICE_KY};
use crate::rng::Rng;

/// Linear RGB albedo.
pub type Rgb = [f64; 3];

#[inline]
fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[inline]
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

#[inline]
fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        lerp(a[0], b[0], t),
        lerp(a[1], b[1], t),
        lerp(a[2], b[2], t),
    ]
}

/// How much of a feature of size `size` survives at footprint `fp`: 1 above 2.2 pixels,
/// 0 below one pixel. (A value-noise octave of lattice spacing `s` carries its energy at
/// wavelengths of about `2 s` and more, so at `s` = 1 pixel it would reach Nyquist.)
#[inline]
fn keep(size: f64, fp: f64) -> f64 {
    smoothstep(1.0, 2.2, size / fp)
}

/// Coverage of the region `sd > 0` (signed distance in metres) by a pixel of width `fp`.
#[inline]
fn coverage(sd: f64, fp: f64) -> f64 {
    (0.5 + sd / fp).clamp(0.0, 1.0)
}

/// `floor` by truncation (exact, and without a library call on baseline x86-64).
#[inline]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

#[inline]
fn frac(x: f64) -> f64 {
    x - floor(x)
}

/// Value noise in [-1, 1] with quintic interpolation, lattice spacing 1.
#[inline]
fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (floor(x), floor(y));
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let sx = tx * tx * tx * (tx * (tx * 6.0 - 15.0) + 10.0);
    let sy = ty * ty * ty * (ty * (ty * 6.0 - 15.0) + 10.0);
    // The four corners share their row and column terms (see `lattice`).
    let hx0 = (ix as u64).wrapping_mul(LATTICE_KX);
    let hx1 = hx0.wrapping_add(LATTICE_KX);
    let hy0 = (iy as u64).wrapping_mul(LATTICE_KY) ^ seed;
    let hy1 = (iy as u64).wrapping_add(1).wrapping_mul(LATTICE_KY) ^ seed;
    let a = lattice_finish(hx0.wrapping_add(hy0));
    let b = lattice_finish(hx1.wrapping_add(hy0));
    let c = lattice_finish(hx0.wrapping_add(hy1));
    let d = lattice_finish(hx1.wrapping_add(hy1));
    lerp(lerp(a, b, sx), lerp(c, d, sx), sy)
}

/// Fractal value noise: octaves of lattice spacing `base`, `base / 2`, ... (each rotated by
/// the 3-4-5 triangle angle), amplitude `gain^i`, octaves finer than the footprint faded.
/// Centred, with a standard deviation near 0.5 when no octave is faded (less as octaves
/// fade out: detail below the pixel footprint averages away).
pub fn fbm(u: f64, v: f64, fp: f64, base: f64, octaves: u32, gain: f64, seed: u64) -> f64 {
    let (mut x, mut y) = (u / base, v / base);
    let (mut spacing, mut amp) = (base, 1.0);
    let (mut sum, mut norm) = (0.0, 0.0);
    for i in 0..octaves {
        norm += amp * amp;
        let w = keep(spacing, fp);
        if w > 0.0 {
            sum += w * amp * value_noise(x, y, seed.wrapping_add(i as u64));
        }
        // Rotate by atan(4/3), double the frequency and shift, for the next octave.
        let (nx, ny) = (0.6 * x - 0.8 * y, 0.8 * x + 0.6 * y);
        x = 2.0 * nx + 17.31;
        y = 2.0 * ny - 5.79;
        spacing *= 0.5;
        amp *= gain;
    }
    1.05 * sum / norm.sqrt()
}

/// The large-scale layout of a material (what mixes its two colours).
#[derive(Clone, Debug, PartialEq)]
pub enum Pattern {
    /// Blotches of a second noise field of the given scale.
    Blotches {
        /// Lattice spacing of the coarsest octave (m).
        scale: f64,
    },
    /// Parallel stripes.
    Stripes {
        /// Period (m).
        period: f64,
        /// Fraction of the period covered by colour 1.
        duty: f64,
        /// Direction (cos, sin) across the stripes.
        dir: (f64, f64),
    },
    /// A checkerboard.
    Checker {
        /// Cell size (m).
        cell: f64,
        /// Rotation (cos, sin).
        dir: (f64, f64),
    },
    /// Tiles or bricks with mortar lines and a colour per tile.
    Tiles {
        /// Tile width (m).
        w: f64,
        /// Tile height (m).
        h: f64,
        /// Mortar width (m).
        mortar: f64,
        /// Shift every other row by half a tile (bricks).
        brick: bool,
        /// Mortar colour.
        mortar_rgb: Rgb,
    },
    /// Wooden planks: long tiles with grain lines.
    Planks {
        /// Plank length (m).
        w: f64,
        /// Plank width (m).
        h: f64,
        /// Gap width (m).
        gap: f64,
        /// Grain period (m).
        grain: f64,
    },
    /// Veined stone: warped sinusoidal bands.
    Marble {
        /// Band period (m).
        period: f64,
        /// Direction (cos, sin) across the bands.
        dir: (f64, f64),
        /// Warp strength (radians of phase).
        warp: f64,
    },
}

/// A picture element on a poster.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A disc.
    Disc {
        /// Centre (poster coordinates, m).
        c: (f64, f64),
        /// Radius.
        r: f64,
    },
    /// An axis-aligned rectangle.
    Rect {
        /// Centre.
        c: (f64, f64),
        /// Half sizes.
        h: (f64, f64),
    },
    /// An annulus.
    Ring {
        /// Centre.
        c: (f64, f64),
        /// Mid radius.
        r: f64,
        /// Width.
        w: f64,
    },
    /// A block of "text": rows of dashes in a rectangle.
    Text {
        /// Centre.
        c: (f64, f64),
        /// Half sizes.
        h: (f64, f64),
        /// Line pitch (m).
        line: f64,
        /// Word pitch (m).
        word: f64,
    },
}

impl Shape {
    /// Signed distance (positive inside) of poster point `(x, y)` and the footprint.
    fn sd(&self, x: f64, y: f64, fp: f64) -> f64 {
        let rect =
            |c: (f64, f64), h: (f64, f64)| (h.0 - (x - c.0).abs()).min(h.1 - (y - c.1).abs());
        match *self {
            Shape::Disc { c, r } => r - ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt(),
            Shape::Rect { c, h } => rect(c, h),
            Shape::Ring { c, r, w } => {
                0.5 * w - (((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt() - r).abs()
            }
            Shape::Text { c, h, line, word } => {
                let outer = rect(c, h);
                // Dashes of 45 % of the line pitch, 80 % of the word pitch; thinner than the
                // footprint they fade to a flat grey block (their mean).
                let ly = 0.225 * line - (frac((y - c.1) / line) - 0.5).abs() * line;
                let lx = 0.4 * word - (frac((x - c.0) / word) - 0.5).abs() * word;
                let inner = ly.min(lx);
                let k = keep(0.45 * line, fp);
                outer.min(lerp(-0.2 * fp, inner, k))
            }
        }
    }
}

/// A poster on a wall: a framed rectangle of shapes.
#[derive(Clone, Debug, PartialEq)]
pub struct Poster {
    /// Lower-left corner in wall coordinates (m).
    pub lo: (f64, f64),
    /// Upper-right corner.
    pub hi: (f64, f64),
    /// Frame width (m).
    pub frame: f64,
    /// Frame colour.
    pub frame_rgb: Rgb,
    /// Background colour.
    pub bg: Rgb,
    /// Shapes painted in order, each with its colour.
    pub shapes: Vec<(Shape, Rgb)>,
}

impl Poster {
    /// A random poster of size `w x h` with lower-left corner `lo`.
    pub fn random(rng: &mut Rng, lo: (f64, f64), w: f64, h: f64) -> Poster {
        let bg = random_colour(rng, 0.15, 0.85);
        let n = 4 + rng.below(8);
        let mut shapes = Vec::with_capacity(n);
        for _ in 0..n {
            let c = (rng.range(0.0, w), rng.range(0.0, h));
            let s = w.min(h);
            let shape = match rng.below(4) {
                0 => Shape::Disc {
                    c,
                    r: rng.range(0.05, 0.3) * s,
                },
                1 => Shape::Rect {
                    c,
                    h: (rng.range(0.05, 0.35) * w, rng.range(0.05, 0.35) * h),
                },
                2 => Shape::Ring {
                    c,
                    r: rng.range(0.08, 0.3) * s,
                    w: rng.range(0.015, 0.06) * s,
                },
                _ => Shape::Text {
                    c,
                    h: (rng.range(0.15, 0.4) * w, rng.range(0.05, 0.2) * h),
                    line: rng.range(0.015, 0.04),
                    word: rng.range(0.03, 0.1),
                },
            };
            shapes.push((shape, random_colour(rng, 0.05, 0.9)));
        }
        Poster {
            lo,
            hi: (lo.0 + w, lo.1 + h),
            frame: rng.range(0.015, 0.05),
            frame_rgb: random_colour(rng, 0.02, 0.7),
            bg,
            shapes,
        }
    }

    /// `(coverage, colour)` of the poster at wall point `(u, v)`; coverage 0 outside.
    fn sample(&self, u: f64, v: f64, fp: f64) -> (f64, Rgb) {
        let edge = (u - self.lo.0)
            .min(self.hi.0 - u)
            .min(v - self.lo.1)
            .min(self.hi.1 - v);
        let cov = coverage(edge, fp);
        if cov <= 0.0 {
            return (0.0, self.bg);
        }
        let (x, y) = (u - self.lo.0, v - self.lo.1);
        let mut col = self.bg;
        for (shape, rgb) in &self.shapes {
            let c = coverage(shape.sd(x, y, fp), fp);
            if c > 0.0 {
                col = mix(col, *rgb, c);
            }
        }
        let frame = 1.0 - coverage(edge - self.frame, fp);
        (cov, mix(col, self.frame_rgb, frame))
    }
}

/// A random colour: random hue and saturation, value in `[lo, hi]`, as linear RGB.
pub fn random_colour(rng: &mut Rng, lo: f64, hi: f64) -> Rgb {
    let h = rng.unit() * 6.0;
    let s = rng.range(0.15, 0.8);
    let v = rng.range(lo, hi);
    let i = floor(h);
    let f = h - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let c = match i as u32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    };
    // Display-referred picks, squared into linear light (the renderer's display gamma is 2).
    [c[0] * c[0], c[1] * c[1], c[2] * c[2]]
}

/// A surface material: two colours mixed by a pattern, modulated by fine noise, plus posters.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Colour where the pattern is 0.
    pub c0: Rgb,
    /// Colour where the pattern is 1.
    pub c1: Rgb,
    /// The pattern.
    pub pattern: Pattern,
    /// Strength of the multi-scale brightness noise: albedo is multiplied by
    /// `exp(noise_amp * fbm)`.
    pub noise_amp: f64,
    /// Lattice spacing of the coarsest brightness-noise octave (m).
    pub noise_scale: f64,
    /// Seed of the material's noise fields.
    pub seed: u64,
    /// Posters (walls only).
    pub posters: Vec<Poster>,
}

/// Number of brightness-noise octaves: from `noise_scale` down by 2^-10 (about 1 mm).
const OCTAVES: u32 = 10;
/// Amplitude ratio of successive brightness-noise octaves (high: strong fine detail).
const NOISE_GAIN: f64 = 0.85;

impl Material {
    /// A random material of the given pattern kind.
    pub fn random(rng: &mut Rng, pattern: Pattern) -> Material {
        let c0 = random_colour(rng, 0.25, 0.95);
        let mut c1 = random_colour(rng, 0.15, 0.9);
        // Keep the two colours apart in brightness so the pattern has contrast.
        let l = |c: &Rgb| 0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2];
        if (l(&c0) - l(&c1)).abs() < 0.12 {
            c1 = if l(&c0) > 0.3 {
                [c1[0] * 0.3, c1[1] * 0.3, c1[2] * 0.3]
            } else {
                [0.2 + 0.7 * c1[0], 0.2 + 0.7 * c1[1], 0.2 + 0.7 * c1[2]]
            };
        }
        Material {
            c0,
            c1,
            pattern,
            noise_amp: rng.range(0.55, 0.9),
            noise_scale: rng.range(0.4, 1.2),
            seed: rng.next_u64(),
            posters: Vec::new(),
        }
    }

    /// Linear albedo at surface point `(u, v)` (m) for pixel footprint `fp` (m).
    pub fn albedo(&self, u: f64, v: f64, fp: f64) -> Rgb {
        let (t, mortar) = self.pattern_value(u, v, fp);
        let mut col = mix(self.c0, self.c1, t);
        if let Pattern::Tiles { mortar_rgb, .. } = self.pattern {
            col = mix(col, mortar_rgb, mortar);
        }
        for p in &self.posters {
            let (cov, pc) = p.sample(u, v, fp);
            if cov > 0.0 {
                col = mix(col, pc, cov);
            }
        }
        let n = fbm(u, v, fp, self.noise_scale, OCTAVES, NOISE_GAIN, self.seed);
        let g = libm::exp(self.noise_amp * n);
        [
            (col[0] * g).clamp(0.005, 0.95),
            (col[1] * g).clamp(0.005, 0.95),
            (col[2] * g).clamp(0.005, 0.95),
        ]
    }

    /// The pattern's colour mix in [0, 1], and the mortar coverage of tiles (else 0).
    fn pattern_value(&self, u: f64, v: f64, fp: f64) -> (f64, f64) {
        let seed2 = self.seed ^ 0x5bd1_e995;
        let t = match self.pattern {
            Pattern::Blotches { scale } => {
                (0.5 + 0.9 * fbm(u, v, fp, scale, 4, 0.5, seed2)).clamp(0.0, 1.0)
            }
            Pattern::Stripes { period, duty, dir } => {
                let x = u * dir.0 + v * dir.1;
                let d = (frac(x / period) - 0.5).abs() * period;
                let c = coverage(0.5 * duty * period - d, fp);
                lerp(duty, c, keep(period * duty.min(1.0 - duty), fp))
            }
            Pattern::Checker { cell, dir } => {
                let x = u * dir.0 + v * dir.1;
                let y = -u * dir.1 + v * dir.0;
                let axis = |q: f64| {
                    let f = frac(q / (2.0 * cell));
                    let s = if f < 0.5 { 1.0 } else { -1.0 };
                    let d = f.min((f - 0.5).abs()).min(1.0 - f) * 2.0 * cell;
                    s * (d / fp).min(1.0)
                };
                lerp(0.5, 0.5 + 0.5 * axis(x) * axis(y), keep(cell, fp))
            }
            Pattern::Tiles {
                w,
                h,
                mortar,
                brick,
                ..
            } => {
                let (_, tile, m) = tiles(u, v, w, h, mortar, brick, self.seed, fp);
                return (tile, m);
            }
            Pattern::Planks { w, h, gap, grain } => {
                let (cell, tile, m) = tiles(u, v, w, h, gap, true, self.seed, fp);
                let warp = 0.35 * value_noise(u / 0.6, v / 0.6, seed2);
                let q = (v + 0.02 * (cell as f64) + warp * grain) / grain;
                let g = 0.5 + 0.5 * libm::sin(core::f64::consts::TAU * q);
                let g = lerp(0.5, g, keep(0.5 * grain, fp));
                (0.25 + 0.45 * tile + 0.3 * g) * (1.0 - 0.85 * m)
            }
            Pattern::Marble { period, dir, warp } => {
                let x = u * dir.0 + v * dir.1;
                let ph = core::f64::consts::TAU * x / period
                    + warp * fbm(u, v, fp, period * 2.0, 4, 0.55, seed2);
                let s = 0.5 + 0.5 * libm::sin(ph);
                lerp(0.5, s * s, keep(0.4 * period, fp))
            }
        };
        (t, 0.0)
    }
}

/// Tile lookup: `(cell id, per-tile value in [0, 1], mortar coverage)`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn tiles(
    u: f64,
    v: f64,
    w: f64,
    h: f64,
    mortar: f64,
    brick: bool,
    seed: u64,
    fp: f64,
) -> (i64, f64, f64) {
    let row = floor(v / h);
    let shift = if brick {
        // Rows shifted by a hashed fraction of a tile (half a tile for regular bricks).
        0.5 + 0.5 * lattice(row as i64, 7, seed ^ 0xb5)
    } else {
        0.0
    };
    let uu = u / w + shift;
    let col = floor(uu);
    let fu = (uu - col) * w;
    let fv = v - row * h;
    let edge = fu.min(w - fu).min(fv).min(h - fv) - 0.5 * mortar;
    let m = 1.0 - coverage(edge, fp);
    let id = (col as i64).wrapping_mul(7919) ^ row as i64;
    let val = 0.5 + 0.5 * lattice(col as i64, row as i64, seed);
    (id, lerp(0.5, val, keep(w.min(h), fp)), m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_fades_with_footprint_and_is_centred() {
        let vals: Vec<f64> = (0..4000)
            .map(|i| fbm(i as f64 * 0.0137, i as f64 * 0.0071, 1e-4, 0.5, 10, 0.6, 9))
            .collect();
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        let sd = (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / vals.len() as f64).sqrt();
        assert!(m.abs() < 0.1 && sd > 0.35 && sd < 0.65, "{m} {sd}");
        // Footprint larger than the coarsest octave: everything faded.
        assert_eq!(fbm(0.3, 0.7, 5.0, 0.5, 10, 0.6, 9), 0.0);
        // Fine footprint keeps more variation than a coarse one along a short line.
        let var = |fp: f64| {
            let v: Vec<f64> = (0..200)
                .map(|i| fbm(i as f64 * 0.002, 0.1, fp, 0.5, 10, 0.6, 9))
                .collect();
            v.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>()
        };
        assert!(var(0.001) > 1.5 * var(0.05), "{} {}", var(0.001), var(0.05));
    }

    #[test]
    fn edges_are_smoothed_over_the_footprint() {
        let mut rng = Rng::new(3);
        let m = Material::random(
            &mut rng,
            Pattern::Stripes {
                period: 0.2,
                duty: 0.5,
                dir: (1.0, 0.0),
            },
        );
        // Centre of a stripe and between stripes, fine footprint: the two colours.
        assert!((m.pattern_value(0.1, 0.0, 1e-4).0 - 1.0).abs() < 1e-9);
        assert!(m.pattern_value(0.0, 0.0, 1e-4).0.abs() < 1e-9);
        // At the edge: half coverage.
        assert!((m.pattern_value(0.05, 0.0, 0.01).0 - 0.5).abs() < 1e-9);
        // Period below a pixel: the mean.
        assert!((m.pattern_value(0.1, 0.0, 0.5).0 - 0.5).abs() < 1e-9);
    }
}
