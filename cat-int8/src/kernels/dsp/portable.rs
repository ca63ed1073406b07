//! The DSP-extension instructions the backend uses, defined exactly in
//! portable Rust (the Arm Architecture Reference Manual's pseudocode, with
//! the flags left out: nothing reads them), and the backend's loops over
//! them (the blocks, the gathers, the weights' unpacking, the moments, the
//! requantization of a row). Every target but Armv7E-M runs these; on
//! Armv7E-M the backend runs the assembly of `dsp/asm.rs`.

/// `SMLAD acc, a, b`: `acc + a[15:0] * b[15:0] + a[31:16] * b[31:16]` with
/// the halves as signed 16-bit numbers, the sum taken modulo `2^32` as the
/// hardware writes it (the instruction also sets the sticky `Q` flag on
/// signed overflow, which nothing here reads; the kernels' sums never
/// overflow).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::smlad};
/// assert_eq!(smlad(pack(3, -4), pack(5, 6), 100), 100 + 15 - 24);
/// // -32768 * -32768 twice is 2^31: wraps to i32::MIN, as the hardware does.
/// assert_eq!(smlad(pack(-32768, -32768), pack(-32768, -32768), 0), i32::MIN);
/// ```
#[inline(always)]
pub const fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let low = (a as u16 as i16 as i32) * (b as u16 as i16 as i32);
    let high = ((a >> 16) as u16 as i16 as i32) * ((b >> 16) as u16 as i16 as i32);
    acc.wrapping_add(low).wrapping_add(high)
}

/// `SXTB16 x, ROR #ROR`: bytes 0 and 2 of `x` rotated right by `ROR` bits
/// (0, 8, 16 or 24), sign-extended to the low and high halves: bytes 0 and 2
/// of `x` for `ROR = 0`, bytes 1 and 3 for 8, 2 and 0 for 16, 3 and 1 for 24.
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::sxtb16};
/// let x = u32::from_le_bytes([0x80, 0xFF, 0x7F, 5]);
/// assert_eq!(sxtb16::<0>(x), pack(-128, 127));
/// assert_eq!(sxtb16::<8>(x), pack(-1, 5));
/// assert_eq!(sxtb16::<16>(x), pack(127, -128));
/// assert_eq!(sxtb16::<24>(x), pack(5, -1));
/// ```
#[inline(always)]
pub const fn sxtb16<const ROR: u32>(x: u32) -> u32 {
    const {
        assert!(
            ROR.is_multiple_of(8) && ROR < 32,
            "SXTB16 rotates by 0, 8, 16 or 24"
        )
    };
    let x = x.rotate_right(ROR);
    (x as u8 as i8 as i16 as u16 as u32) | (((x >> 16) as u8 as i8 as i16 as u16 as u32) << 16)
}

/// `SSUB16 a, b`: `a - b` halfword by halfword, each modulo `2^16` (the
/// instruction also sets the `GE` flags, which nothing here reads).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::ssub16};
/// assert_eq!(ssub16(pack(-128, 127), pack(127, -128)), pack(-255, 255));
/// ```
#[inline(always)]
pub const fn ssub16(a: u32, b: u32) -> u32 {
    let low = (a as u16).wrapping_sub(b as u16) as u32;
    let high = ((a >> 16) as u16).wrapping_sub((b >> 16) as u16) as u32;
    low | (high << 16)
}

/// `VSQRT.F32`: the correctly rounded square root of `x` (IEEE 754, as
/// [`libm::sqrtf`]).
#[inline(always)]
pub fn vsqrt(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// The 2 x 2 block: `acc[2 j + i] += sum over k of SMLAD(x[2 k + i], w[2 k + j])`
/// for pixel words `x` and weight words `w` interleaved by two (pixels
/// `i = 0, 1`, channels `j = 0, 1`), in the order the assembly does it.
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::block};
/// let x = [pack(1, 2), pack(3, 4), pack(0, 0), pack(0, 0)];
/// let w = [pack(10, 20), pack(-1, 1), pack(0, 0), pack(0, 0)];
/// assert_eq!(block(&x, &w, [0, 0, 100, 0]), [50, 110, 101, 1]);
/// ```
///
/// # Panics
/// Unless `x` and `w` have the same length, a non-zero multiple of 4.
#[inline(always)]
pub fn block(x: &[u32], w: &[u32], acc: [i32; 4]) -> [i32; 4] {
    assert!(x.len() == w.len() && x.len().is_multiple_of(4) && !x.is_empty());
    let [mut a, mut b, mut c, mut d] = acc;
    for (x, w) in x.chunks_exact(2).zip(w.chunks_exact(2)) {
        a = smlad(x[0], w[0], a);
        b = smlad(x[1], w[0], b);
        c = smlad(x[0], w[1], c);
        d = smlad(x[1], w[1], d);
    }
    [a, b, c, d]
}

/// The 2 x 2 block over a band of centred `i16` rows: for `k < w.len() / 2`,
/// row `k` starts at halfword `start + k * stride` of `band`, pixel `i`
/// (0 or 1) reads the pair of halfwords at `i` and `i + 1` of it (a word,
/// low half first), and
/// `acc[2 j + i] += sum over k of SMLAD(pair_i(k), w[2 k + j])`.
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::band_block};
/// let band = [1, 2, 3, 0, 0, 0u16];
/// let w = [pack(10, 100), pack(1, 0)];
/// assert_eq!(band_block(&band, 0, 3, &w, [0; 4]), [210, 320, 1, 2]);
/// ```
///
/// # Panics
/// If `w.len()` is odd or a read falls outside `band`.
#[inline(always)]
pub fn band_block(band: &[u16], start: usize, stride: usize, w: &[u32], acc: [i32; 4]) -> [i32; 4] {
    assert!(w.len().is_multiple_of(2));
    let [mut a, mut b, mut c, mut d] = acc;
    for (k, w) in w.chunks_exact(2).enumerate() {
        let row = &band[start + k * stride..][..3];
        let x0 = row[0] as u32 | (row[1] as u32) << 16;
        let x1 = row[1] as u32 | (row[2] as u32) << 16;
        a = smlad(x0, w[0], a);
        b = smlad(x1, w[0], b);
        c = smlad(x0, w[1], c);
        d = smlad(x1, w[1], d);
    }
    [a, b, c, d]
}

/// The 2 x 2 block over a band of pair words, rows `S` words apart, for
/// `blocks` blocks `step` words apart: for `k < w.len() / 2`, pixel `i`
/// (0 or 1) of block `b` reads word `start + b step + k S + i` of `x`, and
/// `put(b, sums)` gets `sums[2 j + i] = acc[2 j + i] + sum over k of
/// SMLAD(that word, w[2 k + j])`.
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::pair_block};
/// let x = [pack(1, 2), pack(2, 3), 0, pack(4, 0), pack(0, 5), 0];
/// let w = [pack(10, 100), pack(1, 0), pack(1, 1), pack(0, 0)];
/// let mut out = [[0; 4]; 2];
/// pair_block::<3>(&x, 0, 1, &w, [0; 4], 2, |b, sums| out[b] = sums);
/// assert_eq!(out, [[214, 325, 1, 2], [325, 0, 2, 0]]);
/// ```
///
/// # Panics
/// If `w.len()` is odd or a read falls outside `x`.
#[inline(always)]
pub fn pair_block<const S: usize>(
    x: &[u32],
    start: usize,
    step: usize,
    w: &[u32],
    acc: [i32; 4],
    blocks: usize,
    mut put: impl FnMut(usize, [i32; 4]),
) {
    assert!(w.len().is_multiple_of(2));
    for b in 0..blocks {
        let [mut p, mut q, mut r, mut t] = acc;
        for (k, w) in w.chunks_exact(2).enumerate() {
            let row = &x[start + b * step + k * S..][..2];
            p = smlad(row[0], w[0], p);
            q = smlad(row[1], w[0], q);
            r = smlad(row[0], w[1], r);
            t = smlad(row[1], w[1], t);
        }
        put(b, [p, q, r, t]);
    }
}

/// The 4 x 2 block: four words of `a` a row, rows `S` words apart, times the two words of
/// `b` a row: for `k < b.len() / 2`, `i < 4` and `j < 2`,
/// `acc[4 j + i] += sum over k of SMLAD(a[k S + i], b[2 k + j])`. A convolution's four
/// output channels' weight pairs (`a`, `S = 4`) times two pixels' pairs (`b`), or four
/// pixels of a pair band (`a`) times two channels' weight pairs (`b`).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::quad_block};
/// let a = [pack(1, 2), pack(2, 3), pack(3, 4), pack(4, 5), pack(1, 1), 0, 0, 0, pack(0, 1)];
/// let b = [pack(10, 100), pack(1, 0), pack(1, 1), pack(0, 0)];
/// assert_eq!(
///     quad_block::<5>(&a, &b, [0, 0, 0, 0, 0, 0, 0, 7]),
///     [210, 320, 430, 541, 1, 2, 3, 11]
/// );
/// ```
///
/// # Panics
/// If `b.len()` is odd or a read falls outside `a`.
#[inline(always)]
pub fn quad_block<const S: usize>(a: &[u32], b: &[u32], acc: [i32; 8]) -> [i32; 8] {
    assert!(b.len().is_multiple_of(2));
    let mut acc = acc;
    for (k, b) in b.chunks_exact(2).enumerate() {
        let row = &a[k * S..][..4];
        for (j, &b) in b.iter().enumerate() {
            for (i, &a) in row.iter().enumerate() {
                acc[4 * j + i] = smlad(a, b, acc[4 * j + i]);
            }
        }
    }
    acc
}

/// Where [`quad_blocks`] keeps sum `k` of a block, in words from the block's
/// first output: four pixels two words apart in each of two rows `R` words
/// apart (`PIXELS`: sum `4 j + i` is pixel `i` of channel `j`), or two
/// pixels one word apart in each of four rows (sum `4 j + i` is pixel `j`
/// of channel `i`).
pub const fn quad_offset<const R: usize, const PIXELS: bool>(k: usize) -> usize {
    if PIXELS {
        R * (k / 4) + 2 * (k % 4)
    } else {
        R * (k % 4) + k / 4
    }
}

/// The output words a [`quad_blocks`] block spans: blocks are this many
/// words apart (8 pixels or 2).
pub const fn quad_out_step<const PIXELS: bool>() -> usize {
    if PIXELS {
        8
    } else {
        2
    }
}

/// `blocks` [`quad_block`]s of `rows` rows each from the same starting sums
/// `init`: block `n` multiplies `a[n da..]` by `b[n db..][..2 rows]` and
/// keeps its sum `k` at `out[n quad_out_step + quad_offset(k)]`
/// ([`quad_offset`]: four pixels of two channels, or two pixels of four,
/// rows `R` words apart).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::quad_blocks};
/// let a = [pack(1, 0), pack(2, 0), pack(3, 0), pack(4, 0), pack(5, 0), pack(6, 0)];
/// let b = [pack(10, 0), pack(100, 0)];
/// let mut out = [0; 32];
/// quad_blocks::<4, 16, true>(&a, 2, &b, 0, 1, 2, &[0, 0, 0, 0, 0, 0, 0, 1], &mut out);
/// assert_eq!(out[..8], [10, 0, 20, 0, 30, 0, 40, 0]);
/// assert_eq!(out[8..16], [30, 0, 40, 0, 50, 0, 60, 0]);
/// assert_eq!(out[16..24], [100, 0, 200, 0, 300, 0, 401, 0]);
/// ```
///
/// # Panics
/// If a read or write falls outside `a`, `b` or `out`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn quad_blocks<const S: usize, const R: usize, const PIXELS: bool>(
    a: &[u32],
    da: usize,
    b: &[u32],
    db: usize,
    rows: usize,
    blocks: usize,
    init: &[i32; 8],
    out: &mut [i32],
) {
    for n in 0..blocks {
        let sums = quad_block::<S>(&a[n * da..], &b[n * db..][..2 * rows], *init);
        let out = &mut out[n * quad_out_step::<PIXELS>()..];
        for (k, v) in sums.into_iter().enumerate() {
            out[quad_offset::<R, PIXELS>(k)] = v;
        }
    }
}

/// One channel, four pixels a block over a band of pair words, rows `S`
/// words apart, for `blocks` blocks `step` words apart: for
/// `k < w.len() / 2` and `i < 4`, `put(b, sums)` gets `sums[i] = acc[i] +
/// sum over k of SMLAD(x[start + b step + k S + i], w[2 k])` (the odd words
/// of `w`, a second channel's in [`pair_block`]'s layout, are not read).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::pair_block4};
/// let x = [pack(1, 2), pack(2, 3), pack(3, 4), pack(4, 5), pack(1, 1)];
/// let w = [pack(10, 100), pack(7, 7)];
/// let mut out = [[0; 4]; 1];
/// pair_block4::<4>(&x, 0, 4, &w, [0, 0, 0, 1], 1, |b, sums| out[b] = sums);
/// assert_eq!(out, [[210, 320, 430, 541]]);
/// ```
///
/// # Panics
/// If `w.len()` is odd or a read falls outside `x`.
#[inline(always)]
pub fn pair_block4<const S: usize>(
    x: &[u32],
    start: usize,
    step: usize,
    w: &[u32],
    acc: [i32; 4],
    blocks: usize,
    mut put: impl FnMut(usize, [i32; 4]),
) {
    assert!(w.len().is_multiple_of(2));
    for b in 0..blocks {
        let mut o = acc;
        for (k, w) in w.chunks_exact(2).enumerate() {
            let row = &x[start + b * step + k * S..][..4];
            for (a, &p) in o.iter_mut().zip(row) {
                *a = smlad(p, w[0], *a);
            }
        }
        put(b, o);
    }
}

/// Requantizes the sums `acc` into `out` (as many as it has bytes) by the
/// high-word form of [`crate::fixed::Requantizer`] (`(multiplier, round,
/// shift)` of [`crate::fixed::Requantizer::high_word`]), adds the zero point
/// `zp` and saturates to int8; whether any value was clipped (its bytes are
/// the saturated values all the same).
///
/// ```
/// use cat_int8::fixed::Requantizer;
/// use cat_int8::kernels::dsp::portable::requantize_row;
/// let r = Requantizer::new(1 << 30, 40);
/// let (m, round, shift) = r.high_word().unwrap();
/// let mut out = [0u8; 3];
/// // acc / 1024, rounded half away from zero, plus 3.
/// assert!(!requantize_row(&[1024, -1536, 0], &mut out, (m, round, shift), 3));
/// assert_eq!(out.map(|b| b as i8), [4, 1, 3]);
/// assert!(requantize_row(&[1 << 20, 0, 0], &mut out, (m, round, shift), 3));
/// assert_eq!(out[0] as i8, 127);
/// ```
#[inline(always)]
pub fn requantize_row(
    acc: &[i32],
    out: &mut [u8],
    (multiplier, round, shift): (i32, i32, u32),
    zp: i32,
) -> bool {
    let mut clipped = false;
    for (o, &a) in out.iter_mut().zip(acc) {
        let p = a as i64 * multiplier as i64;
        let high = ((p + (p >> 63)) >> 32) as i32;
        let v = ((high + round) >> shift) + zp;
        let q = v.clamp(-128, 127);
        clipped |= q != v;
        *o = q as i8 as u8;
    }
    clipped
}

/// The weight pairs of two output channels' kernel rows of four bytes,
/// rows `STEP` words apart (4: two channels' pairs interleaved, [`block`]'s
/// `w`; 8: two of four channels', [`quad_blocks`]' `a`): for row `r` (words
/// `r` of `f0` and `f1` as little-endian bytes `a`, `b`),
/// `dst[STEP r..][..2] = [SXTB16(a), SXTB16(b)]` and
/// `dst[STEP r + STEP / 2..][..2] = [SXTB16(a, ROR 8), SXTB16(b, ROR 8)]`, as
/// many rows as all three hold.
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::unpack_rows};
/// let mut dst = [0u32; 4];
/// unpack_rows::<4>(&[1, 2, 3, 0xFF], &[5, 6, 7, 8], &mut dst);
/// assert_eq!(dst, [pack(1, 3), pack(5, 7), pack(2, -1), pack(6, 8)]);
/// let mut dst = [0u32; 6];
/// unpack_rows::<8>(&[1, 2, 3, 0xFF], &[5, 6, 7, 8], &mut dst);
/// assert_eq!(dst, [pack(1, 3), pack(5, 7), 0, 0, pack(2, -1), pack(6, 8)]);
/// ```
#[inline(always)]
pub fn unpack_rows<const STEP: usize>(f0: &[u8], f1: &[u8], dst: &mut [u32]) {
    const { assert!(STEP == 4 || STEP == 8, "rows 4 or 8 words apart") };
    let rows = f0.chunks_exact(4).zip(f1.chunks_exact(4));
    for (r, (a, b)) in rows.enumerate() {
        let Some(d) = dst.get_mut(STEP * r..STEP * r + STEP / 2 + 2) else {
            break;
        };
        let a = u32::from_le_bytes([a[0], a[1], a[2], a[3]]);
        let b = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        d[..2].copy_from_slice(&[sxtb16::<0>(a), sxtb16::<0>(b)]);
        d[STEP / 2..].copy_from_slice(&[sxtb16::<8>(a), sxtb16::<8>(b)]);
    }
}

/// The weight pairs of two output channels for both column parities of a
/// transposed convolution: for `c < d0.len() / 2` (and `d1.len() / 2`),
/// with `a` and `b` the words at byte `c stride` of `f0` and `f1`,
/// `d0[2 c..2 c + 2] = [SXTB16(a, ROR 24), SXTB16(b, ROR 24)]` (of each
/// word bytes 3 and 1) and
/// `d1[2 c..2 c + 2] = [SXTB16(a, ROR 16), SXTB16(b, ROR 16)]` (bytes 2
/// and 0).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::unpack_columns};
/// let (mut d0, mut d1) = ([0u32; 2], [0u32; 2]);
/// unpack_columns(&[1, 2, 3, 4], &[5, 6, 7, 0xFF], 4, &mut d0, &mut d1);
/// assert_eq!(d0, [pack(4, 2), pack(-1, 6)]);
/// assert_eq!(d1, [pack(3, 1), pack(7, 5)]);
/// ```
///
/// # Panics
/// If a word read falls outside `f0` or `f1`.
#[inline(always)]
pub fn unpack_columns(f0: &[u8], f1: &[u8], stride: usize, d0: &mut [u32], d1: &mut [u32]) {
    let word = |f: &[u8], at: usize| u32::from_le_bytes([f[at], f[at + 1], f[at + 2], f[at + 3]]);
    for (c, (d0, d1)) in d0
        .chunks_exact_mut(2)
        .zip(d1.chunks_exact_mut(2))
        .enumerate()
    {
        let (a, b) = (word(f0, c * stride), word(f1, c * stride));
        d0.copy_from_slice(&[sxtb16::<24>(a), sxtb16::<24>(b)]);
        d1.copy_from_slice(&[sxtb16::<16>(a), sxtb16::<16>(b)]);
    }
}

/// The moments and byte bounds of int8 values, four a word, as the
/// backend's loop finds them: over the whole words of `values` (a trailing
/// part of a word is left out), `(sum q, sum q^2, hi, lo)` with the sums
/// taken modulo `2^32` (exact for up to `2^17` values) and byte `i` of `hi`
/// (`lo`) the greatest (least) of byte `i` of every word and of the `hi`
/// (`lo`) given, as signed bytes (`SSUB8` and `SEL`).
///
/// ```
/// use cat_int8::kernels::dsp::portable::moments_words;
/// let values = [1, 0xFF, 3, 4, 0x80, 2, 5, 6, 9];
/// let (sum, squares, hi, lo) = moments_words(&values, 0x8080_8080, 0x7F7F_7F7F);
/// assert_eq!((sum, squares), (1 - 1 + 3 + 4 - 128 + 2 + 5 + 6, 1 + 1 + 9 + 16 + 16384 + 4 + 25 + 36));
/// assert_eq!(hi.to_le_bytes().map(|b| b as i8), [1, 2, 5, 6]);
/// assert_eq!(lo.to_le_bytes().map(|b| b as i8), [-128, -1, 3, 4]);
/// ```
#[inline(always)]
pub fn moments_words(values: &[u8], hi: u32, lo: u32) -> (i32, i32, u32, u32) {
    let (mut hi, mut lo) = (hi.to_le_bytes(), lo.to_le_bytes());
    let (mut sum, mut squares) = (0i32, 0i32);
    for w in values.chunks_exact(4) {
        for (i, &b) in w.iter().enumerate() {
            let q = b as i8;
            sum = sum.wrapping_add(q as i32);
            squares = squares.wrapping_add(q as i32 * q as i32);
            hi[i] = (hi[i] as i8).max(q) as u8;
            lo[i] = (lo[i] as i8).min(q) as u8;
        }
    }
    (sum, squares, u32::from_le_bytes(hi), u32::from_le_bytes(lo))
}

/// A convolution's pixel pairs of two pixels at one kernel row, every input
/// channel: for `c < (dst.len() - 4) / step + 1`, with `a` and `b` the words
/// at bytes `at + c plane` and two bytes on of `input` (the columns of the
/// two pixels), `dst[c step..c step + 4]` is `[SXTB16(a), SXTB16(b),
/// SXTB16(a, ROR 8), SXTB16(b, ROR 8)]`, each less `zp` halfword by
/// halfword (`SSUB16`).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::gather_columns};
/// let input = [1, 2, 3, 4, 5, 6, 10, 20, 30, 40, 50, 60];
/// let mut dst = [0u32; 8];
/// gather_columns(&input, 0, 6, pack(1, 1), &mut dst, 4);
/// assert_eq!(dst[..4], [pack(0, 2), pack(2, 4), pack(1, 3), pack(3, 5)]);
/// assert_eq!(dst[4..], [pack(9, 29), pack(29, 49), pack(19, 39), pack(39, 59)]);
/// ```
///
/// # Panics
/// If a read falls outside `input` or `step` is 0.
#[inline(always)]
pub fn gather_columns(
    input: &[u8],
    at: usize,
    plane: usize,
    zp: u32,
    dst: &mut [u32],
    step: usize,
) {
    let word =
        |at: usize| u32::from_le_bytes([input[at], input[at + 1], input[at + 2], input[at + 3]]);
    for (c, d) in dst.chunks_mut(step).enumerate() {
        let Some(d) = d.get_mut(..4) else { break };
        let (a, b) = (word(at + c * plane), word(at + c * plane + 2));
        d.copy_from_slice(&[
            ssub16(sxtb16::<0>(a), zp),
            ssub16(sxtb16::<0>(b), zp),
            ssub16(sxtb16::<8>(a), zp),
            ssub16(sxtb16::<8>(b), zp),
        ]);
    }
}

/// [`gather_columns`] at every kernel row of an output pixel pair whose
/// rows all lie inside the input: for `c < dst.len() / (4 kh)` and
/// `ky < kh`, `dst[4 (c kh + ky)..][..4]` is the pixel pairs of the words
/// at byte `at + c plane + ky width` of `input` and two bytes on.
///
/// ```
/// use cat_int8::kernels::dsp::{pack, portable::gather_rows};
/// let input = [1, 2, 3, 4, 5, 6, 10, 20, 30, 40, 50, 60];
/// let mut dst = [0u32; 8];
/// gather_rows(&input, 0, 6, 12, 2, 0, &mut dst);
/// assert_eq!(dst[..4], [pack(1, 3), pack(3, 5), pack(2, 4), pack(4, 6)]);
/// assert_eq!(dst[4..], [pack(10, 30), pack(30, 50), pack(20, 40), pack(40, 60)]);
/// ```
///
/// # Panics
/// If a read falls outside `input` or `kh` is 0.
#[inline(always)]
pub fn gather_rows(
    input: &[u8],
    at: usize,
    width: usize,
    plane: usize,
    kh: usize,
    zp: u32,
    dst: &mut [u32],
) {
    for (c, d) in dst.chunks_exact_mut(4 * kh).enumerate() {
        for (ky, d) in d.chunks_exact_mut(4).enumerate() {
            gather_columns(input, at + c * plane + ky * width, 0, zp, d, 4);
        }
    }
}
