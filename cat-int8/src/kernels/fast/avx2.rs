//! The optimised backend's convolutions with an AVX2 register block, and
//! the run-time check that picks them (x86-64 hosts with `std`).
//!
//! [`micro`] is [`panel::micro`](crate::kernels::panel::micro) in AVX2
//! instructions: per pair word, the two 256-bit loads of a strip's 16 lanes
//! and, per channel, a broadcast of the channel's weight pair and two
//! `VPMADDWD` (8 lanes each: `x0 w0 + x1 w1`, exact in 32 bits) added to the
//! channel's accumulators, all eight in registers over the chunk. The driver
//! around it is the panel driver's source
//! ([`panel`](crate::kernels::panel)) compiled with AVX2 enabled, and so is
//! the instance normalisation ([`super::norm_act`]: its moments loop
//! vectorises with AVX2's byte minimum and maximum).
//!
//! Calling a function built for a feature the CPU lacks would be undefined
//! behaviour, which is why the calls are `unsafe`; each one is made only
//! after `is_x86_feature_detected!("avx2")` said yes (the answer is cached
//! by `std` after the first call).

use super::panel::{Acc, Group, Strip, LANES, MR};
use super::{conv_transposed_with, conv_with, moments, norm_act_with};
use crate::fixed::Requantizer;
use crate::kernels::direct::{self, Offsets, Word};
use crate::kernels::{ConvLayer, NormLayer};
use core::arch::x86_64::*;

/// Whether this CPU runs AVX2.
#[inline]
pub(crate) fn detected() -> bool {
    std::is_x86_feature_detected!("avx2")
}

/// The AVX2 build of [`Fast`](super::Fast)'s convolution (with the weights
/// `layout` made by [`lay_out`](crate::kernels::panel::lay_out) for the layer, where given), `None`
/// (nothing written) where the CPU lacks AVX2.
pub(crate) fn conv(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    layout: Option<&[Group]>,
) -> Option<u64> {
    // SAFETY: called only once the CPU said it runs AVX2, the only feature
    // `conv_avx2` enables.
    detected().then(|| unsafe { conv_avx2(layer, input, output, layout) })
}

/// The AVX2 build of the transposed convolution, as [`conv`].
pub(crate) fn conv_transposed(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    layout: Option<&[Group]>,
) -> Option<u64> {
    // SAFETY: as in `conv`, for `conv_transposed_avx2`.
    detected().then(|| unsafe { conv_transposed_avx2(layer, input, output, layout) })
}

/// `bytes` as pair-word groups: `None` unless aligned for them and a whole
/// number of them (the storage of a [`lay_out`](crate::kernels::panel::lay_out)).
pub(crate) fn groups(bytes: &[u8]) -> Option<&[Group]> {
    // SAFETY: a `Group` is plain `i16`s, for which every bit pattern is a
    // value; `align_to` takes only aligned, whole groups.
    let (head, groups, tail) = unsafe { bytes.align_to::<Group>() };
    (head.is_empty() && tail.is_empty()).then_some(groups)
}

/// [`groups`] of mutable bytes.
pub(crate) fn groups_mut(bytes: &mut [u8]) -> Option<&mut [Group]> {
    // SAFETY: as in `groups`; any groups written are bytes again.
    let (head, groups, tail) = unsafe { bytes.align_to_mut::<Group>() };
    (head.is_empty() && tail.is_empty()).then_some(groups)
}

/// The AVX2 build of [`super::norm_act`], `None` (nothing written) where the
/// CPU lacks AVX2.
pub(super) fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> Option<u64> {
    // SAFETY: as in `conv`, for `norm_act_avx2`.
    detected().then(|| unsafe { norm_act_avx2(layer, data) })
}

#[target_feature(enable = "avx2")]
fn norm_act_avx2(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    norm_act_with(layer, data, moments)
}

#[target_feature(enable = "avx2")]
fn conv_avx2(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    layout: Option<&[Group]>,
) -> u64 {
    let micro = |q: &[Word], o: Offsets<'_>, w: &[Group], acc: &mut Acc, c, l| {
        direct_micro(q, o, w, acc, c, l)
    };
    let requant = |r: &Requantizer, zp, a: &[i32; LANES]| requantize(r, zp, a);
    direct::conv(layer, input, output, micro, requant, layout).unwrap_or_else(|| {
        let micro = |x: &[Strip], w: &[Group], acc: &mut Acc, c| self::micro(x, w, acc, c);
        conv_with(layer, input, output, micro, layout)
    })
}

#[target_feature(enable = "avx2")]
fn conv_transposed_avx2(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    layout: Option<&[Group]>,
) -> u64 {
    let micro = |q: &[Word], o: Offsets<'_>, w: &[Group], acc: &mut Acc, c, l| {
        direct_micro(q, o, w, acc, c, l)
    };
    let requant = |r: &Requantizer, zp, a: &[i32; LANES]| requantize(r, zp, a);
    direct::conv_transposed(layer, input, output, micro, requant, layout).unwrap_or_else(|| {
        let micro = |x: &[Strip], w: &[Group], acc: &mut Acc, c| self::micro(x, w, acc, c);
        conv_transposed_with(layer, input, output, micro, layout)
    })
}

/// The 256-bit vectors of a strip: lanes 0 to 7, then 8 to 15.
const HALVES: usize = LANES / 8;

/// [`panel::micro`](crate::kernels::panel::micro) in AVX2 instructions: all
/// [`MR`] channels, or the first alone when it is the only one.
#[target_feature(enable = "avx2")]
#[inline]
fn micro(x: &[Strip], w: &[Group], acc: &mut Acc, channels: usize) {
    if channels == 1 {
        block::<1>(x, w, acc)
    } else {
        block::<MR>(x, w, acc)
    }
}

/// The first `C` channels of [`micro`].
#[target_feature(enable = "avx2")]
#[inline]
fn block<const C: usize>(x: &[Strip], w: &[Group], acc: &mut Acc) {
    products::<C, HALVES>(w, acc, |k| {
        // SAFETY: `x[k]` is `LANES` pairs of `i16`: `HALVES` times 32 bytes.
        let p = x[k].as_ptr().cast::<__m256i>();
        core::array::from_fn(|h| unsafe { _mm256_loadu_si256(p.add(h)) })
    })
}

/// [`direct::micro`] in AVX2 instructions: the first channel alone when it
/// is the only one, 8 lanes when 8 are asked for.
#[target_feature(enable = "avx2")]
#[inline]
fn direct_micro(
    q: &[Word],
    offsets: Offsets<'_>,
    w: &[Group],
    acc: &mut Acc,
    channels: usize,
    lanes: usize,
) {
    assert!(offsets.fit(q.len()), "a strip's words inside the band");
    let o = &offsets.get()[..w.len()];
    let q = q.as_ptr();
    // SAFETY (every load below): `LANES` words, `HALVES` times 32 bytes,
    // from `q[o[k]]` are inside `q` (the assertion).
    let load =
        |k: usize, h: usize| unsafe { _mm256_loadu_si256(q.add(o[k]).cast::<__m256i>().add(h)) };
    match (channels == 1, lanes > 8) {
        (true, false) => products::<1, 1>(w, acc, |k| [load(k, 0)]),
        (true, true) => products::<1, 2>(w, acc, |k| [load(k, 0), load(k, 1)]),
        (false, false) => products::<MR, 1>(w, acc, |k| [load(k, 0)]),
        (false, true) => products::<MR, 2>(w, acc, |k| [load(k, 0), load(k, 1)]),
    }
}

/// [`direct::requantize`] in AVX2 instructions where the requantization has
/// the high-word form ([`Requantizer::high_word`]); the portable one
/// otherwise.
#[target_feature(enable = "avx2")]
#[inline]
fn requantize(r: &Requantizer, zp: i32, acc: &[i32; LANES]) -> ([u8; LANES], u32) {
    let Some((multiplier, round, shift)) = r.high_word() else {
        return direct::requantize(r, zp, acc);
    };
    let (m, round) = (_mm256_set1_epi32(multiplier), _mm256_set1_epi32(round));
    let (shift, zp) = (_mm_cvtsi32_si128(shift as i32), _mm256_set1_epi32(zp));
    let (lo, hi) = (_mm256_set1_epi32(-128), _mm256_set1_epi32(127));
    let zero = _mm256_setzero_si256();
    let mut clipped = 0;
    let halves: [__m256i; HALVES] = core::array::from_fn(|h| {
        // SAFETY: lanes 8 h .. 8 h + 8 of `acc`, 32 bytes.
        let a = unsafe { _mm256_loadu_si256(acc.as_ptr().add(8 * h).cast::<__m256i>()) };
        // P = p + (p >> 63) of the even and of the odd lanes' products.
        let p = [a, _mm256_srli_epi64::<32>(a)].map(|x| {
            let p = _mm256_mul_epi32(x, m);
            _mm256_add_epi64(p, _mm256_cmpgt_epi64(zero, p))
        });
        // floor(P / 2^32) of each lane, then the high-word form's steps.
        let high = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(p[0]), p[1]);
        let v = _mm256_add_epi32(_mm256_sra_epi32(_mm256_add_epi32(high, round), shift), zp);
        let c = _mm256_min_epi32(_mm256_max_epi32(v, lo), hi);
        let kept = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(v, c))) as u32;
        clipped |= (!kept & 0xFF) << (8 * h);
        c
    });
    // i32 -> i16 (the halves' 128-bit lanes interleaved, put back in
    // order) -> i8.
    let words = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(halves[0], halves[1]));
    let bytes = _mm_packs_epi16(
        _mm256_castsi256_si128(words),
        _mm256_extracti128_si256::<1>(words),
    );
    let mut out = [0u8; LANES];
    // SAFETY: 16 bytes into a 16-byte array.
    unsafe { _mm_storeu_si128(out.as_mut_ptr().cast::<__m128i>(), bytes) };
    (out, clipped)
}

/// The register block of `C` channels by `H` vectors of 8 lanes:
/// `acc[j][lanes of h] += madd(x(k)[h], w[k][j])` over the words `k` of
/// `w`, in registers.
#[target_feature(enable = "avx2")]
#[inline]
fn products<const C: usize, const H: usize>(
    w: &[Group],
    acc: &mut Acc,
    x: impl Fn(usize) -> [__m256i; H],
) {
    let mut a = [[_mm256_set1_epi32(0); H]; C];
    for (aj, accj) in a.iter_mut().zip(acc.iter()) {
        for (v, lanes) in aj.iter_mut().zip(accj.chunks_exact(8)) {
            // SAFETY: `lanes` is 8 `i32`s, 32 bytes: one unaligned load.
            *v = unsafe { _mm256_loadu_si256(lanes.as_ptr().cast::<__m256i>()) };
        }
    }
    for (k, ws) in w.iter().enumerate() {
        let xv = x(k);
        for (aj, &[w0, w1]) in a.iter_mut().zip(&ws[..C]) {
            // The pair as one word, `w0` in the low half (the memory order
            // of the strip's pairs).
            let wv = _mm256_set1_epi32((w0 as u16 as u32 | (w1 as u16 as u32) << 16) as i32);
            for (v, &xh) in aj.iter_mut().zip(&xv) {
                *v = _mm256_add_epi32(*v, _mm256_madd_epi16(xh, wv));
            }
        }
    }
    for (aj, accj) in a.iter().zip(acc.iter_mut()) {
        for (&v, lanes) in aj.iter().zip(accj.chunks_exact_mut(8)) {
            // SAFETY: `lanes` is 8 `i32`s, 32 bytes: one unaligned store.
            unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast::<__m256i>(), v) };
        }
    }
}
