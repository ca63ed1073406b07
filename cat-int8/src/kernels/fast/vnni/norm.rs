//! The VNNI build's instance normalisation and activation: the optimised
//! backend's algorithm ([`crate::kernels::fast`]: moments, then a table of
//! the channel's byte range or each value directly) in AVX-512 vectors,
//! channels of at most 64 pixels (which take each value directly) with the
//! channels in the vector lanes.
//!
//! * Channels in batches of 16: the moments and multipliers of a batch
//!   first, then its values. The scalar steps of one channel are a long
//!   dependent chain; found one after the other, those of several channels
//!   overlap (about a fifth off the normalisation of the micro model).
//! * Channels of at most 64 pixels (the U-Net's inner levels, where one
//!   channel fills a fraction of a vector and the fixed cost per channel
//!   dominated) have the channels in the vector lanes ([`lanes`]): a batch's
//!   moments by `VPDPBUSD` dot products of each channel's bytes (one vector)
//!   with 1 and with themselves, the 16 channels' vectors summed across at
//!   once ([`across`]); then 16 consecutive values at a time whatever their
//!   channels, each lane's constants picked from the batch's by its channel
//!   `value / N` (`VPERMD`, `VPERMT2Q`). Larger channels have their moments
//!   64 values at a time, one channel after the other: `VPSADBW` sums the
//!   bytes (as `q + 128`), `VPMADDWD` of the sign-extended values with
//!   themselves sums squares in pairs, byte minimum and maximum.
//! * The channels' multipliers ([`channels`]): [`NormChannel`] with the
//!   integer square root and the quotient of step 3 of
//!   [`crate::fixed::norm_multiplier`] 8 channels at a time in `f64` lanes
//!   (`VSQRTPD`, `VDIVPD`), each corrected to the exact integer
//!   ([`quotients`]): the numbers [`crate::fixed::isqrt`] and the integer
//!   division give; the steps before and after it per channel, by the
//!   reference's functions.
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
use crate::fixed::{norm_from_quotient, LEAKY_SLOPE_Q34, NORM_FRACTION_BITS};
use crate::kernels::fast::{normalise, Channel, Moments};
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

/// 256 bytes, 64-byte aligned: a table indexed by `q + 128`.
#[repr(C, align(64))]
struct Table([u8; 256]);

#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
fn norm_act_512(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    let n = layer.pixels;
    let mut saturated = 0u64;
    let mut tables = Tables {
        out: Table([0; 256]),
        clip: Table([0; 256]),
        scalar: [0; 256],
    };
    for c0 in (0..layer.channels).step_by(BATCH) {
        let count = BATCH.min(layer.channels - c0);
        let batch = &mut data[c0 * n..(c0 + count) * n];
        if n <= LANE_PIXELS {
            let (sums, squares) = lane_moments(batch, n);
            if let Some(clipped) = lanes(layer, &channels(layer, c0, &sums, &squares), batch) {
                saturated += clipped;
                continue;
            }
        }
        // The moments and the multipliers of a batch of channels first:
        // short independent chains, which the core overlaps.
        let mut found = [None; BATCH];
        let (mut sums, mut squares) = ([0i64; BATCH], [0i64; BATCH]);
        for (k, values) in batch.chunks(n).enumerate() {
            let m = moments(values);
            (found[k], sums[k], squares[k]) = (Some(m), m.sum, m.squares);
        }
        let channels = channels(layer, c0, &sums, &squares);
        for ((values, m), channel) in batch.chunks_mut(n).zip(found).zip(channels) {
            if let (Some(m), Some(channel)) = (m, channel) {
                saturated += normalise_512(&channel, m, values, &mut tables);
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
        return u64::from(normalise(
            channel,
            m,
            values,
            &mut t.scalar,
            (Channel::fill, Channel::apply_all),
        ));
    };
    let (lo, hi) = (m.lo as i32, m.hi as i32);
    if values.len() <= (hi - lo) as usize {
        direct(values, |_| eval)
    } else {
        eval.table(lo, hi, &mut t.out, &mut t.clip);
        lookup(&t.out, &t.clip, values)
    }
}

/// Normalises every value of `values` directly, 16 at a time, the chunk at
/// value `i` by `eval(i)`; returns the clipped count.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
#[inline]
fn direct(values: &mut [u8], eval: impl Fn(usize) -> Eval) -> u64 {
    let mut count = 0u64;
    for (i, chunk) in values.chunks_mut(16).enumerate() {
        let n = chunk.len();
        let k = bits(0, n) as u16;
        // SAFETY: the mask keeps the chunk's bytes, which are read and
        // written; the others are not accessed.
        let x = unsafe { _mm_maskz_loadu_epi8(k, chunk.as_ptr().cast()) };
        let (bytes, [ke, ko]) = eval(16 * i).apply(_mm512_cvtepi8_epi32(x));
        count += u64::from(
            (ke & bits(0, n.div_ceil(2)) as u8).count_ones()
                + (ko & bits(0, n / 2) as u8).count_ones(),
        );
        unsafe { _mm_mask_storeu_epi8(chunk.as_mut_ptr().cast(), k, bytes) };
    }
    count
}

/// Most pixels of a channel that [`lanes`] normalises with others in the
/// vector lanes: one vector of its bytes.
const LANE_PIXELS: usize = 64;

/// The [`NormChannel`]s of the channels `c0 ..` of `layer` with moments
/// `sums` and `squares` (one a lane, up to the layer's last channel), the
/// integer root and quotient of their multipliers 8 at a time
/// ([`quotients`]).
#[target_feature(enable = "avx512f,avx512dq")]
fn channels(
    layer: &NormLayer<'_>,
    c0: usize,
    sums: &[i64; BATCH],
    squares: &[i64; BATCH],
) -> [Option<NormChannel>; BATCH] {
    let count = BATCH.min(layer.channels - c0);
    // Empty lanes: the smallest scaled denominator, a zero gain.
    let (mut scaled, mut k, mut gains) = ([1u64 << 60; BATCH], [0i32; BATCH], [0u64; BATCH]);
    for c in 0..count {
        (scaled[c], k[c]) = NormChannel::scaled(layer, c0 + c, sums[c], squares[c]);
        gains[c] = u64::from(layer.channel(c0 + c).0.unsigned_abs());
    }
    let quotients = quotients(&scaled, &gains);
    let mut out = [None; BATCH];
    for c in 0..count {
        let (gamma_multiplier, gamma_exponent, _) = layer.channel(c0 + c);
        let requant = norm_from_quotient(quotients[c], k[c], gamma_multiplier, gamma_exponent);
        out[c] = Some(NormChannel::with_requant(layer, c0 + c, sums[c], requant));
    }
    out
}

/// Normalises `values`, whole channels of at most [`LANE_PIXELS`] pixels
/// (`channels`, at most [`BATCH`]), with the channels in the vector lanes:
/// 16 values at a time of consecutive channels, each lane with its own
/// channel's constants. `None` (nothing written) when a channel's
/// requantization shift is outside 0 to 62.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vbmi,popcnt")]
fn lanes(
    layer: &NormLayer<'_>,
    channels: &[Option<NormChannel>; BATCH],
    values: &mut [u8],
) -> Option<u64> {
    let (mut sum, mut multiplier, mut shift, mut beta) =
        ([0i32; BATCH], [0i64; BATCH], [0i64; BATCH], [0i64; BATCH]);
    for (c, channel) in channels.iter().enumerate() {
        let Some(channel) = channel else { break };
        if !(0..=62).contains(&channel.shift) {
            return None;
        }
        (sum[c], multiplier[c], shift[c], beta[c]) = (
            channel.sum,
            channel.multiplier as i64,
            channel.shift as i64,
            channel.beta as i64,
        );
    }
    let n = layer.pixels;
    let table = |t: &[i64; BATCH]| {
        // SAFETY: 16 `i64`s, two vectors.
        unsafe {
            [
                _mm512_loadu_si512(t.as_ptr().cast()),
                _mm512_loadu_si512(t[8..].as_ptr().cast()),
            ]
        }
    };
    let lanes = Lanes {
        n: n as i32,
        // SAFETY: 16 `i32`s, one vector.
        sum: unsafe { _mm512_loadu_si512(sum.as_ptr().cast()) },
        multiplier: table(&multiplier),
        shift: table(&shift),
        beta: table(&beta),
        // floor(i / n) = (i * ceil(2^16 / n)) >> 16 for every i < 16 n
        // (the error is below i / 2^16 < 1 / n).
        magic: _mm512_set1_epi32((1usize << 16).div_ceil(n) as i32),
        leaky: layer.activation == Activation::LeakyRelu,
        zero_point: _mm512_set1_epi64(layer.output_zero_point as i64),
    };
    Some(direct(values, |i| lanes.eval(i)))
}

/// Step 3 of [`crate::fixed::norm_multiplier`] in lanes: `floor(g 2^32 /
/// r)` with `r = floor(sqrt(d))`, for each `d` in `[2^60, 2^62)` and gain
/// `g <= 2^31`: the `f64` square root and quotient, each corrected to the
/// exact integer ([`floor_by`]), the numbers [`crate::fixed::isqrt`] and the
/// integer division give.
#[target_feature(enable = "avx512f,avx512dq")]
fn quotients(d: &[u64; BATCH], g: &[u64; BATCH]) -> [u64; BATCH] {
    let mut out = [0u64; BATCH];
    for ((o, d), g) in out
        .chunks_exact_mut(8)
        .zip(d.chunks_exact(8))
        .zip(g.chunks_exact(8))
    {
        // SAFETY: 8 `u64`s each, one vector.
        let (d, g) = unsafe {
            (
                _mm512_loadu_si512(d.as_ptr().cast()),
                _mm512_loadu_si512(g.as_ptr().cast()),
            )
        };
        let estimate = _mm512_cvttpd_epu64(_mm512_sqrt_pd(_mm512_cvtepu64_pd(d)));
        let r = floor_by(estimate, d, |t| _mm512_mullo_epi64(t, t));
        // g 2^32 <= 2^63, exact in an `f64`.
        let numerator = _mm512_slli_epi64::<32>(g);
        let estimate = _mm512_cvttpd_epu64(_mm512_div_pd(
            _mm512_cvtepu64_pd(numerator),
            _mm512_cvtepu64_pd(r),
        ));
        let m = floor_by(estimate, numerator, |t| _mm512_mullo_epi64(t, r));
        // SAFETY: 8 `u64`s, one vector.
        unsafe { _mm512_storeu_si512(o.as_mut_ptr().cast(), m) };
    }
    out
}

/// The largest `t` of each lane with `f(t) <= target` (unsigned), from an
/// estimate `t`: stepped down while `f(t)` is above the target, then up
/// while `f(t + 1)` is not, for an increasing `f` that does not overflow on
/// the way.
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
fn floor_by(mut t: __m512i, target: __m512i, f: impl Fn(__m512i) -> __m512i) -> __m512i {
    let one = _mm512_set1_epi64(1);
    loop {
        let over = _mm512_cmpgt_epu64_mask(f(t), target);
        if over == 0 {
            break;
        }
        t = _mm512_mask_sub_epi64(t, over, t, one);
    }
    loop {
        let next = _mm512_add_epi64(t, one);
        let under = _mm512_cmple_epu64_mask(f(next), target);
        if under == 0 {
            break;
        }
        t = _mm512_mask_mov_epi64(t, under, next);
    }
    t
}

/// The constants of up to 16 channels (lane `k` channel `k`, the 64-bit
/// ones in two vectors), from which [`Lanes::eval`] picks each value's.
struct Lanes {
    n: i32,
    sum: __m512i,
    multiplier: [__m512i; 2],
    shift: [__m512i; 2],
    beta: [__m512i; 2],
    magic: __m512i,
    leaky: bool,
    zero_point: __m512i,
}

impl Lanes {
    /// The [`Eval`] of values `i .. i + 16`: the lane of value `j` has the
    /// constants of its channel `j / n`.
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn eval(&self, i: usize) -> Eval {
        let at = _mm512_add_epi32(
            _mm512_set1_epi32(i as i32),
            _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0),
        );
        let channel = _mm512_srli_epi32::<16>(_mm512_mullo_epi32(at, self.magic));
        let half = |k: __m512i| {
            let pick = |t: &[__m512i; 2]| _mm512_permutex2var_epi64(t[0], k, t[1]);
            Half::new(pick(&self.multiplier), pick(&self.shift), pick(&self.beta))
        };
        Eval {
            n: _mm512_set1_epi32(self.n),
            sum: _mm512_permutexvar_epi32(channel, self.sum),
            halves: [
                half(_mm512_and_si512(
                    channel,
                    _mm512_set1_epi64(u32::MAX as i64),
                )),
                half(_mm512_srli_epi64::<32>(channel)),
            ],
            leaky: self.leaky,
            zero_point: self.zero_point,
        }
    }
}

/// `S = sum q` and `sum q^2` of each channel of `n` (at most 64) values of
/// `values` (at most [`BATCH`] channels): per channel one vector of
/// `VPDPBUSD` dot products of `u = q + 128` with 1 and with `q` (`u q = q^2
/// + 128 q`), then the 16 vectors summed across at once ([`across`]).
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
fn lane_moments(values: &[u8], n: usize) -> ([i64; BATCH], [i64; BATCH]) {
    let zero = _mm512_setzero_si512();
    let (flip, ones) = (_mm512_set1_epi8(-128), _mm512_set1_epi8(1));
    let (mut u1, mut uq) = ([zero; BATCH], [zero; BATCH]);
    for ((channel, a), b) in values.chunks(n).zip(&mut u1).zip(&mut uq) {
        let k = bits(0, channel.len());
        // SAFETY: the mask keeps the channel's bytes; the others read 0.
        let q = unsafe { _mm512_maskz_loadu_epi8(k, channel.as_ptr().cast()) };
        let u = _mm512_maskz_mov_epi8(k, _mm512_xor_si512(q, flip));
        *a = _mm512_dpbusd_epi32(zero, u, ones);
        *b = _mm512_dpbusd_epi32(zero, u, q);
    }
    let (mut u1s, mut uqs) = ([0i32; BATCH], [0i32; BATCH]);
    // SAFETY: 16 `i32`s each, one vector.
    unsafe {
        _mm512_storeu_si512(u1s.as_mut_ptr().cast(), across(u1));
        _mm512_storeu_si512(uqs.as_mut_ptr().cast(), across(uq));
    }
    let sum = u1s.map(|s| s as i64 - 128 * n as i64);
    let mut squares = [0i64; BATCH];
    for ((s, &uq), &sum) in squares.iter_mut().zip(&uqs).zip(&sum) {
        *s = uq as i64 - 128 * sum;
    }
    (sum, squares)
}

/// Lane `k` is the sum of the 16 `i32` lanes of `v[k]`: pairs of vectors
/// folded into one by adding each one's neighbouring lanes, four times.
#[target_feature(enable = "avx512f")]
#[inline]
fn across(mut v: [__m512i; BATCH]) -> __m512i {
    let even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
    let odd = _mm512_add_epi32(even, _mm512_set1_epi32(1));
    let mut len = BATCH;
    while len > 1 {
        len /= 2;
        for k in 0..len {
            let (a, b) = (v[2 * k], v[2 * k + 1]);
            v[k] = _mm512_add_epi32(
                _mm512_permutex2var_epi32(a, even, b),
                _mm512_permutex2var_epi32(a, odd, b),
            );
        }
    }
    v[0]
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

/// The per-value constants of the requantization and the shift `beta`, in
/// 64-bit lanes: one channel's in every lane, or each lane its own
/// channel's.
#[derive(Clone, Copy)]
struct Half {
    multiplier: __m512i,
    shift: __m512i,
    half: __m512i,
    sign: __m512i,
    beta: __m512i,
}

impl Half {
    /// From the lanes' multipliers (in the low dwords), shifts (0 to 62)
    /// and betas.
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn new(multiplier: __m512i, shift: __m512i, beta: __m512i) -> Half {
        let zero = _mm512_setzero_si512();
        Half {
            multiplier,
            shift,
            // 2^(shift - 1), 0 for a zero shift.
            half: _mm512_srli_epi64::<1>(_mm512_sllv_epi64(_mm512_set1_epi64(1), shift)),
            sign: _mm512_movm_epi64(_mm512_cmpgt_epi64_mask(shift, zero)),
            beta,
        }
    }
}

/// The normalisation of 16 values at a time (see the module
/// documentation): the constants of their channels in vector lanes, one
/// channel's in every lane ([`Eval::new`]) or, for channels in lanes, each
/// value's own ([`Lanes::eval`]).
#[derive(Clone, Copy)]
struct Eval {
    n: __m512i,
    sum: __m512i,
    /// The constants of the even values, then of the odd ones.
    halves: [Half; 2],
    leaky: bool,
    zero_point: __m512i,
}

impl Eval {
    /// `None` when the requantization shift is outside 0 to 62.
    #[target_feature(enable = "avx512f,avx512dq")]
    fn new(c: &NormChannel) -> Option<Eval> {
        if !(0..=62).contains(&c.shift) {
            return None;
        }
        let half = Half::new(
            _mm512_set1_epi64(c.multiplier as i64),
            _mm512_set1_epi64(c.shift as i64),
            _mm512_set1_epi64(c.beta as i64),
        );
        Some(Eval {
            n: _mm512_set1_epi32(c.n),
            sum: _mm512_set1_epi32(c.sum),
            halves: [half; 2],
            leaky: c.activation == Activation::LeakyRelu,
            zero_point: _mm512_set1_epi64(c.zero_point),
        })
    }

    /// The steps after `N q - S` for the low dword of each 64-bit lane of
    /// `centred`: the output values (int8, as `i64`) and the clipped lanes.
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn half(&self, h: &Half, centred: __m512i) -> (__m512i, u8) {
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
        let p = _mm512_mul_epi32(centred, h.multiplier);
        let r = _mm512_srav_epi64(round(p, h.half, h.sign), h.shift);
        let r = _mm512_min_epi64(_mm512_max_epi64(r, i32_lo), i32_hi);
        let v = _mm512_add_epi64(r, h.beta);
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
        let (even, ke) = self.half(&self.halves[0], centred);
        let (odd, ko) = self.half(&self.halves[1], _mm512_srli_epi64::<32>(centred));
        let lanes = _mm512_mask_blend_epi32(0xAAAA, even, _mm512_slli_epi64::<32>(odd));
        (_mm512_cvtepi32_epi8(lanes), [ke, ko])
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

#[cfg(test)]
mod tests {
    use super::{quotients, BATCH};
    use crate::fixed::isqrt;
    use crate::rng::SplitMix64;
    use std::{println, vec};

    /// The roots and quotients in lanes are `isqrt` and the integer
    /// division: at the ends of the denominators' range, next to perfect
    /// squares (where the `f64` root rounds across an integer), at the
    /// gains' ends and at random.
    #[test]
    fn quotients_are_the_exact_root_and_division() {
        if !super::super::detected() {
            println!("skipped: the CPU lacks AVX-512 VNNI");
            return;
        }
        let mut rng = SplitMix64::new(39);
        let (lo, hi) = (1u64 << 60, (1u64 << 62) - 1);
        let mut ds = vec![lo, lo + 1, hi, hi - 1];
        for r in [1u64 << 30, (1 << 30) + 1, (1 << 31) - 1, 1_518_500_249] {
            ds.extend([r * r - 1, r * r, r * r + 1, r * r + r, r * r + 2 * r]);
        }
        ds.retain(|d| (lo..=hi).contains(d));
        ds.extend((0..4000).map(|_| lo + rng.next_u64() % (hi - lo)));
        let gs = [0, 1, (1 << 30) - 1, 1 << 30, (1 << 31) - 1, 1 << 31];
        for (i, d) in ds.chunks(BATCH).enumerate() {
            let mut dv = [lo; BATCH];
            let mut gv = [0u64; BATCH];
            dv[..d.len()].copy_from_slice(d);
            for (k, g) in gv.iter_mut().enumerate() {
                *g = if (i + k) % 3 == 0 {
                    gs[(i + k) % gs.len()]
                } else {
                    rng.next_u64() % ((1 << 31) + 1)
                };
            }
            // SAFETY: the CPU runs AVX-512 (checked above).
            let q = unsafe { quotients(&dv, &gv) };
            for k in 0..BATCH {
                let expected = (gv[k] << 32) / isqrt(dv[k]);
                assert_eq!(q[k], expected, "d {}, g {}", dv[k], gv[k]);
            }
        }
    }
}
