//! Image pyramids: blur-and-halve for intensities, edge-aware halving for depth.
//!
//! Level `l` of a `w x h` image is `(w >> l) x (h >> l)`; the width and height must be
//! divisible by `2^(levels - 1)`. All levels are stored one after the other in one
//! caller-provided slice ([`pyramid_len`] samples). Halving keeps pixel centres
//! consistent with [`crate::camera::PinholeCamera::at_level`]: output pixel `x` is
//! centred between input pixels `2x` and `2x + 1`, so the blur is the even binomial
//! kernel `[1, 3, 3, 1] / 8` centred there (a proper low-pass before subsampling),
//! with mirrored borders. Masked (NaN) intensities, the clipped pixels of
//! `build_intensity`, are left out of the blur (see `halve`).
//!
//! The builders are crate-private: the trackers check the frame size, the levels and
//! the buffer lengths once at construction and per frame, so the per-pixel loops run
//! without checks.

/// The largest number of pyramid levels supported.
pub const MAX_LEVELS: usize = 6;

/// Total samples of a `levels`-level pyramid over a `width x height` image.
///
/// Saturates at `usize::MAX` (a length no buffer has) when the total overflows `usize`,
/// so a size check against it fails instead of passing on a wrapped small number.
pub const fn pyramid_len(width: usize, height: usize, levels: usize) -> usize {
    let mut n: usize = 0;
    let mut l = 0;
    // Levels from `usize::BITS` on are empty (and shifting by that much is an overflow).
    while l < levels && l < usize::BITS as usize {
        n = n.saturating_add((width >> l).saturating_mul(height >> l));
        l += 1;
    }
    n
}

/// Offset of level `level` inside a pyramid buffer.
pub const fn level_offset(width: usize, height: usize, level: usize) -> usize {
    pyramid_len(width, height, level)
}

/// Samples of scratch space the intensity pyramid needs while it is built (saturating
/// at `usize::MAX`, as [`pyramid_len`]).
pub const fn scratch_len(width: usize, height: usize) -> usize {
    (width / 2).saturating_mul(height)
}

/// True when a `width x height` image can have `levels` levels (each at least 8 x 8).
pub const fn supports(width: usize, height: usize, levels: usize) -> bool {
    if levels == 0 || levels > MAX_LEVELS {
        return false;
    }
    let d = 1 << (levels - 1);
    width % d == 0 && height % d == 0 && width / d >= 8 && height / d >= 8
}

#[inline]
fn mirror(i: isize, n: usize) -> usize {
    let n = n as isize;
    let j = if i < 0 {
        -i - 1
    } else if i >= n {
        2 * n - i - 1
    } else {
        i
    };
    j.clamp(0, n - 1) as usize
}

/// The `[1, 3, 3, 1] / 8` filter over taps some of which are masked (NaN): the weighted
/// mean of the others when they hold at least half the weight, else NaN.
#[cold]
fn masked_taps(taps: [f32; 4]) -> f32 {
    let (mut sum, mut weight) = (0.0f32, 0.0f32);
    for (v, w) in taps.into_iter().zip([1.0f32, 3.0, 3.0, 1.0]) {
        if !v.is_nan() {
            sum += w * v;
            weight += w;
        }
    }
    if weight >= 4.0 {
        sum / weight
    } else {
        f32::NAN
    }
}

/// Blurs and halves `src` (`w x h`) into `dst` (`w/2 x h/2`), using `tmp` (`w/2 * h`).
///
/// With `masked` (some sample of `src` may be NaN), a NaN sample is left out of the blur:
/// an output is the weighted mean of the unmasked taps when those carry at least half of
/// the filter weight in each direction, and masked otherwise. So a masked region shrinks
/// by about a pixel per side and level instead of growing by the filter's reach, and the
/// coarse levels keep the points next to it. The plain filter runs first (NaN spreads
/// through it), and only the outputs it left NaN are redone, so an image without masked
/// pixels costs nothing more.
fn halve(src: &[f32], w: usize, h: usize, masked: bool, tmp: &mut [f32], dst: &mut [f32]) {
    let (w2, h2) = (w / 2, h / 2);
    // Horizontal pass: tmp(x, y) = [1 3 3 1] / 8 over src(2x-1 .. 2x+2, y).
    let row_taps = |row: &[f32], x: usize| {
        let c = 2 * x as isize;
        [
            row[mirror(c - 1, w)],
            row[c as usize],
            row[c as usize + 1],
            row[mirror(c + 2, w)],
        ]
    };
    let blur = |[a, b, d, e]: [f32; 4]| (a + e + 3.0 * (b + d)) * 0.125;
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        let out = &mut tmp[y * w2..(y + 1) * w2];
        // Only the first and last outputs reach past the row (mirrored); output `x` between
        // takes the pairs `(2x - 1, 2x)` and `(2x + 1, 2x + 2)`, the pairs of `row[1..]`.
        let pairs = row[1..].chunks_exact(2);
        for ((o, p), q) in out[1..].iter_mut().zip(pairs.clone()).zip(pairs.skip(1)) {
            *o = blur([p[0], p[1], q[0], q[1]]);
        }
        out[0] = blur(row_taps(row, 0));
        out[w2 - 1] = blur(row_taps(row, w2 - 1));
        if masked {
            for (x, o) in out.iter_mut().enumerate() {
                if o.is_nan() {
                    *o = masked_taps(row_taps(row, x));
                }
            }
        }
    }
    // Vertical pass.
    for y in 0..h2 {
        let c = 2 * y as isize;
        let row = |r: usize| &tmp[r * w2..(r + 1) * w2];
        let (ra, rb) = (row(mirror(c - 1, h)), row(c as usize));
        let (rd, re) = (row(c as usize + 1), row(mirror(c + 2, h)));
        let out = &mut dst[y * w2..(y + 1) * w2];
        for ((((o, &a), &b), &d), &e) in out.iter_mut().zip(ra).zip(rb).zip(rd).zip(re) {
            *o = blur([a, b, d, e]);
        }
        if masked {
            for (x, o) in out.iter_mut().enumerate() {
                if o.is_nan() {
                    *o = masked_taps([ra[x], rb[x], rd[x], re[x]]);
                }
            }
        }
    }
}

/// Intensities of an input frame.
#[derive(Clone, Copy, Debug)]
pub enum Gray<'a> {
    /// 8-bit, scaled to `[0, 1]` by `1/255` (cameras, the int8 CAT).
    U8(&'a [u8]),
    /// Already in `[0, 1]` (the float CAT, rendered test images).
    F32(&'a [f32]),
}

impl Gray<'_> {
    /// Number of samples.
    pub fn len(&self) -> usize {
        match self {
            Gray::U8(g) => g.len(),
            Gray::F32(g) => g.len(),
        }
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Builds an intensity pyramid from a frame's intensities.
///
/// `out` holds [`pyramid_len`] samples, `tmp` at least [`scratch_len`] and `gray`
/// `width * height`; the caller guarantees (and [`crate::vo`] checks) the sizes and
/// [`supports`].
///
/// With `mask_saturated`, a clipped pixel (8-bit 0 or 255; `[0, 1]` intensities at or
/// beyond 0 or 1) becomes NaN, the mark [`crate::align`] leaves out; halving blurs only
/// the unmasked pixels (see `halve`), so no coarse intensity mixes clipped values in.
pub(crate) fn build_intensity(
    gray: Gray<'_>,
    width: usize,
    height: usize,
    levels: usize,
    mask_saturated: bool,
    tmp: &mut [f32],
    out: &mut [f32],
) {
    let level0 = &mut out[..width * height];
    // `any` counts the clipped samples: a sum, so that the loops stay branch-free; a
    // `usize` sum of at most `len()` ones cannot overflow.
    let mut any = 0usize;
    match gray {
        Gray::U8(g) if mask_saturated => {
            for (o, &v) in level0.iter_mut().zip(g) {
                let clipped = v == 0 || v == 255;
                any += clipped as usize;
                *o = if clipped {
                    f32::NAN
                } else {
                    v as f32 * (1.0 / 255.0)
                };
            }
        }
        Gray::U8(g) => {
            for (o, &v) in level0.iter_mut().zip(g) {
                *o = v as f32 * (1.0 / 255.0);
            }
        }
        Gray::F32(g) if mask_saturated => {
            for (o, &v) in level0.iter_mut().zip(g) {
                let clipped = !(v > 0.0 && v < 1.0);
                any += clipped as usize;
                *o = if clipped { f32::NAN } else { v };
            }
        }
        Gray::F32(g) => level0.copy_from_slice(&g[..width * height]),
    }
    let masked = any > 0;
    for l in 1..levels {
        let (w, h) = (width >> (l - 1), height >> (l - 1));
        let (prev, rest) = out.split_at_mut(level_offset(width, height, l));
        let src = &prev[level_offset(width, height, l - 1)..];
        halve(src, w, h, masked, tmp, &mut rest[..(w / 2) * (h / 2)]);
    }
}

/// Relative depth spread above which a 2x2 block is treated as a depth edge and dropped.
pub const DEPTH_EDGE_RATIO: f32 = 0.05;

/// Builds a depth pyramid from metric depths (0 = invalid; level 0 is copied as is).
///
/// A coarser pixel is the mean of the valid depths of its 2x2 block when they agree to
/// within [`DEPTH_EDGE_RATIO`]; blocks that straddle a depth edge (or hold no valid depth)
/// are invalid, so no point ever sits between a foreground and a background surface.
/// The sizes are the caller's to guarantee, as for `build_intensity`.
pub(crate) fn build_depth(
    depth: &[f32],
    width: usize,
    height: usize,
    levels: usize,
    out: &mut [f32],
) {
    out[..width * height].copy_from_slice(&depth[..width * height]);
    for l in 1..levels {
        let (w, h) = (width >> (l - 1), height >> (l - 1));
        let (prev, rest) = out.split_at_mut(level_offset(width, height, l));
        let src = &prev[level_offset(width, height, l - 1)..];
        let (w2, h2) = (w / 2, h / 2);
        for y in 0..h2 {
            for x in 0..w2 {
                let i = 2 * y * w + 2 * x;
                let s = [src[i], src[i + 1], src[i + w], src[i + w + 1]];
                let (mut sum, mut n, mut lo, mut hi) = (0.0f32, 0u32, f32::INFINITY, 0.0f32);
                for v in s {
                    if v > 0.0 && v.is_finite() {
                        sum += v;
                        n += 1;
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
                rest[y * w2 + x] = if n > 0 && hi - lo <= DEPTH_EDGE_RATIO * lo {
                    sum / n as f32
                } else {
                    0.0
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths_and_support() {
        assert_eq!(
            pyramid_len(256, 192, 4),
            256 * 192 + 128 * 96 + 64 * 48 + 32 * 24
        );
        assert!(supports(256, 192, 4));
        assert!(!supports(250, 192, 4));
        assert!(!supports(32, 32, 4)); // coarsest level would be 4 x 4
        assert!(!supports(256, 192, 0));
        assert!(!supports(640, 480, MAX_LEVELS + 1));
    }

    #[test]
    fn lengths_saturate_instead_of_wrapping() {
        let half = 1usize << (usize::BITS / 2);
        // `half * half` wraps to 0 and the level sum would wrap to a small number.
        for (w, h, l) in [(half, half, 1), (half, half, 4), (usize::MAX, 3, 2)] {
            assert_eq!(pyramid_len(w, h, l), usize::MAX, "{w} x {h}, {l} levels");
        }
        assert_eq!(scratch_len(usize::MAX, 3), usize::MAX);
        // Levels past the bits of `usize` are empty: no shift overflow, and the same
        // total as the last non-empty level gives.
        assert_eq!(pyramid_len(256, 192, usize::MAX), pyramid_len(256, 192, 8));
        assert_eq!(level_offset(256, 192, 1000), pyramid_len(256, 192, 8));
    }

    #[test]
    fn halving_preserves_constants_and_ramps() {
        let (w, h) = (16, 8);
        let mut gray = [0u8; 128];
        for y in 0..h {
            for x in 0..w {
                gray[y * w + x] = (10 * x + 3) as u8;
            }
        }
        let mut out = [0.0f32; pyramid_len(16, 8, 2)];
        let mut tmp = [0.0f32; scratch_len(16, 8)];
        build_intensity(Gray::U8(&gray), w, h, 2, false, &mut tmp, &mut out);
        let l1 = &out[level_offset(w, h, 1)..];
        // Interior of a linear ramp: level-1 pixel x is centred at level-0 coordinate 2x + 0.5.
        for x in 1..7 {
            let expect = (10.0 * (2.0 * x as f32 + 0.5) + 3.0) / 255.0;
            assert!((l1[x] - expect).abs() < 1e-5, "{x}: {} vs {expect}", l1[x]);
        }
    }

    #[test]
    fn depth_halving_drops_edges_and_invalid() {
        let depth = [
            1.0,
            1.02,
            2.0,
            2.0, //
            1.0,
            1.02,
            2.0,
            4.0, //
            0.0,
            0.0,
            3.0,
            f32::NAN, //
            0.0,
            0.0,
            3.0,
            3.0,
        ];
        let mut out = [0.0f32; pyramid_len(4, 4, 2)];
        build_depth(&depth, 4, 4, 2, &mut out);
        assert_eq!(&out[16..], &[1.01, 0.0, 0.0, 3.0]);
    }
}
