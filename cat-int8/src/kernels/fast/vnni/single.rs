//! The VNNI build's transposed convolution to at most eight output
//! channels (the U-Net's last two layers): the four parity classes at once,
//! input channels in the dot products.
//!
//! With few output channels the general products ([`super::layout`]) leave
//! a strip's four bytes a lane to one input channel's four taps, built by a
//! byte permutation of two row loads for every group, once per parity
//! class. Here the input is first interleaved four channels a pixel (the
//! word of channels `4q .. 4q + 3`, as `u = q + 128` bytes; 64 pixels at a
//! time by in-lane byte and word unpacks and a transpose of the 128-bit
//! lanes) into a stack buffer with a border of the zero point around each
//! channel quad, so that the group vector of 16 consecutive class columns
//! for one tap is one plain load of 16 words. Tap `(r, h)` (as in
//! [`crate::kernels::groups`]) of class `(py, px)` at grid output `(Y, X)`
//! reads padded input `(Y + py + r, X + px + h)`, so the nine loads at row
//! and column offsets 0 to 2 feed all 16 class-tap products of a quad (the
//! centre one four of them). 16 accumulators (4 classes x `MB` channels x
//! `NS` strips of 16 grid columns of one grid row: 1 x 4, 2 x 2 or 4 x 1)
//! stay in registers over the quads; the weights are each class-tap's four
//! input channels' bytes, broadcast from memory, and the zero point is
//! folded into each class's bias as in [`super::layout`]. Both column
//! classes of an output row are requantized and interleaved into one
//! 32-byte store. The weights are gathered per call (under a microsecond
//! for the micro U-Net's layers); a model's prepared layout
//! ([`crate::kernels::prepared`]) still holds these layers' products but
//! this kernel does not read it.

use super::layout::LANES;
use super::{bits, Rq};
use crate::config::StageKind;
use crate::kernels::groups::weight_word;
use crate::kernels::ConvLayer;
use core::arch::x86_64::*;
use core::mem::MaybeUninit;

/// Words (four input bytes) of the interleaved input buffer (64 KiB).
const WORDS: usize = 16 * 1024;
/// Most output channels.
const MAX_OUT: usize = 8;
/// Most quads of input channels (256 channels).
const MAX_QUADS: usize = 64;

/// Words from one padded row of the buffer to the next: room for the left
/// border, the row, and reads of up to 4 strips past its end.
fn stride(in_width: usize) -> usize {
    in_width.next_multiple_of(4 * LANES) + 2
}

/// Whether this kernel takes `layer`: a transposed convolution to at most
/// [`MAX_OUT`] channels whose interleaved input fits the buffer, with a
/// kernel of at most 4 x 4, an int8 input zero point and shifts the vector
/// requantization holds.
pub(super) fn takes(layer: &ConvLayer<'_>) -> bool {
    let s = &layer.shape;
    let quads = s.in_channels.div_ceil(4);
    s.kind == StageKind::Up
        && (1..=MAX_OUT).contains(&s.out_channels)
        && (1..=MAX_QUADS).contains(&quads)
        && (1..=4).contains(&s.kernel.0)
        && (1..=4).contains(&s.kernel.1)
        && s.out_height <= 2 * s.in_height
        && s.out_width <= 2 * s.in_width
        && s.out_height > 0
        && s.out_width > 0
        && quads * (s.in_height + 2) * stride(s.in_width) <= WORDS
        && (-128..=127).contains(&layer.input_zero_point)
        && (0..s.out_channels).all(|o| layer.requant(o).1 <= 62)
}

/// A 64-byte aligned word buffer.
#[repr(C, align(64))]
struct Buffer([MaybeUninit<u32>; WORDS]);

/// The transposed convolution of `layer` (which [`takes`] accepts; `input`
/// and `output` at least the shape's lengths); returns the clipped count.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
pub(super) fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
    let s = &layer.shape;
    let m = s.out_channels;
    let quads = s.in_channels.div_ceil(4);
    let stride = stride(s.in_width);
    let mut buffer = Buffer([MaybeUninit::uninit(); WORDS]);
    let words = interleave(layer, input, &mut buffer, stride);
    assert_eq!(words.len(), quads * (s.in_height + 2) * stride);

    // Each channel's class-taps' four input channels' weights,
    // [quad][channel][class][tap], and its classes' folded biases.
    let mut weights = [[[0i32; 16]; MAX_OUT]; MAX_QUADS];
    let mut bias = [[0i32; 4]; MAX_OUT];
    let offset = layer.input_zero_point + 128;
    for (o, bias) in bias.iter_mut().enumerate().take(m) {
        for (class, bias) in bias.iter_mut().enumerate() {
            let mut sum = 0i32;
            for c in 0..s.in_channels {
                let w = weight_word(layer, StageKind::Up, (class / 2, class % 2), c, o);
                for (t, &b) in w.iter().enumerate() {
                    weights[c / 4][o][4 * class + t] |= i32::from(b) << (8 * (c % 4));
                    sum += b as i8 as i32;
                }
            }
            *bias = layer.bias(o).wrapping_sub(offset.wrapping_mul(sum));
        }
    }
    let rq: [Rq; MAX_OUT] = core::array::from_fn(|o| {
        let (mul, sh) = layer.requant(o.min(m - 1));
        Rq::uniform(mul, sh, layer.output_zero_point)
    });
    let k = Kernel {
        words,
        stride,
        weights: &weights[..quads],
        bias: &bias,
        rq: &rq,
        shape: (m, s.out_height, s.out_width),
    };
    match m {
        1 => k.run::<1, 4>(output),
        2 => k.run::<2, 2>(output),
        _ => k.run::<4, 1>(output),
    }
}

/// A layer being computed from its interleaved input.
struct Kernel<'a> {
    words: &'a [u32],
    stride: usize,
    weights: &'a [[[i32; 16]; MAX_OUT]],
    bias: &'a [[i32; 4]; MAX_OUT],
    rq: &'a [Rq; MAX_OUT],
    /// Output channels, rows, columns.
    shape: (usize, usize, usize),
}

impl Kernel<'_> {
    /// Every output, `MB` channels and `NS` strips of 16 grid columns of one
    /// grid row at a time; returns the clipped count.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn run<const MB: usize, const NS: usize>(&self, output: &mut [u8]) -> u64 {
        let (m, oh, ow) = self.shape;
        let (ny, nx) = (oh.div_ceil(2), ow.div_ceil(2));
        let stride = self.stride;
        let plane = self.words.len() / self.weights.len();
        let mut clipped = 0u64;
        for y in 0..ny {
            for x0 in (0..nx).step_by(NS * LANES) {
                // The last word any load reads lies inside the buffer.
                let first = y * stride + x0;
                assert!(
                    (self.weights.len() - 1) * plane + first + 2 * stride + 2 + NS * LANES
                        <= self.words.len()
                );
                for o0 in (0..m).step_by(MB) {
                    let mut acc = [[[_mm512_setzero_si512(); NS]; 4]; MB];
                    for (j, a) in acc.iter_mut().enumerate() {
                        for (a, &b) in a.iter_mut().zip(&self.bias[(o0 + j).min(MAX_OUT - 1)]) {
                            *a = [_mm512_set1_epi32(b); NS];
                        }
                    }
                    for (q, wq) in self.weights.iter().enumerate() {
                        let at = self.words[q * plane + first..].as_ptr();
                        quad::<MB, NS>(&mut acc, at, stride, wq, o0);
                    }
                    for (j, a) in acc.iter().enumerate() {
                        let o = o0 + j;
                        if o < m {
                            let out = &mut output[o * oh * ow..][..oh * ow];
                            clipped += store(a, &self.rq[o], (y, x0), (oh, ow), out);
                        }
                    }
                }
            }
        }
        clipped
    }
}

/// Adds one channel quad's products to the accumulators
/// `acc[channel][class][strip]` of channels `o0 ..`: `at` is the quad's
/// padded word of grid output `(Y, x0)`, `w` its class-taps' weights.
#[target_feature(enable = "avx512f,avx512vnni")]
#[inline]
fn quad<const MB: usize, const NS: usize>(
    acc: &mut [[[__m512i; NS]; 4]; MB],
    at: *const u32,
    stride: usize,
    w: &[[i32; 16]; MAX_OUT],
    o0: usize,
) {
    let mut a = *acc;
    for dr in 0..3 {
        for dc in 0..3 {
            for s in 0..NS {
                // SAFETY: the caller checked that `2 stride + 2 + NS LANES`
                // words from `at` lie inside the buffer.
                let x = unsafe { _mm512_loadu_si512(at.add(dr * stride + dc + LANES * s).cast()) };
                for py in 0..2 {
                    let r = dr.wrapping_sub(py);
                    for px in 0..2 {
                        let h = dc.wrapping_sub(px);
                        if r < 2 && h < 2 {
                            let class = 2 * py + px;
                            for (j, a) in a.iter_mut().enumerate() {
                                let wj = &w[(o0 + j).min(MAX_OUT - 1)];
                                let wv = _mm512_set1_epi32(wj[4 * class + 2 * r + h]);
                                a[class][s] = _mm512_dpbusd_epi32(a[class][s], x, wv);
                            }
                        }
                    }
                }
            }
        }
    }
    *acc = a;
}

/// Interleaves `layer`'s input into `buffer`: quad `q`'s padded row `Y`
/// word `X` (`stride` words a row, `in_height + 2` rows) holds input pixel
/// `(Y - 1, X - 1)` of channels `4q .. 4q + 3` as `u` bytes, the zero point
/// outside the input and for channels past the last; returns the words
/// written.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vbmi")]
fn interleave<'b>(
    layer: &ConvLayer<'_>,
    input: &[u8],
    buffer: &'b mut Buffer,
    stride: usize,
) -> &'b [u32] {
    let s = &layer.shape;
    let (ih, iw) = (s.in_height, s.in_width);
    let quads = s.in_channels.div_ceil(4);
    let n = quads * (ih + 2) * stride;
    let words = &mut buffer.0[..n];
    let zp = layer.input_zero_point as i8;
    let pad = u32::from_ne_bytes([(zp as u8) ^ 0x80; 4]);
    let zpv = _mm512_set1_epi8(zp);
    let flip = _mm512_set1_epi8(-128);
    let in_plane = ih * iw;
    for (q, quad) in words.chunks_exact_mut((ih + 2) * stride).enumerate() {
        for (py, row) in quad.chunks_exact_mut(stride).enumerate() {
            if py == 0 || py == ih + 1 {
                row.fill(MaybeUninit::new(pad));
                continue;
            }
            row[0].write(pad);
            row[iw + 1..].fill(MaybeUninit::new(pad));
            let iy = py - 1;
            for x in (0..iw).step_by(4 * LANES) {
                let len = (4 * LANES).min(iw - x);
                let mut v = [zpv; 4];
                for (k, v) in v.iter_mut().enumerate() {
                    let c = 4 * q + k;
                    if c < s.in_channels {
                        let src = &input[c * in_plane + iy * iw + x..][..len];
                        // SAFETY: the mask keeps the `len` bytes of `src`.
                        *v = unsafe {
                            _mm512_mask_loadu_epi8(zpv, bits(0, len), src.as_ptr().cast())
                        };
                    }
                    *v = _mm512_xor_si512(*v, flip);
                }
                for (k, w) in words_of(v).into_iter().enumerate() {
                    let first = LANES * k;
                    if first >= len {
                        break;
                    }
                    let n = LANES.min(len - first);
                    let dst = &mut row[1 + x + first..][..n];
                    // SAFETY: the mask keeps the `n` words of `dst`.
                    unsafe {
                        _mm512_mask_storeu_epi32(dst.as_mut_ptr().cast(), bits(0, n) as u16, w)
                    };
                }
            }
        }
    }
    // SAFETY: every word of `words` was written above (each row: its
    // border words and its `iw` input words), and `MaybeUninit<u32>` has
    // `u32`'s layout.
    unsafe { &*(core::ptr::from_ref(&buffer.0[..n]) as *const [u32]) }
}

/// Requantizes the accumulators of grid row `y`, strips from grid column
/// `x0`, into the output (`oh x ow`); returns the clipped count.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,popcnt")]
fn store<const NS: usize>(
    acc: &[[__m512i; NS]; 4],
    rq: &Rq,
    (y, x0): (usize, usize),
    (oh, ow): (usize, usize),
    output: &mut [u8],
) -> u64 {
    let mut clipped = 0u64;
    for py in 0..2 {
        let oy = 2 * y + py;
        if oy >= oh {
            break;
        }
        for (s, (&even, &odd)) in acc[2 * py].iter().zip(&acc[2 * py + 1]).enumerate() {
            let x = x0 + LANES * s;
            if 2 * x >= ow {
                break;
            }
            let (even, ce) = rq.apply(even);
            let (odd, co) = rq.apply(odd);
            // Valid lanes of each column class: grid column `X < (ow + 1 -
            // px) / 2`.
            let valid = |px: usize| ((ow + 1 - px) / 2).saturating_sub(x).min(LANES);
            clipped += u64::from((ce & bits(0, valid(0)) as u16).count_ones())
                + u64::from((co & bits(0, valid(1)) as u16).count_ones());
            let bytes =
                _mm256_set_m128i(_mm_unpackhi_epi8(even, odd), _mm_unpacklo_epi8(even, odd));
            let len = (ow - 2 * x).min(2 * LANES);
            let dst = &mut output[oy * ow + 2 * x..][..len];
            // SAFETY: the mask keeps the `len` bytes of `dst`.
            unsafe { _mm256_mask_storeu_epi8(dst.as_mut_ptr().cast(), bits(0, len) as u32, bytes) };
        }
    }
    clipped
}

/// The words of 64 pixels of four channels (`v[k]`: channel `k`'s bytes),
/// 16 pixels a vector: byte `k` of word `i` of vector `j` is byte `16 j + i`
/// of `v[k]`.
#[target_feature(enable = "avx512f,avx512bw")]
#[inline]
fn words_of(v: [__m512i; 4]) -> [__m512i; 4] {
    // Within each 128-bit lane `l`: pixels `16 l + 4 r .. 16 l + 4 r + 3`
    // in `r[r]`.
    let (ab_lo, ab_hi) = (
        _mm512_unpacklo_epi8(v[0], v[1]),
        _mm512_unpackhi_epi8(v[0], v[1]),
    );
    let (cd_lo, cd_hi) = (
        _mm512_unpacklo_epi8(v[2], v[3]),
        _mm512_unpackhi_epi8(v[2], v[3]),
    );
    let r = [
        _mm512_unpacklo_epi16(ab_lo, cd_lo),
        _mm512_unpackhi_epi16(ab_lo, cd_lo),
        _mm512_unpacklo_epi16(ab_hi, cd_hi),
        _mm512_unpackhi_epi16(ab_hi, cd_hi),
    ];
    // The 4 x 4 transpose of the 128-bit lanes.
    let t = [
        _mm512_shuffle_i64x2::<0x44>(r[0], r[1]),
        _mm512_shuffle_i64x2::<0xEE>(r[0], r[1]),
        _mm512_shuffle_i64x2::<0x44>(r[2], r[3]),
        _mm512_shuffle_i64x2::<0xEE>(r[2], r[3]),
    ];
    [
        _mm512_shuffle_i64x2::<0x88>(t[0], t[2]),
        _mm512_shuffle_i64x2::<0xDD>(t[0], t[2]),
        _mm512_shuffle_i64x2::<0x88>(t[1], t[3]),
        _mm512_shuffle_i64x2::<0xDD>(t[1], t[3]),
    ]
}
