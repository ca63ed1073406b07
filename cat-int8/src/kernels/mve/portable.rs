//! The Helium backend's kernels defined in portable Rust: what the inline
//! assembly (`mve/asm.rs`) computes, run on every other target so that the
//! host tests check the backend's arithmetic.

use super::PIXELS;

/// The register block: for the two weight rows `w0`, `w1` (`taps` bytes
/// each, int8) and the patch `p` of four pixels (`[chunk][pixel][16]`,
/// int8, at least `taps` rounded up to 16 bytes for each pixel),
/// `acc[4 j + i] += sum over k < taps of p[pixel i, k] * w_j[k]`, each sum
/// modulo `2^32` as `VMLADAVA` adds.
///
/// ```
/// use cat_int8::kernels::mve::portable::block;
/// let mut p = [0u8; 64];
/// p[16 + 2] = 3; // pixel 1, tap 2
/// let (w0, w1) = ([0u8, 0, 5, 0], [0u8, 0, (-2i8) as u8, 0]);
/// let acc = block(&p, &w0, &w1, [10; 8]);
/// assert_eq!(acc, [10, 25, 10, 10, 10, 4, 10, 10]);
/// ```
///
/// # Panics
/// Unless `w0` and `w1` have the same length and `p` holds four pixels of it
/// rounded up to 16.
#[inline]
pub fn block(p: &[u8], w0: &[u8], w1: &[u8], acc: [i32; 8]) -> [i32; 8] {
    let taps = w0.len();
    assert!(w1.len() == taps && p.len() >= PIXELS * taps.next_multiple_of(16));
    let mut acc = acc;
    for (k, (&a, &b)) in w0.iter().zip(w1).enumerate() {
        let chunk = &p[(k / 16) * 16 * PIXELS + k % 16..];
        for i in 0..PIXELS {
            let x = chunk[16 * i] as i8 as i32;
            acc[i] = acc[i].wrapping_add(x * a as i8 as i32);
            acc[PIXELS + i] = acc[PIXELS + i].wrapping_add(x * b as i8 as i32);
        }
    }
    acc
}

/// The sum of the int8 bytes of `w` (`VADDVA.S8` over its chunks).
///
/// ```
/// use cat_int8::kernels::mve::portable::sum;
/// assert_eq!(sum(&[1, 2, 0xFF, 0x80]), 1 + 2 - 1 - 128);
/// ```
#[inline]
pub fn sum(w: &[u8]) -> i32 {
    w.iter().map(|&b| b as i8 as i32).sum()
}

/// The largest of `offsets` whose bit is set in `lanes`, 0 for none
/// (`VMAXV.U8` predicated by the lanes): what [`gather`] reads past a
/// step's start.
///
/// ```
/// use cat_int8::kernels::mve::portable::max_offset;
/// let offsets: [u8; 16] = core::array::from_fn(|l| 10 * l as u8);
/// assert_eq!(max_offset(&offsets, 0x00F0), 70);
/// assert_eq!(max_offset(&offsets, 0), 0);
/// ```
#[inline]
pub fn max_offset(offsets: &[u8; 16], lanes: u16) -> u32 {
    let set = offsets
        .iter()
        .enumerate()
        .filter(|&(l, _)| lanes >> l & 1 == 1);
    set.map(|(_, &o)| u32::from(o)).max().unwrap_or(0)
}

/// The largest of `offsets` (two `VMAXV.U16`): what [`gather_wide`] reads
/// past a step's start.
///
/// ```
/// use cat_int8::kernels::mve::portable::max_wide_offset;
/// let offsets: [u16; 16] = core::array::from_fn(|l| 1000 - l as u16);
/// assert_eq!(max_wide_offset(&offsets), 1000);
/// ```
#[inline]
pub fn max_wide_offset(offsets: &[u16; 16]) -> u32 {
    offsets.iter().map(|&o| u32::from(o)).max().unwrap_or(0)
}

/// The gather of a patch or a weight layout (`VLDRB.U8` with byte offsets,
/// predicated by `lanes`, then `VSTRB.8`): for `k < count`, the 16 bytes at
/// `dst[k STEP ..]` are `src[k step + offsets[l]]` where bit `l` of `lanes`
/// is set, 0 where it is not (and nothing is read there), `l = 0 .. 16`.
///
/// ```
/// use cat_int8::kernels::mve::portable::gather;
/// let src: Vec<u8> = (0..40).collect();
/// let offsets = [0, 1, 2, 3, 10, 11, 12, 13, 20, 21, 22, 23, 30, 31, 32, 33];
/// let mut dst = [0u8; 32];
/// gather::<16>(&src, 2, &offsets, 0xFFFF, &mut dst, 2);
/// assert_eq!(dst[..16], offsets);
/// assert_eq!(dst[16], 2);
/// gather::<16>(&src, 2, &offsets, 0x00FF, &mut dst, 1);
/// assert_eq!(dst[7..9], [13, 0]);
/// ```
///
/// # Panics
/// If a read of a set lane or a write falls outside its slice.
#[inline]
pub fn gather<const STEP: usize>(
    src: &[u8],
    step: usize,
    offsets: &[u8; 16],
    lanes: u16,
    dst: &mut [u8],
    count: usize,
) {
    for k in 0..count {
        let (s, d) = (&src[k * step..], &mut dst[k * STEP..][..16]);
        for (l, (d, &o)) in d.iter_mut().zip(offsets).enumerate() {
            *d = if lanes >> l & 1 == 1 {
                s[o as usize]
            } else {
                0
            };
        }
    }
}

/// [`gather`] with halfword offsets and every lane set (two `VLDRB.U16`
/// gathers of eight lanes, each stored by a `VSTRB.16`): for `k < count`,
/// the 16 bytes at `dst[k STEP ..]` are `src[k step + offsets[l]]`.
///
/// ```
/// use cat_int8::kernels::mve::portable::gather_wide;
/// let src: Vec<u8> = (0..=255).cycle().take(700).collect();
/// let offsets: [u16; 16] = core::array::from_fn(|l| 40 * l as u16);
/// let mut dst = [0u8; 32];
/// gather_wide::<16>(&src, 1, &offsets, &mut dst, 2);
/// assert_eq!(dst[..3], [0, 40, 80]);
/// assert_eq!(dst[16 + 15], (600 + 1) as u8);
/// ```
///
/// # Panics
/// If a read or a write falls outside its slice.
#[inline]
pub fn gather_wide<const STEP: usize>(
    src: &[u8],
    step: usize,
    offsets: &[u16; 16],
    dst: &mut [u8],
    count: usize,
) {
    for k in 0..count {
        let (s, d) = (&src[k * step..], &mut dst[k * STEP..][..16]);
        for (d, &o) in d.iter_mut().zip(offsets) {
            *d = s[o as usize];
        }
    }
}

/// The sums of [`pixel_store`]: sixteen consecutive output pixels of one
/// output channel of a transposed convolution's class, in the lanes
/// (`VLDRB.S32` of four pixels' bytes, `VMLA.I32` by each weight): for pixel `i < 16`, `acc[i] = bias + sum over
/// channels c < channels, taps t < 4 of w[4 c + t] * band[c plane + at[t] +
/// i]` (int8 bytes, sums modulo `2^32`), `at = [0, 1, width, width + 1]`.
///
/// ```
/// use cat_int8::kernels::mve::portable::pixel_block;
/// let band: Vec<u8> = (0..80).collect();
/// let acc = pixel_block(&band, 32, 20, &[1, 0, 0, 2, 0, 0, 0, 0], 2, 5);
/// assert_eq!(acc[3], 5 + 3 + 2 * (21 + 3));
/// ```
///
/// # Panics
/// If a read falls outside `band` or `weights` holds fewer than `4
/// channels` bytes.
#[inline]
pub fn pixel_block(
    band: &[u8],
    plane: usize,
    width: usize,
    weights: &[u8],
    channels: usize,
    bias: i32,
) -> [i32; 16] {
    let mut acc = [bias; 16];
    for (c, w) in weights[..4 * channels].chunks_exact(4).enumerate() {
        for (&w, at) in w.iter().zip([0, 1, width, width + 1]) {
            let row = &band[c * plane + at..][..16];
            for (a, &x) in acc.iter_mut().zip(row) {
                *a = a.wrapping_add(i32::from(x as i8) * i32::from(w as i8));
            }
        }
    }
    acc
}

/// [`pixel_block`] and the requantization of its sums: the first `n` (1 to
/// 16) by [`requantize4`] four at a time with `requant = [multiplier, 32 -
/// shift, zero point]` (shift 33 to 62), pixel `i` into `output[first + 2
/// i]`. Returns the clipped count.
///
/// # Panics
/// As [`pixel_block`], or if `n` or the shift is out of range or a pixel's
/// output falls outside `output`.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn pixel_store(
    band: &[u8],
    (plane, width): (usize, usize),
    weights: &[u8],
    channels: usize,
    bias: i32,
    requant: &[i32; 3],
    output: &mut [u8],
    (first, n): (usize, usize),
) -> u32 {
    assert!((1..=16).contains(&n) && (-30..=-1).contains(&requant[1]));
    let acc = pixel_block(band, plane, width, weights, channels, bias);
    requantize_lanes(&acc, requant, output, (first, 2), n)
}

/// Eight consecutive output pixels of one output channel of a 4 x 4
/// convolution with stride 2, in the lanes, and their requantization
/// (`LDRSB` of each weight, two `VLDRB.S32` gathers of four pixels' bytes,
/// `VMLA.I32`; then as [`pixel_store`]): for pixel `i < 8`, `acc[i] = bias +
/// sum over channels c < channels, ky, kx < 4 of w[16 c + 4 ky + kx] *
/// band[c plane + ky width + kx + 2 i]` (int8 bytes, sums modulo `2^32`),
/// the first `n` (1 to 8) requantized by [`requantize4`] with `requant`
/// (as [`pixel_store`]'s), pixel `i` into `output[first + i]`. Returns the
/// clipped count.
///
/// # Panics
/// If a read falls outside `band` or `weights`, `n` or the shift is out of
/// range, or a pixel's output falls outside `output`.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn pixel_store_down(
    band: &[u8],
    (plane, width): (usize, usize),
    weights: &[u8],
    channels: usize,
    bias: i32,
    requant: &[i32; 3],
    output: &mut [u8],
    (first, n): (usize, usize),
) -> u32 {
    assert!((1..=8).contains(&n) && (-30..=-1).contains(&requant[1]));
    let mut acc = [bias; 8];
    for (c, w) in weights[..16 * channels].chunks_exact(16).enumerate() {
        for (k, &w) in w.iter().enumerate() {
            let at = c * plane + (k / 4) * width + k % 4;
            for (i, a) in acc.iter_mut().enumerate() {
                *a = a.wrapping_add(i32::from(band[at + 2 * i] as i8) * i32::from(w as i8));
            }
        }
    }
    requantize_lanes(&acc, requant, output, (first, 1), n)
}

/// The first `n` of `acc` requantized four at a time by [`requantize4`] with `requant =
/// [multiplier, -shift, zero point]`, lane `i` into `output[first + step i]`. Returns the
/// clipped count.
fn requantize_lanes(
    acc: &[i32],
    requant: &[i32; 3],
    output: &mut [u8],
    (first, step): (usize, usize),
    n: usize,
) -> u32 {
    let shift = (-requant[1]) as u32;
    let mut clipped = 0;
    for (g, sums) in acc
        .chunks_exact(PIXELS)
        .enumerate()
        .take(n.div_ceil(PIXELS))
    {
        let offsets: [u32; PIXELS] =
            core::array::from_fn(|i| (first + step * (PIXELS * g + i)) as u32);
        let sums = [sums[0], sums[1], sums[2], sums[3]];
        let k = (n - PIXELS * g).min(PIXELS);
        clipped += requantize4(
            sums,
            requant[0],
            1 << (shift - 1),
            shift,
            requant[2],
            output,
            &offsets,
            k,
        );
    }
    clipped
}

/// [`pixel_store_down`] of one input channel for two output channels:
/// `weights` their 16 bytes each one after the other, `params = [bias,
/// multiplier, 32 - shift, zero point]` of the first then the second,
/// pixel `i` of the first into `output[first + i]` and of the second into
/// `output[second + i]`. Returns the clipped count.
///
/// # Panics
/// As [`pixel_store_down`] for either.
#[inline]
pub fn pixel_store_down2(
    band: &[u8],
    width: usize,
    weights: &[u8],
    params: &[i32; 8],
    output: &mut [u8],
    (first, second, n): (usize, usize, usize),
) -> u32 {
    let mut clipped = 0;
    for (j, at) in [first, second].into_iter().enumerate() {
        let p = &params[4 * j..][..4];
        let (w, requant) = (&weights[16 * j..][..16], [p[1], p[2], p[3]]);
        clipped += pixel_store_down(band, (0, width), w, 1, p[0], &requant, output, (at, n));
    }
    clipped
}

/// The gather of a transposed convolution's patch (four `VLDRB.U8` with
/// byte offsets, then `VST40.32` to `VST43.32`): for `q < quads` and
/// channels `j = 0 .. 4` of the quad, `v_j[l] = src[(4 q + j) plane +
/// offsets[l]]`, and the four vectors interleaved by 32-bit words into the
/// 64 bytes at `dst[64 q ..]`: word `i` of `v_j` at bytes `16 i + 4 j`.
///
/// ```
/// use cat_int8::kernels::mve::portable::gather_interleave;
/// let src: Vec<u8> = (0..64).collect();
/// let offsets: [u8; 16] = core::array::from_fn(|l| l as u8);
/// let mut dst = [0u8; 64];
/// gather_interleave(&src, 16, &offsets, &mut dst, 1);
/// assert_eq!(dst[..8], [0, 1, 2, 3, 16, 17, 18, 19]);
/// assert_eq!(dst[16..20], [4, 5, 6, 7]);
/// ```
///
/// # Panics
/// If a read or a write falls outside its slice.
#[inline]
pub fn gather_interleave(
    src: &[u8],
    plane: usize,
    offsets: &[u8; 16],
    dst: &mut [u8],
    quads: usize,
) {
    for q in 0..quads {
        let d = &mut dst[64 * q..][..64];
        for j in 0..4 {
            let s = &src[(4 * q + j) * plane..];
            for (l, &o) in offsets.iter().enumerate() {
                d[16 * (l / 4) + 4 * j + l % 4] = s[o as usize];
            }
        }
    }
}

/// The requantization of four sums of one output channel with a shift `s`
/// of 33 to 62, in [`crate::fixed::Requantizer`]'s high-word form (`round =
/// 2^(s - 33)`, `shift = s - 32`): `v = ((floor(P / 2^32) + round) >>
/// shift) + zp` with `P = acc m - [acc m < 0]`; the int8 `clamp(v)` of lane
/// `i < n` goes to `out[offsets[i]]`. Returns how many of those lanes were
/// clipped.
///
/// ```
/// use cat_int8::fixed::requantize;
/// use cat_int8::kernels::mve::portable::requantize4;
/// let (m, s) = (1_518_500_250, 40);
/// let acc = [-1_000_000, 45_264, 0, 9_000_000];
/// let mut out = [0u8; 8];
/// let clipped = requantize4(acc, m, 1 << (s - 33), (s - 32) as u32, 3, &mut out, &[0, 2, 4, 6], 4);
/// let mut expected = 0;
/// for (i, &a) in acc.iter().enumerate() {
///     let v = requantize(a, m, s) + 3;
///     assert_eq!(out[2 * i] as i8 as i32, v.clamp(-128, 127));
///     expected += u32::from(v != v.clamp(-128, 127));
/// }
/// assert_eq!(clipped, expected);
/// ```
///
/// # Panics
/// If an offset of the first `n` lanes is outside `out`, or `n > 4`.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn requantize4(
    acc: [i32; 4],
    m: i32,
    round: i32,
    shift: u32,
    zp: i32,
    out: &mut [u8],
    offsets: &[u32; 4],
    n: usize,
) -> u32 {
    assert!(n <= 4);
    let mut clipped = 0;
    for (&a, &at) in acc.iter().zip(offsets).take(n) {
        let p = a as i64 * m as i64;
        let high = ((p + (p >> 63)) >> 32) as i32;
        let v = ((high + round) >> shift) + zp;
        let q = v.clamp(-128, 127);
        clipped += u32::from(q != v);
        out[at as usize] = q as i8 as u8;
    }
    clipped
}

/// `rows` rows of `width` bytes of `src` (one after the other) copied into
/// `dst`, `stride` bytes apart (per row a tail-predicated loop of
/// `VLDRB.U8` and `VSTRB.8`).
///
/// ```
/// use cat_int8::kernels::mve::portable::copy_rows;
/// let mut dst = [0u8; 7];
/// copy_rows(&[1, 2, 3, 4], 2, &mut dst, 5, 2);
/// assert_eq!(dst, [1, 2, 0, 0, 0, 3, 4]);
/// ```
///
/// # Panics
/// If a row falls outside its slice.
#[inline]
pub fn copy_rows(src: &[u8], width: usize, dst: &mut [u8], stride: usize, rows: usize) {
    for r in 0..rows {
        dst[r * stride..][..width].copy_from_slice(&src[r * width..][..width]);
    }
}

/// The patch `p` through every pair of output channels of `pairs`: for
/// pair `k`, [`block`] of weight rows `2 k` and `2 k + 1` of `weights`
/// (`taps` bytes each; the last row alone for a lone channel) from the pair's folded biases, then
/// [`requantize4`] of each of its channels' sums with its requantization
/// into its plane at the pixels of `pixels`. Returns the clipped count.
///
/// # Panics
/// If `weights` holds fewer than `taps` bytes for each channel (see
/// [`block`] for the patch), or a pixel's output falls outside `output`.
#[inline]
pub fn patch_store(
    p: &[u8],
    weights: &[u8],
    taps: usize,
    pairs: &super::Pairs,
    pixels: &super::Pixels,
    output: &mut [u8],
) -> u32 {
    let mut clipped = 0;
    for (k, pair) in pairs.pairs().iter().enumerate() {
        let w0 = &weights[2 * k * taps..][..taps];
        let w1 = &weights[(2 * k + pair.two as usize) * taps..][..taps];
        let [b0, b1] = pair.bias;
        let acc = block(p, w0, w1, [b0, b0, b0, b0, b1, b1, b1, b1]);
        for j in 0..1 + pair.two as usize {
            let sums = [acc[4 * j], acc[4 * j + 1], acc[4 * j + 2], acc[4 * j + 3]];
            clipped += requantize4(
                sums,
                pair.multiplier[j],
                pair.round[j],
                (-pair.neg_shift[j]) as u32,
                pair.zero_point,
                &mut output[pair.plane[j] as usize..],
                &pixels.offsets,
                pixels.n as usize,
            );
        }
    }
    clipped
}

/// The table entries of raw values `first ..` (one per entry of `dst`) of
/// a channel's normalisation `line` (the DSP backend's `Line::apply` in
/// the steps of the assembly): `x = n q - sum`, the high word of `x m`
/// (less one where the product is negative with a zero low word), shifted
/// right by `-neg_shift` rounding half up, `beta` added saturating; a
/// negative `v` becomes `-round(|v| slope / 2^34)` (0 for a slope of 0:
/// ReLU); then `t = round(v / 2^16)` ties away from zero plus `offset`, and
/// the entry is `clamp(t, 0, 255) ^ 0x80`, with bit 8 set where `t` was
/// outside `0 ..= 255`.
///
/// ```
/// use cat_int8::kernels::mve::{portable::line_entries, LineWords};
/// // v = 2^16 q 2^30 / 2^32 / 2 = 2^13 q, ReLU, t = round(q / 8) + 128.
/// let line = LineWords::from_parts([1 << 16, 0, 1 << 30], 1, 0, 0, 128);
/// let mut e = [0u16; 1];
/// line_entries(&line, 8, &mut e);
/// assert_eq!(e, [129 ^ 0x80]);
/// line_entries(&line, -8, &mut e);
/// assert_eq!(e, [128 ^ 0x80]);
/// line_entries(&line, 127 * 8 + 4, &mut e); // t = 256: clipped to 255
/// assert_eq!(e, [0x100 | (255 ^ 0x80)]);
/// ```
#[inline]
pub fn line_entries(line: &super::LineWords, first: i32, dst: &mut [u16]) {
    let shift = (-line.neg_shift) as u32;
    for (i, e) in dst.iter_mut().enumerate() {
        let q = first.wrapping_add(i as i32);
        let x = line.n.wrapping_mul(q).wrapping_sub(line.sum);
        let p = x as i64 * line.multiplier as i64;
        let high = (p + (p >> 63)) >> 32;
        let r = ((high + (1 << shift >> 1)) >> shift) as i32;
        let mut v = r.saturating_add(line.beta);
        if v < 0 {
            let hi = (u64::from(v.unsigned_abs()) * u64::from(line.slope)) >> 32;
            v = -(((hi + 2) >> 2) as i32);
        }
        let v = v.saturating_add(v >> 31) as i64;
        let t = ((v + (1 << 15)) >> 16) as i32 + line.offset;
        let clipped = u16::from(t as u32 > 255);
        *e = (t.clamp(0, 255) as u16 ^ 0x80) | clipped << 8;
    }
}

/// The moments of at most `2^16` raw int8 values (`VADDVA.S8`,
/// `VMLADAVA.S8` of the values with themselves, `VMINV.S8`, `VMAXV.S8`
/// over a tail-predicated loop): `[sum q, sum q^2, min q, max q]`, the
/// bounds 127 and -128 for no values.
///
/// ```
/// use cat_int8::kernels::mve::portable::moments;
/// assert_eq!(moments(&[1, 0xFF, 0x80]), [1 - 1 - 128, 1 + 1 + 16384, -128, 1]);
/// assert_eq!(moments(&[]), [0, 0, 127, -128]);
/// ```
///
/// # Panics
/// If there are more than `2^16` values.
#[inline]
pub fn moments(values: &[u8]) -> [i32; 4] {
    assert!(values.len() <= 1 << 16);
    let mut m = [0, 0, 127, -128];
    for &b in values {
        let q = b as i8 as i32;
        m = [m[0] + q, m[1] + q * q, m[2].min(q), m[3].max(q)];
    }
    m
}

/// Looks every byte of `values` up in `table` (`VLDRB.U16`, a `VLDRH.U16`
/// gather, `VSTRB.16`, over a tail-predicated loop): the byte becomes the
/// low byte of its entry; returns the sum of the entries' bits 8 and up.
///
/// ```
/// use cat_int8::kernels::mve::portable::lookup;
/// let mut table = [0u16; 256];
/// table[3] = 0x107;
/// table[0xFF] = 0x09;
/// let mut v = [3, 0xFF, 3];
/// assert_eq!(lookup(&mut v, &table), 2);
/// assert_eq!(v, [7, 9, 7]);
/// ```
#[inline]
pub fn lookup(values: &mut [u8], table: &[u16; 256]) -> u32 {
    let mut count = 0;
    for b in values.iter_mut() {
        let e = table[*b as usize];
        count += u32::from(e >> 8);
        *b = e as u8;
    }
    count
}

/// A stack buffer of `N` bytes that hands out filled prefixes: here zeroed
/// whole when made; the assembly's twin leaves it unwritten and writes only
/// what [`Buffer::filled`] hands out.
pub struct Buffer<const N: usize>([u8; N]);

impl<const N: usize> Buffer<N> {
    /// A buffer of `N` bytes.
    #[inline]
    pub fn new() -> Self {
        Buffer([0; N])
    }

    /// The first `len` bytes, each set to `byte`.
    ///
    /// ```
    /// use cat_int8::kernels::mve::portable::Buffer;
    /// let mut b = Buffer::<32>::new();
    /// b.filled(8, 7)[0] = 1;
    /// assert_eq!(b.filled(10, 0), [0; 10]);
    /// ```
    ///
    /// # Panics
    /// If `len > N`.
    #[inline]
    pub fn filled(&mut self, len: usize, byte: u8) -> &mut [u8] {
        let bytes = &mut self.0[..len];
        bytes.fill(byte);
        bytes
    }
}

impl<const N: usize> Default for Buffer<N> {
    fn default() -> Self {
        Self::new()
    }
}
