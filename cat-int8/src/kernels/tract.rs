//! The `tract-linalg` backend (feature `tract`, std hosts): the int8 matrix
//! products run in `tract-linalg`'s hand-written kernels for the host CPU
//! (x86-64 AVX2 / AVX-512, aarch64 NEON, picked at run time), everything
//! else is this crate's own integer arithmetic.
//!
//! * Convolution, as im2col + matrix product: `A` is the blob's weights
//!   `[out][in * rows * cols]` as they are, `B[(c, ky, kx)][(y, x)]` the raw
//!   int8 input at `(2y - 1 + ky, 2x - 1 + kx)`, with the input zero point
//!   where that falls in the padding, and
//!   `acc = bias + (A B)[o][p] - zp * sum over k of A[o][k]`. This equals the
//!   reference's sum over the taps inside the input: a padding entry gives
//!   `w zp - zp w = 0`.
//! * Transposed convolution, as matrix product + col2im:
//!   `A[(o, ky, kx)][c] = w[o][c][ky][kx]`, `B` the raw input `[c][(iy, ix)]`
//!   unchanged, and each `(A B)[(o, ky, kx)][(iy, ix)] - zp * sum over c of A`
//!   is added to output `(2 iy - 1 + ky, 2 ix - 1 + kx)` when that lies inside
//!   the output, on top of the bias.
//! * Requantization, saturation counting and instance normalisation are the
//!   crate's own ([`super::fast::norm_act`]).
//!
//! The products are `i8 x i8` summed in `i32`, exact (no accumulator can
//! overflow, see [`crate::kernels`]), so the result is the reference's bit
//! for bit whatever order the library sums in.
//!
//! `tract-linalg`'s matrix product API is `unsafe` (it writes through a raw
//! output descriptor): the one `unsafe` block below is the only one in the
//! crate, which is `#![forbid(unsafe_code)]` unless this feature is on (then
//! `deny`, with this module alone allowed).
//!
//! Should the library ever fail (it only fails on allocation or on a kernel
//! bug), the layer is computed by [`super::fast::Fast`] instead, so the
//! output is still exact, and [`Tract::fallbacks`] counts it.

use super::fast::{self, Fast};
use super::generic::store;
use super::{ConvLayer, Kernels, NormLayer};
use core::sync::atomic::{AtomicU64, Ordering};
use std::boxed::Box;
use std::string::{String, ToString};
use std::vec::Vec;
use tract_data::prelude::{DatumType, Tensor, TractResult};
use tract_linalg::mmm::{AsInputValue, FusedSpec, MatMatMul, Query};
use tract_linalg::MmmDispatch;

/// The `tract-linalg` backend.
#[derive(Debug, Default)]
pub struct Tract {
    fallbacks: AtomicU64,
}

/// `tract-linalg` has no int8 matrix product kernel usable here.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Unavailable;

impl core::fmt::Display for Unavailable {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "tract-linalg offers no i8 x i8 -> i32 matrix product kernel on this CPU"
        )
    }
}

impl std::error::Error for Unavailable {}

/// The kernel for an `m x k x n` int8 product: the platform's choice among
/// the suitable kernels that need no panel extractor.
fn pick(m: usize, k: usize, n: usize) -> Option<(Box<dyn MatMatMul>, usize)> {
    let dispatch = MmmDispatch::native();
    let query = Query::plain(DatumType::I32, Some(m), Some(k), Some(n));
    if let Some((mmm, packing, None)) = dispatch.pick(&query) {
        return Some((mmm, packing));
    }
    let mut direct: Vec<_> = dispatch
        .suitable(&query)
        .into_iter()
        .filter(|(_, _, extractor)| extractor.is_none())
        .collect();
    tract_linalg::mmm::retain_best(&mut direct);
    direct
        .into_iter()
        .max_by_key(|(mmm, _, _)| mmm.mr() * mmm.nr())
        .map(|(mmm, packing, _)| (mmm, packing))
}

/// `C = A B` for `A` `m x k` and `B` `k x n`, row-major int8, in `i32`.
fn matmul(a: &[i8], b: &[i8], m: usize, k: usize, n: usize) -> TractResult<Vec<i32>> {
    let (mmm, packing) = pick(m, k, n).ok_or(Unavailable)?;
    let (pack_a, pack_b) = &mmm.packings()[packing];
    // The packers need k padded to their alignment; zero rows add nothing.
    let ka = k.next_multiple_of(pack_a.k_alignment().max(pack_b.k_alignment()));
    let ta = if ka == k {
        Tensor::from_shape::<i8>(&[m, k], a)?
    } else {
        let mut padded = std::vec![0i8; m * ka];
        for (dst, src) in padded.chunks_exact_mut(ka).zip(a.chunks_exact(k)) {
            dst[..k].copy_from_slice(src);
        }
        Tensor::from_shape::<i8>(&[m, ka], &padded)?
    };
    let tb = if ka == k {
        Tensor::from_shape::<i8>(&[k, n], b)?
    } else {
        let mut padded = std::vec![0i8; ka * n];
        padded[..k * n].copy_from_slice(b);
        Tensor::from_shape::<i8>(&[ka, n], &padded)?
    };
    let pa = pack_a.prepare_one(&ta, 1, 0)?;
    let pb = pack_b.prepare_one(&tb, 0, 1)?;
    let mut c = Tensor::zero::<i32>(&[m, n])?;
    // SAFETY: the output descriptor is built from `c`, an owned i32 tensor
    // of exactly m x n elements that lives, unaliased, until after `run`
    // returns; `pa` and `pb` were packed by the formats of `packing`, the
    // packing `run` is told to use, for the same m, n and padded k.
    unsafe {
        let out = mmm.c_view(Some(0), Some(1)).wrap(&c.view_mut());
        mmm.run(
            m,
            n,
            &[
                FusedSpec::AddMatMul {
                    a: AsInputValue::Borrowed(&*pa),
                    b: AsInputValue::Borrowed(&*pb),
                    packing,
                },
                FusedSpec::Store(out),
            ],
        )?;
    }
    Ok(c.try_as_plain_ram()?.as_slice::<i32>()?.to_vec())
}

/// Bytes as int8.
fn as_i8(bytes: &[u8]) -> Vec<i8> {
    bytes.iter().map(|&b| b as i8).collect()
}

impl Tract {
    /// The backend, after checking that `tract-linalg` has an int8 kernel
    /// for this CPU.
    ///
    /// # Errors
    /// [`Unavailable`] when it has none.
    pub fn new() -> Result<Self, Unavailable> {
        pick(8, 16, 8).ok_or(Unavailable)?;
        Ok(Self::default())
    }

    /// Name of the `tract-linalg` kernel chosen for an `m x k x n` product.
    pub fn kernel_name(m: usize, k: usize, n: usize) -> Option<String> {
        pick(m, k, n).map(|(mmm, _)| mmm.name().to_string())
    }

    /// Layers computed by the portable fallback because `tract-linalg`
    /// failed (0 unless the library misbehaves).
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks.load(Ordering::Relaxed)
    }

    fn fall_back(&self) {
        self.fallbacks.fetch_add(1, Ordering::Relaxed);
    }
}

/// Per output channel, `sum of the weights` times `zp`, from `[rows][len]`.
fn zero_point_terms(weights: &[u8], len: usize, zp: i32) -> Vec<i32> {
    weights
        .chunks_exact(len)
        .map(|w| zp * w.iter().map(|&b| b as i8 as i32).sum::<i32>())
        .collect()
}

fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> TractResult<u64> {
    let sh = &layer.shape;
    let (kh, kw) = sh.kernel;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let (k, n) = (sh.in_channels * kh * kw, oh * ow);
    let zp = layer.input_zero_point;
    // im2col with the zero point in the padding.
    let mut b = std::vec![zp as i8; k * n];
    for c in 0..sh.in_channels {
        let plane = &input[c * ih * iw..(c + 1) * ih * iw];
        for ky in 0..kh {
            for kx in 0..kw {
                let row = &mut b[((c * kh + ky) * kw + kx) * n..][..n];
                for y in 0..oh {
                    let Some(iy) = (2 * y + ky).checked_sub(1).filter(|&iy| iy < ih) else {
                        continue;
                    };
                    for x in 0..ow {
                        if let Some(ix) = (2 * x + kx).checked_sub(1).filter(|&ix| ix < iw) {
                            row[y * ow + x] = plane[iy * iw + ix] as i8;
                        }
                    }
                }
            }
        }
    }
    let product = matmul(&as_i8(layer.weights), &b, sh.out_channels, k, n)?;
    let terms = zero_point_terms(layer.weights, k, zp);
    let mut saturated = 0;
    for o in 0..sh.out_channels {
        let (m, s) = layer.requant(o);
        // The sum is the reference's accumulator, within i32; the parts
        // need not be.
        let base = layer.bias(o) as i64 - terms[o] as i64;
        for (out, &v) in output[o * n..(o + 1) * n]
            .iter_mut()
            .zip(&product[o * n..(o + 1) * n])
        {
            let acc = (base + v as i64) as i32;
            *out = store(acc, m, s, layer.output_zero_point, &mut saturated);
        }
    }
    Ok(saturated)
}

fn conv_transposed(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> TractResult<u64> {
    let sh = &layer.shape;
    let (kh, kw) = sh.kernel;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let (ci, taps) = (sh.in_channels, kh * kw);
    let zp = layer.input_zero_point;
    // A[(o, t)][c] = w[o][c][t].
    let mut a = std::vec![0i8; sh.out_channels * taps * ci];
    for o in 0..sh.out_channels {
        for c in 0..ci {
            for t in 0..taps {
                a[(o * taps + t) * ci + c] = layer.weights[(o * ci + c) * taps + t] as i8;
            }
        }
    }
    let n = ih * iw;
    let product = matmul(&a, &as_i8(input), sh.out_channels * taps, ci, n)?;
    let a_bytes: Vec<u8> = a.iter().map(|&v| v as u8).collect();
    let terms = zero_point_terms(&a_bytes, ci, zp);
    let mut acc = std::vec![0i32; oh * ow];
    let mut saturated = 0;
    for o in 0..sh.out_channels {
        acc.fill(layer.bias(o));
        for ky in 0..kh {
            for kx in 0..kw {
                let r = o * taps + ky * kw + kx;
                let row = &product[r * n..(r + 1) * n];
                for iy in 0..ih {
                    let Some(y) = (2 * iy + ky).checked_sub(1).filter(|&y| y < oh) else {
                        continue;
                    };
                    for ix in 0..iw {
                        if let Some(x) = (2 * ix + kx).checked_sub(1).filter(|&x| x < ow) {
                            acc[y * ow + x] += row[iy * iw + ix] - terms[r];
                        }
                    }
                }
            }
        }
        let (m, s) = layer.requant(o);
        for (out, &v) in output[o * oh * ow..(o + 1) * oh * ow].iter_mut().zip(&acc) {
            *out = store(v, m, s, layer.output_zero_point, &mut saturated);
        }
    }
    Ok(saturated)
}

impl Kernels for Tract {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv(layer, input, output).unwrap_or_else(|_| {
            self.fall_back();
            Fast.conv(layer, input, output)
        })
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv_transposed(layer, input, output).unwrap_or_else(|_| {
            self.fall_back();
            Fast.conv_transposed(layer, input, output)
        })
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        fast::norm_act(layer, data)
    }
}
