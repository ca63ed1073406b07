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
use crate::kernels::{ConvLayer, NormLayer};
use core::arch::x86_64::{
    __m256i, _mm256_add_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_set1_epi32,
    _mm256_storeu_si256,
};

/// Whether this CPU runs AVX2.
#[inline]
pub(super) fn detected() -> bool {
    std::is_x86_feature_detected!("avx2")
}

/// The AVX2 build of [`Fast`](super::Fast)'s convolution, `None` (nothing
/// written) where the CPU lacks AVX2.
pub(super) fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> Option<u64> {
    // SAFETY: called only once the CPU said it runs AVX2, the only feature
    // `conv_avx2` enables.
    detected().then(|| unsafe { conv_avx2(layer, input, output) })
}

/// The AVX2 build of the transposed convolution, `None` (nothing written)
/// where the CPU lacks AVX2.
pub(super) fn conv_transposed(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
) -> Option<u64> {
    // SAFETY: as in `conv`, for `conv_transposed_avx2`.
    detected().then(|| unsafe { conv_transposed_avx2(layer, input, output) })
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
fn conv_avx2(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
    conv_with(layer, input, output, |x, w, acc, channels| {
        micro(x, w, acc, channels)
    })
}

#[target_feature(enable = "avx2")]
fn conv_transposed_avx2(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
    conv_transposed_with(layer, input, output, |x, w, acc, channels| {
        micro(x, w, acc, channels)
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
    let mut a = [[_mm256_set1_epi32(0); HALVES]; C];
    for (aj, accj) in a.iter_mut().zip(acc.iter()) {
        for (v, lanes) in aj.iter_mut().zip(accj.chunks_exact(8)) {
            // SAFETY: `lanes` is 8 `i32`s, 32 bytes: one unaligned load.
            *v = unsafe { _mm256_loadu_si256(lanes.as_ptr().cast::<__m256i>()) };
        }
    }
    for (xs, ws) in x.iter().zip(w) {
        let mut xv = [_mm256_set1_epi32(0); HALVES];
        for (v, words) in xv.iter_mut().zip(xs.chunks_exact(8)) {
            // SAFETY: `words` is 8 pairs of `i16`, 32 bytes.
            *v = unsafe { _mm256_loadu_si256(words.as_ptr().cast::<__m256i>()) };
        }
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
