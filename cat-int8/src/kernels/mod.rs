//! Kernels: what each one must compute, bit for bit, and the [`Kernels`] trait
//! every backend implements.
//!
//! Backends, all implementing the same trait and producing identical bytes
//! for every input (the conformance tests run each one against
//! [`generic::Reference`], on random layers and on whole models):
//!
//! * [`generic::Reference`]: the portable scalar reference, written for clarity;
//! * [`fast::Fast`]: the optimised backend (plain Rust over packed `i16`
//!   pairs in register blocks, [`panel`]; built for the target's baseline and,
//!   on x86-64 hosts, again for AVX2 and for AVX-512 VNNI (int8 dot products),
//!   the widest the CPU runs picked at run time); [`prepared::Prepared`] is
//!   the same backend with a model's weights laid out once;
//! * [`dsp::Dsp`]: the Cortex-M DSP backend, dual 16-bit multiply-accumulates
//!   ([`dsp::smlad`]) in register blocks: inline assembly on Armv7E-M, the
//!   instructions' portable definitions elsewhere (so the host tests check
//!   its arithmetic);
//! * [`mve::Mve`]: the Helium backend (Armv8.1-M MVE, Cortex-M55/M85),
//!   16-byte dot products (`VMLADAVA.S8`) in register blocks: inline
//!   assembly there, the block's portable definition elsewhere;
//! * `tract::Tract` (feature `tract`, std hosts): the int8 matrix products
//!   through `tract-linalg`'s AVX2 / AVX-512 / NEON kernels.
//!
//! # Data
//!
//! Tensors are planar CHW byte slices whose bytes are int8 two's complement
//! values (`byte as i8`); byte slices let the runner use one `&mut [u8]` arena
//! and read weights straight from a blob without `unsafe`. Weights are
//! `[out][in][rows][cols]` int8, for transposed convolutions too (the
//! quantizer transposes PyTorch's `[in][out]` layout). Per-channel `i32`
//! parameters are little-endian byte arrays, decoded with `from_le_bytes`, so
//! no alignment is assumed.
//!
//! # Convolution (stride 2, padding 1, any kernel up to 4 x 4)
//!
//! For output channel `o` at `(y, x)`:
//!
//! `acc = bias[o] + sum over c, ky, kx of w[o][c][ky][kx] * (in[c][2y-1+ky][2x-1+kx] - zp_in)`
//!
//! where taps outside the input (the zero padding, value 0 in real terms) are
//! skipped. The output byte is
//! `saturate_i8(requantize(acc, multiplier[o], shift[o]) + zp_out)`.
//!
//! # Transposed convolution (stride 2, padding 1), computed exactly
//!
//! `acc = bias[o] + sum of w[o][c][ky][kx] * (in[c][iy][ix] - zp_in)` over every
//! `c, ky, kx, iy, ix` with `2 iy - 1 + ky = y` and `2 ix - 1 + kx = x`,
//! then the same requantization. Every product is an exact integer and the
//! sum is exact, so the order of accumulation does not matter.
//!
//! Accumulators never overflow `i32`: a valid blob has `|bias| <= 2^30`, at
//! most 2048 input channels and 16 taps per channel, and
//! `|w * (x - zp)| <= 128 * 255`, so `|acc| < 2^30 + 2^30`.
//!
//! # Instance normalisation + activation (in place)
//!
//! For each channel `c` with `N = pixels` raw values `q` (its zero point and
//! scale cancel out): `S = sum q`, `V = N * sum q^2 - S^2` (exact `i64`),
//! `E = eps[part]` (channels `< split` are part 0, the others part 1), and
//! `(m, s) = norm_multiplier(norm_denominator(V, E), gamma_multiplier[c], gamma_exponent[c])`
//! (see [`crate::fixed`]).
//! Each value becomes:
//!
//! 1. `v = requantize(N q - S, m, s)`: `gamma' * y` with 16 fraction bits;
//! 2. `v = saturate_i32(v + beta[c])` (`beta` has 16 fraction bits too);
//! 3. ReLU: `max(v, 0)`; LeakyReLU: [`crate::fixed::leaky_relu`];
//! 4. `out = saturate_i8(rounding_shift_right(v, 16) + zp_out)`.
//!
//! This fuses the skip concatenation: both parts of `[d_i, u_(i+1)]` keep their
//! own input scales (folded into their `E`) and leave at the one output scale
//! of the normalised tensor. Instance normalisation works per channel and does
//! not depend on a channel's scale or zero point (only `E` does), so
//! requantizing the halves to a shared scale *before* normalising would only
//! lose precision; the shared scale is the normalisation's output scale.
//!
//! # Saturation counts
//!
//! Each kernel returns how many outputs were clipped, i.e. whose value before
//! the final `[-128, 127]` saturation was outside that range; the runner sums
//! them into [`crate::run::Stats`]. Backends must count identically.

pub mod direct;
pub mod dsp;
pub mod fast;
pub mod generic;
pub(crate) mod groups;
pub mod mve;
pub mod panel;
pub mod prepared;
#[cfg(feature = "tract")]
#[allow(unsafe_code)]
pub mod tract;

use crate::config::{Activation, StageShape};
use crate::fixed::Epsilon;

/// A (transposed) convolution layer: shape and quantization parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvLayer<'a> {
    /// Kind, channels, sizes and kernel.
    pub shape: StageShape,
    /// Zero point of the input tensor.
    pub input_zero_point: i32,
    /// Zero point of the output tensor.
    pub output_zero_point: i32,
    /// int8 weights `[out][in][rows][cols]`, `shape.weight_len()` bytes.
    pub weights: &'a [u8],
    /// `i32` little-endian biases (in accumulator units), one per output channel.
    pub bias: &'a [u8],
    /// `i32` little-endian multipliers, one per output channel.
    pub multiplier: &'a [u8],
    /// Right shifts (`u8`, 0 to 63), one per output channel.
    pub shift: &'a [u8],
}

impl ConvLayer<'_> {
    /// Bias of output channel `o`.
    #[inline]
    pub fn bias(&self, o: usize) -> i32 {
        read_i32(self.bias, o)
    }

    /// Requantization `(multiplier, shift)` of output channel `o`.
    #[inline]
    pub fn requant(&self, o: usize) -> (i32, i32) {
        (read_i32(self.multiplier, o), self.shift[o] as i32)
    }

    /// Whether every slice has the length the shape implies.
    pub fn is_consistent(&self) -> bool {
        let o = self.shape.out_channels;
        self.weights.len() == self.shape.weight_len()
            && self.bias.len() == 4 * o
            && self.multiplier.len() == 4 * o
            && self.shift.len() == o
    }
}

/// An instance normalisation followed by an activation, applied in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NormLayer<'a> {
    /// Channels (the whole, possibly concatenated, tensor).
    pub channels: usize,
    /// Pixels per channel.
    pub pixels: usize,
    /// Channels `< split` use `eps[0]`, the others `eps[1]`.
    pub split: usize,
    /// `E = N^2 eps / scale^2` of each part, in integer units.
    pub eps: [Epsilon; 2],
    /// Activation after the affine normalisation.
    pub activation: Activation,
    /// Zero point of the output tensor.
    pub output_zero_point: i32,
    /// `i32` little-endian Q0.31 mantissas of `gamma / output_scale`.
    pub gamma_multiplier: &'a [u8],
    /// `i8` exponents: `gamma / output_scale = mantissa * 2^(exponent - 31)`.
    pub gamma_exponent: &'a [u8],
    /// `i32` little-endian `beta / output_scale` with 16 fraction bits.
    pub beta: &'a [u8],
}

impl NormLayer<'_> {
    /// `(gamma multiplier, gamma exponent, beta)` of channel `c`.
    #[inline]
    pub fn channel(&self, c: usize) -> (i32, i32, i32) {
        (
            read_i32(self.gamma_multiplier, c),
            self.gamma_exponent[c] as i8 as i32,
            read_i32(self.beta, c),
        )
    }

    /// `E` of channel `c`'s part.
    #[inline]
    pub fn eps_of(&self, c: usize) -> Epsilon {
        if c < self.split {
            self.eps[0]
        } else {
            self.eps[1]
        }
    }

    /// Whether every slice has the length `channels` implies.
    pub fn is_consistent(&self) -> bool {
        let c = self.channels;
        self.gamma_multiplier.len() == 4 * c
            && self.gamma_exponent.len() == c
            && self.beta.len() == 4 * c
            && self.split <= c
    }
}

/// Reads the little-endian `i32` number `index` of `bytes`.
#[inline]
pub(crate) fn read_i32(bytes: &[u8], index: usize) -> i32 {
    let b = &bytes[4 * index..4 * index + 4];
    i32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

/// The operations a backend provides. Each must match the contract in the
/// module documentation exactly, including the returned saturation count.
///
/// # Panics
/// Implementations may panic when slice lengths do not match the layer's
/// shape (`layer.is_consistent()` and the tensor lengths); the runner only
/// passes layers from a validated [`crate::Model`] and buffers from its plan.
pub trait Kernels {
    /// Stride-2 pad-1 convolution of `input` (`shape.input_len()` bytes) into
    /// `output` (`shape.output_len()` bytes). Returns the saturation count.
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64;

    /// Stride-2 pad-1 transposed convolution, same conventions as [`Kernels::conv`].
    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64;

    /// Instance normalisation and activation of `data` (`channels * pixels`
    /// bytes) in place. Returns the saturation count.
    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64;
}
