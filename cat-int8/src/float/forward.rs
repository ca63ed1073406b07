//! f32 layers of the float reference: stride-2 pad-1 convolution, transposed
//! convolution and instance normalisation with activation.
//!
//! Sums run in a fixed order (bias, then input channel, kernel row, kernel
//! column), so results are reproducible bit for bit.

use super::EPS;
use crate::config::{Activation, StageShape};
use core::ops::Range;
use std::vec::Vec;

/// Indices `o < n_out` with `0 <= 2 o + t - 1 < n_in`: the outputs a kernel
/// tap `t` of a stride-2 pad-1 convolution reaches inside an input of `n_in`.
fn reach(t: usize, n_in: usize, n_out: usize) -> Range<usize> {
    let lo = usize::from(t == 0);
    let hi = ((n_in as isize - t as isize).div_euclid(2) + 1).clamp(0, n_out as isize) as usize;
    lo..hi.max(lo)
}

/// Stride-2 pad-1 convolution; `weight` is `[out][in][rows][cols]`.
///
/// # Panics
/// If the slices do not match `shape`.
pub fn conv2d(shape: &StageShape, input: &[f32], weight: &[f32], bias: &[f32]) -> Vec<f32> {
    let (kh, kw) = shape.kernel;
    let (ih, iw, oh, ow) = (
        shape.in_height,
        shape.in_width,
        shape.out_height,
        shape.out_width,
    );
    let mut out = std::vec![0f32; shape.output_len()];
    for (o, plane) in out.chunks_mut(oh * ow).enumerate() {
        plane.fill(bias[o]);
        for c in 0..shape.in_channels {
            let src = &input[c * ih * iw..(c + 1) * ih * iw];
            for ky in 0..kh {
                for kx in 0..kw {
                    let w = weight[((o * shape.in_channels + c) * kh + ky) * kw + kx];
                    let xs = reach(kx, iw, ow);
                    for y in reach(ky, ih, oh) {
                        let row = &src[(2 * y + ky - 1) * iw..][..iw];
                        let dst = &mut plane[y * ow..(y + 1) * ow];
                        for x in xs.clone() {
                            dst[x] += w * row[2 * x + kx - 1];
                        }
                    }
                }
            }
        }
    }
    out
}

/// Stride-2 pad-1 transposed convolution; `weight` is `[in][out][rows][cols]`
/// (PyTorch's `ConvTranspose2d` layout).
///
/// # Panics
/// If the slices do not match `shape`.
pub fn conv_transpose2d(
    shape: &StageShape,
    input: &[f32],
    weight: &[f32],
    bias: &[f32],
) -> Vec<f32> {
    let (kh, kw) = shape.kernel;
    let (ih, iw, oh, ow) = (
        shape.in_height,
        shape.in_width,
        shape.out_height,
        shape.out_width,
    );
    let co = shape.out_channels;
    let mut out = std::vec![0f32; shape.output_len()];
    for (o, plane) in out.chunks_mut(oh * ow).enumerate() {
        plane.fill(bias[o]);
        for c in 0..shape.in_channels {
            let src = &input[c * ih * iw..(c + 1) * ih * iw];
            for ky in 0..kh {
                for kx in 0..kw {
                    let w = weight[((c * co + o) * kh + ky) * kw + kx];
                    let xs = reach(kx, ow, iw);
                    for iy in reach(ky, oh, ih) {
                        let row = &src[iy * iw..(iy + 1) * iw];
                        let dst = &mut plane[(2 * iy + ky - 1) * ow..][..ow];
                        for ix in xs.clone() {
                            dst[2 * ix + kx - 1] += w * row[ix];
                        }
                    }
                }
            }
        }
    }
    out
}

/// Instance normalisation (biased variance, `eps = 1e-5`, statistics in f64),
/// affine `gamma`/`beta` per channel, then the activation, in place.
///
/// # Panics
/// If `gamma` or `beta` has fewer entries than `data` has channels of
/// `pixels` values.
pub fn instance_norm_act(
    data: &mut [f32],
    pixels: usize,
    gamma: &[f32],
    beta: &[f32],
    activation: Activation,
) {
    for (c, channel) in data.chunks_mut(pixels).enumerate() {
        let n = channel.len() as f64;
        let mean = channel.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = channel
            .iter()
            .map(|&x| {
                let d = x as f64 - mean;
                d * d
            })
            .sum::<f64>()
            / n;
        let scale = gamma[c] as f64 / libm::sqrt(var + EPS);
        let shift = beta[c] as f64;
        for x in channel.iter_mut() {
            let y = ((*x as f64 - mean) * scale + shift) as f32;
            *x = match activation {
                Activation::Relu => y.max(0.0),
                Activation::LeakyRelu => {
                    if y < 0.0 {
                        0.2 * y
                    } else {
                        y
                    }
                }
            };
        }
    }
}
