//! The Helium backend: Armv8.1-M's M-profile Vector Extension (MVE, on the
//! Cortex-M55 and M85), whose `VMLADAVA.S8` multiplies 16 signed bytes by 16
//! and adds the sum to a 32-bit register: 16 multiply-accumulates an
//! instruction.
//!
//! Both convolutions are dot products of raw int8 input bytes with the
//! weights, the input zero point folded into the biases and read in the
//! padding ([`super::groups`]):
//!
//! * The input bytes of four output pixels are copied into a *patch*,
//!   `[chunk][pixel][16]`: 16 consecutive bytes of each pixel's reduction
//!   (its groups of four taps in order), the four pixels one after the
//!   other, zeros past the reduction's end.
//! * A convolution with 4-column kernels reads its weights in place (an
//!   output channel's weights `[in][rows][4]` are its groups in order); any
//!   other convolution has each class's weights laid out in that order in a
//!   stack buffer first ([`UP_WEIGHTS`] bytes).
//! * The register block ([`block`]) keeps eight 32-bit sums: two output
//!   channels times the patch's four pixels. Per chunk of 16 taps it loads
//!   the patch's four vectors and the two channels' weight vectors and does
//!   eight `VMLADAVA`s: 128 multiply-accumulates in 14 instructions.
//! * The sums are requantized by [`Requantizer`], as every backend does.
//!
//! Instance normalisation is the DSP backend's ([`super::dsp`]).
//!
//! On Armv8.1-M with MVE (`thumbv8m.main` built with `-C
//! target-cpu=cortex-m55` or `cortex-m85`; `build.rs` sets
//! `cfg(cat_int8_mve_asm)`) [`block`] is inline assembly (`mve/asm.rs`);
//! everywhere else it is its portable definition ([`portable::block`]), so
//! the host tests check the backend's arithmetic and the `cat-int8/m55`
//! program checks the assembly against the definition on a Cortex-M55 in
//! QEMU.
//!
//! # Memory
//!
//! No heap and no caller scratch: the patch ([`MAX_TAPS`] bytes for each
//! of four pixels, 8 KiB), the laid-out weights (16 KiB) and the folded
//! biases (8 KiB) live on the stack. A layer with more taps per output, or
//! whose class weights do not fit, runs the optimised backend [`Fast`].

pub mod portable;

#[cfg(cat_int8_mve_asm)]
#[allow(unsafe_code)]
mod asm;

#[cfg(cat_int8_mve_asm)]
pub use asm::block;
#[cfg(not(cat_int8_mve_asm))]
pub use portable::block;

use super::dsp;
use super::fast::Fast;
use super::groups::{classes, folded_bias, groups, input_word, weight_word};
use super::{ConvLayer, Kernels, NormLayer};
use crate::config::StageKind;
use crate::fixed::Requantizer;

/// Most taps (groups of four times four) of one output's reduction.
pub const MAX_TAPS: usize = 2048;
/// Bytes of laid-out weights (a transposed convolution's class, or a
/// convolution with kernels narrower than 4).
pub const UP_WEIGHTS: usize = 16 * 1024;
/// Most output channels (their folded biases live on the stack).
pub const MAX_CHANNELS: usize = 2048;
/// Output pixels of a patch.
pub const PIXELS: usize = 4;

/// The Helium backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Mve;

impl Kernels for Mve {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv(layer, input, output).unwrap_or_else(|| Fast.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv(layer, input, output).unwrap_or_else(|| Fast.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        dsp::Dsp.norm_act(layer, data)
    }
}

/// A patch: `[chunk][pixel][16]` bytes.
type Patch = [u8; PIXELS * MAX_TAPS];

/// Either convolution (the layer's kind) of `layer`; `None` (nothing
/// written) when it does not fit the buffers or has a kernel past 4 x 4 or
/// an input zero point outside int8.
fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> Option<u64> {
    let s = &layer.shape;
    let (kh, kw) = s.kernel;
    let taps = 4 * groups(layer);
    let in_place = s.kind == StageKind::Down && kw == 4;
    if !(1..=4).contains(&kh)
        || !(1..=4).contains(&kw)
        || taps == 0
        || taps > MAX_TAPS
        || s.out_channels > MAX_CHANNELS
        || !(-128..=127).contains(&layer.input_zero_point)
        || (!in_place && s.out_channels * taps > UP_WEIGHTS)
    {
        return None;
    }
    let mut patch: Patch = [0; PIXELS * MAX_TAPS];
    let mut laid = [0u8; UP_WEIGHTS];
    let mut bias = [0i32; MAX_CHANNELS];
    let mut clipped = 0u64;
    let (grids, count) = classes(layer);
    for &(py, px, ny, nx) in &grids[..count] {
        let class = (py, px);
        let weights: &[u8] = if in_place {
            layer.weights
        } else {
            lay_out(layer, class, taps, &mut laid);
            &laid[..s.out_channels * taps]
        };
        for (o, b) in bias.iter_mut().enumerate().take(s.out_channels) {
            *b = folded_bias(layer, class, o, layer.input_zero_point);
        }
        let pixels = ny * nx;
        for p0 in (0..pixels).step_by(PIXELS) {
            let n = PIXELS.min(pixels - p0);
            build(layer, input, class, (p0, n, nx), taps, &mut patch);
            let patch = &patch[..PIXELS * taps.next_multiple_of(16)];
            for o in (0..s.out_channels).step_by(2) {
                let second = (o + 1).min(s.out_channels - 1);
                let (b0, b1) = (bias[o], bias[second]);
                let acc = block(
                    patch,
                    &weights[o * taps..][..taps],
                    &weights[second * taps..][..taps],
                    [b0, b0, b0, b0, b1, b1, b1, b1],
                );
                for (j, sums) in acc.chunks_exact(PIXELS).enumerate().take(1 + second - o) {
                    clipped += store(layer, class, (p0, nx), o + j, &sums[..n], output);
                }
            }
        }
    }
    Some(clipped)
}

/// Lays out every output channel's weights of class `class` in group order
/// (`taps` bytes each) into `dst`.
fn lay_out(layer: &ConvLayer<'_>, class: (usize, usize), taps: usize, dst: &mut [u8]) {
    let kind = layer.shape.kind;
    for (o, row) in dst
        .chunks_exact_mut(taps)
        .take(layer.shape.out_channels)
        .enumerate()
    {
        for (g, word) in row.chunks_exact_mut(4).enumerate() {
            word.copy_from_slice(&weight_word(layer, kind, class, g, o));
        }
    }
}

/// Copies the input bytes of pixels `p0 .. p0 + n` of the class grid (`nx`
/// columns) into `patch`, zeros after each pixel's `taps` bytes (to the
/// chunk's end).
fn build(
    layer: &ConvLayer<'_>,
    input: &[u8],
    class: (usize, usize),
    (p0, n, nx): (usize, usize, usize),
    taps: usize,
    patch: &mut Patch,
) {
    let chunks = taps.div_ceil(16);
    for i in 0..n {
        let p = p0 + i;
        let at = (p / nx, p % nx);
        for g in 0..taps / 4 {
            let k = 4 * g;
            let dst = (k / 16) * 16 * PIXELS + i * 16 + k % 16;
            patch[dst..dst + 4].copy_from_slice(&input_word(layer, input, class, g, at));
        }
        for k in taps..16 * chunks {
            patch[(k / 16) * 16 * PIXELS + i * 16 + k % 16] = 0;
        }
    }
}

/// Requantizes the sums of pixels `p0 ..` (of the class grid, `nx` columns)
/// of output channel `o`; returns the clipped count.
fn store(
    layer: &ConvLayer<'_>,
    (py, px): (usize, usize),
    (p0, nx): (usize, usize),
    o: usize,
    sums: &[i32],
    output: &mut [u8],
) -> u64 {
    let s = &layer.shape;
    let (m, shift) = layer.requant(o);
    let r = Requantizer::new(m, shift);
    let zp = layer.output_zero_point;
    let plane = &mut output[o * s.out_height * s.out_width..][..s.out_height * s.out_width];
    let mut clipped = 0;
    for (i, &acc) in sums.iter().enumerate() {
        let p = p0 + i;
        let (y, x) = (p / nx, p % nx);
        let at = match s.kind {
            StageKind::Down => y * s.out_width + x,
            StageKind::Up => (2 * y + py) * s.out_width + 2 * x + px,
        };
        // Saturating the sum changes no comparison with [-128, 127].
        let v = r.apply(acc).saturating_add(zp);
        let q = v.clamp(-128, 127);
        clipped += u64::from(q != v);
        plane[at] = q as i8 as u8;
    }
    clipped
}
