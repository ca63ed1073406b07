//! The VNNI build's instance normalisation and activation: the optimised
//! backend's algorithm ([`crate::kernels::fast`]: moments, then a table of
//! the channel's byte range or each value directly) in AVX-512 vectors.
//!
//! * Moments of 64 values at a time: `VPSADBW` sums the bytes (as
//!   `q + 128`), `VPMADDWD` of the sign-extended values with themselves
//!   sums squares in pairs, byte minimum and maximum.
//! * Channels in batches of 16: the moments and multipliers of a batch
//!   first, then its values. The scalar steps of one channel are a long
//!   dependent chain; found one after the other, those of several channels
//!   overlap (about a fifth off the normalisation of the micro model).
//! * The channel's multiplier: [`NormChannel`] with the integer square root
//!   found from the `f64` square root and corrected to the exact
//!   `floor(sqrt(n))` ([`root`]), the same number [`crate::fixed::isqrt`]
//!   gives.
//! * The normalisation of 16 values at once ([`Eval`]): `N q - S` in 32-bit
//!   lanes, then as even and odd 64-bit lanes the requantization
//!   (`(p + (p >> 63) + 2^(s-1)) >> s`, see [`crate::fixed::Requantizer`]),
//!   the `i32` saturations, `beta`, the activation (LeakyReLU's `round(v /
//!   5)` as its exact Q34 product), the rounding shift by 16 and the zero
//!   point, each step the reference's integer arithmetic.
//! * A table of the channel's byte range (output bytes and clipped flags,
//!   256 entries each) is looked up 64 values at a time by two `VPERMI2B`
//!   over its halves, picked by the index's top bit.
//!
//! A channel whose requantization shift is outside 0 to 62 (a gain far from
//! anything a quantizer writes) runs the portable per-channel code.

use super::bits;
use crate::config::Activation;
use crate::fixed::{isqrt_from, LEAKY_SLOPE_Q34, NORM_FRACTION_BITS};
use crate::kernels::fast::{normalise, Moments};
use crate::kernels::generic::NormChannel;
use crate::kernels::NormLayer;
use core::arch::x86_64::*;

/// The VNNI build's [`crate::kernels::Kernels::norm_act`], `None` (nothing
/// written) where the CPU lacks the features.
pub(crate) fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> Option<u64> {
    if !super::detected() {
        return None;
    }
    assert!(data.len() >= layer.channels * layer.pixels);
    // SAFETY: the CPU runs every feature `norm_act_512` enables.
    Some(unsafe { norm_act_512(layer, data) })
}

/// `floor(sqrt(n))`, exactly: the `f64` root is within one of it for every
/// `n < 2^62`, and the steps after it make it exact.
#[inline]
fn root(n: u64) -> u64 {
    isqrt_from(n, (n as f64).sqrt() as u64)
}

/// 256 bytes, 64-byte aligned: a table indexed by `q + 128`.
#[repr(C, align(64))]
struct Table([u8; 256]);

#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
fn norm_act_512(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    let n = layer.pixels;
    let mut saturated = 0u64;
    let mut tables = Tables {
        out: Table([0; 256]),
        clip: Table([0; 256]),
        scalar: [0; 256],
    };
    let mut found = [None; BATCH];
    for c0 in (0..layer.channels).step_by(BATCH) {
        let count = BATCH.min(layer.channels - c0);
        // The moments and the scalar steps of a batch of channels first:
        // short independent chains, which the core overlaps.
        for (k, f) in found.iter_mut().enumerate().take(count) {
            let c = c0 + k;
            let m = moments(&data[c * n..(c + 1) * n]);
            *f = Some((m, NormChannel::with_root(layer, c, m.sum, m.squares, root)));
        }
        for (k, f) in found.iter().enumerate().take(count) {
            if let Some((m, channel)) = f {
                let c = c0 + k;
                let values = &mut data[c * n..(c + 1) * n];
                saturated += normalise_512(channel, *m, values, &mut tables);
            }
        }
    }
    saturated
}

/// Channels whose moments and multipliers [`norm_act_512`] finds before it
/// normalises them.
const BATCH: usize = 16;

/// Scratch tables of one channel.
struct Tables {
    /// Output bytes, indexed by `q + 128`.
    out: Table,
    /// Clipped flags (`0x80`), indexed by `q + 128`.
    clip: Table,
    /// The portable path's table ([`normalise`]).
    scalar: [u16; 256],
}

/// Normalises one channel's `values` (moments `m`) in place; returns the
/// clipped count.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
fn normalise_512(channel: &NormChannel, m: Moments, values: &mut [u8], t: &mut Tables) -> u64 {
    let Some(eval) = Eval::new(channel) else {
        return u64::from(normalise(channel, m, values, &mut t.scalar));
    };
    let (lo, hi) = (m.lo as i32, m.hi as i32);
    if values.len() <= (hi - lo) as usize {
        eval.direct(values)
    } else {
        eval.table(lo, hi, &mut t.out, &mut t.clip);
        lookup(&t.out, &t.clip, values)
    }
}

/// The [`Moments`] of `values`, 64 at a time.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
fn moments(values: &[u8]) -> Moments {
    let mut m = Moments {
        sum: 0,
        squares: 0,
        lo: i8::MAX,
        hi: i8::MIN,
    };
    let flip = _mm512_set1_epi8(-128);
    let (mut lo, mut hi) = (_mm512_set1_epi8(i8::MAX), _mm512_set1_epi8(i8::MIN));
    // Parts of 2^16 values: the `i32` lanes of squares stay below 2^27.
    for part in values.chunks(1 << 16) {
        let (mut sum, mut squares) = (_mm512_setzero_si512(), _mm512_setzero_si512());
        let mut chunks = 0i64;
        for chunk in part.chunks(64) {
            let k = bits(0, chunk.len());
            // SAFETY: the mask keeps the chunk's bytes; the others read 0.
            let x = unsafe { _mm512_maskz_loadu_epi8(k, chunk.as_ptr().cast()) };
            sum = _mm512_add_epi64(
                sum,
                _mm512_sad_epu8(_mm512_xor_si512(x, flip), _mm512_setzero_si512()),
            );
            for half in [_mm512_castsi512_si256(x), _mm512_extracti64x4_epi64::<1>(x)] {
                let w = _mm512_cvtepi8_epi16(half);
                squares = _mm512_add_epi32(squares, _mm512_madd_epi16(w, w));
            }
            lo = _mm512_mask_min_epi8(lo, k, lo, x);
            hi = _mm512_mask_max_epi8(hi, k, hi, x);
            chunks += 1;
        }
        // The bytes were summed as q + 128, the zeros past the end too.
        m.sum += _mm512_reduce_add_epi64(sum) - 128 * 64 * chunks;
        m.squares += _mm512_reduce_add_epi32(squares) as i64;
    }
    m.lo = fold(lo, |a, b| _mm512_min_epi8(a, b), |a, b| _mm_min_epi8(a, b));
    m.hi = fold(hi, |a, b| _mm512_max_epi8(a, b), |a, b| _mm_max_epi8(a, b));
    m
}

/// `op` over the 64 bytes of `v`: the halves folded onto each other down to
/// one byte.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
#[inline]
fn fold(
    v: __m512i,
    wide: impl Fn(__m512i, __m512i) -> __m512i,
    op: impl Fn(__m128i, __m128i) -> __m128i,
) -> i8 {
    let v = wide(v, _mm512_shuffle_i64x2::<0b01_00_11_10>(v, v));
    let v = _mm512_castsi512_si128(wide(v, _mm512_shuffle_i64x2::<0b00_00_00_01>(v, v)));
    let v = op(v, _mm_srli_si128::<8>(v));
    let v = op(v, _mm_srli_si128::<4>(v));
    let v = op(v, _mm_srli_si128::<2>(v));
    let v = op(v, _mm_srli_si128::<1>(v));
    _mm_cvtsi128_si32(v) as i8
}

/// Looks up every value's output byte and clipped flag (`0x80`); returns
/// the clipped count.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
fn lookup(out: &Table, clip: &Table, values: &mut [u8]) -> u64 {
    let load = |t: &Table, i: usize| {
        // SAFETY: 64 of the table's 256 aligned bytes.
        unsafe { _mm512_load_si512(t.0[64 * i..].as_ptr().cast()) }
    };
    let o: [__m512i; 4] = core::array::from_fn(|i| load(out, i));
    let c: [__m512i; 4] = core::array::from_fn(|i| load(clip, i));
    let flip = _mm512_set1_epi8(-128);
    let mut count = 0u64;
    for chunk in values.chunks_mut(64) {
        let k = bits(0, chunk.len());
        // SAFETY: the mask keeps the chunk's bytes, which are read and
        // written; the others are not accessed.
        let x = unsafe { _mm512_maskz_loadu_epi8(k, chunk.as_ptr().cast()) };
        let i = _mm512_xor_si512(x, flip);
        let top = _mm512_movepi8_mask(i);
        let pick = |t: &[__m512i; 4]| {
            _mm512_mask_blend_epi8(
                top,
                _mm512_permutex2var_epi8(t[0], i, t[1]),
                _mm512_permutex2var_epi8(t[2], i, t[3]),
            )
        };
        let bytes = pick(&o);
        count += u64::from((_mm512_movepi8_mask(pick(&c)) & k).count_ones());
        unsafe { _mm512_mask_storeu_epi8(chunk.as_mut_ptr().cast(), k, bytes) };
    }
    count
}

/// A channel's normalisation of 16 values at a time (see the module
/// documentation): its constants in vector lanes.
struct Eval {
    n: __m512i,
    sum: __m512i,
    multiplier: __m512i,
    shift: __m512i,
    half: __m512i,
    sign: __m512i,
    beta: __m512i,
    leaky: bool,
    zero_point: __m512i,
}

impl Eval {
    /// `None` when the requantization shift is outside 0 to 62.
    #[target_feature(enable = "avx512f")]
    fn new(c: &NormChannel) -> Option<Eval> {
        if !(0..=62).contains(&c.shift) {
            return None;
        }
        let s = c.shift;
        Some(Eval {
            n: _mm512_set1_epi32(c.n),
            sum: _mm512_set1_epi32(c.sum),
            multiplier: _mm512_set1_epi32(c.multiplier),
            shift: _mm512_set1_epi64(s as i64),
            half: _mm512_set1_epi64(if s > 0 { 1 << (s - 1) } else { 0 }),
            sign: _mm512_set1_epi64(-i64::from(s > 0)),
            beta: _mm512_set1_epi64(c.beta as i64),
            leaky: c.activation == Activation::LeakyRelu,
            zero_point: _mm512_set1_epi64(c.zero_point),
        })
    }

    /// The steps after `N q - S` for the low dword of each 64-bit lane of
    /// `centred`: the output values (int8, as `i64`) and the clipped lanes.
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn half(&self, centred: __m512i) -> (__m512i, u8) {
        let (i32_lo, i32_hi) = (
            _mm512_set1_epi64(i32::MIN as i64),
            _mm512_set1_epi64(i32::MAX as i64),
        );
        let round = |p: __m512i, half: __m512i, sign: __m512i| {
            _mm512_add_epi64(
                _mm512_add_epi64(p, _mm512_and_si512(_mm512_srai_epi64::<63>(p), sign)),
                half,
            )
        };
        let p = _mm512_mul_epi32(centred, self.multiplier);
        let r = _mm512_srav_epi64(round(p, self.half, self.sign), self.shift);
        let r = _mm512_min_epi64(_mm512_max_epi64(r, i32_lo), i32_hi);
        let v = _mm512_add_epi64(r, self.beta);
        let mut v = _mm512_min_epi64(_mm512_max_epi64(v, i32_lo), i32_hi);
        let ones = _mm512_set1_epi64(-1);
        if self.leaky {
            let negative = _mm512_cmplt_epi64_mask(v, _mm512_setzero_si512());
            let p = _mm512_mullo_epi64(v, _mm512_set1_epi64(LEAKY_SLOPE_Q34));
            let l = _mm512_srai_epi64::<34>(round(p, _mm512_set1_epi64(1 << 33), ones));
            v = _mm512_mask_blend_epi64(negative, v, l);
        } else {
            v = _mm512_max_epi64(v, _mm512_setzero_si512());
        }
        let half = _mm512_set1_epi64(1 << (NORM_FRACTION_BITS - 1));
        let q = _mm512_add_epi64(
            _mm512_srai_epi64::<{ NORM_FRACTION_BITS }>(round(v, half, ones)),
            self.zero_point,
        );
        let o = _mm512_min_epi64(
            _mm512_max_epi64(q, _mm512_set1_epi64(-128)),
            _mm512_set1_epi64(127),
        );
        (o, _mm512_cmpneq_epi64_mask(q, o))
    }

    /// The output bytes of the 16 values `q` (`i32` lanes) and the clipped
    /// lanes (even lanes in the first mask, odd in the second).
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn apply(&self, q: __m512i) -> (__m128i, [u8; 2]) {
        let centred = _mm512_sub_epi32(_mm512_mullo_epi32(q, self.n), self.sum);
        let (even, ke) = self.half(centred);
        let (odd, ko) = self.half(_mm512_srli_epi64::<32>(centred));
        let lanes = _mm512_mask_blend_epi32(0xAAAA, even, _mm512_slli_epi64::<32>(odd));
        (_mm512_cvtepi32_epi8(lanes), [ke, ko])
    }

    /// Normalises every value of `values` directly; returns the clipped count.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
    fn direct(&self, values: &mut [u8]) -> u64 {
        let mut count = 0u64;
        for chunk in values.chunks_mut(16) {
            let n = chunk.len();
            let k = bits(0, n) as u16;
            // SAFETY: the mask keeps the chunk's bytes, which are read and
            // written; the others are not accessed.
            let x = unsafe { _mm_maskz_loadu_epi8(k, chunk.as_ptr().cast()) };
            let (bytes, [ke, ko]) = self.apply(_mm512_cvtepi8_epi32(x));
            count += u64::from(
                (ke & bits(0, n.div_ceil(2)) as u8).count_ones()
                    + (ko & bits(0, n / 2) as u8).count_ones(),
            );
            unsafe { _mm_mask_storeu_epi8(chunk.as_mut_ptr().cast(), k, bytes) };
        }
        count
    }

    /// Fills entries `lo + 128 ..= hi + 128` of the output and clipped-flag
    /// tables.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
    fn table(&self, lo: i32, hi: i32, out: &mut Table, clip: &mut Table) {
        let lanes = _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
        let flag = _mm512_set1_epi64(0x80);
        for q0 in (lo..=hi).step_by(16) {
            let at = (q0 + 128) as usize;
            let k = bits(0, (hi - q0 + 1).min(16) as usize) as u16;
            let (bytes, [ke, ko]) = self.apply(_mm512_add_epi32(_mm512_set1_epi32(q0), lanes));
            let flags = _mm512_mask_blend_epi32(
                0xAAAA,
                _mm512_maskz_mov_epi64(ke, flag),
                _mm512_slli_epi64::<32>(_mm512_maskz_mov_epi64(ko, flag)),
            );
            // SAFETY: the mask keeps entries `at .. at + 16` up to `hi + 128
            // <= 255`, inside the tables.
            unsafe {
                _mm_mask_storeu_epi8(out.0.as_mut_ptr().wrapping_add(at).cast(), k, bytes);
                _mm_mask_storeu_epi8(
                    clip.0.as_mut_ptr().wrapping_add(at).cast(),
                    k,
                    _mm512_cvtepi32_epi8(flags),
                );
            }
        }
    }
}
