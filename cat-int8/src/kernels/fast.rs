//! The optimised portable backend: plain Rust, no `unsafe`, no allocation,
//! shaped so that the compiler vectorises it.
//!
//! * Convolutions go through the tiled driver (`kernels/tile.rs`): 16 output
//!   channels and 64 output pixels at a time, accumulators on the stack, the
//!   centred inputs of each group of four taps gathered once into contiguous
//!   `i16` arrays and shared by the 16 channels (a 4 KiB stack tile).
//! * The inner loop runs over contiguous memory with no bounds tests: each
//!   product is an exact `i16` multiply (`|w (x - zp)| <= 32640`) widened into
//!   the `i32` accumulator, which SSE2, AVX2 and NEON all do 8 or 16 lanes at
//!   a time.
//! * Instance normalisation maps each channel through a 256-entry table:
//!   after the channel's moments are known its output is a function of the
//!   input byte alone, so each distinct byte is normalised once (by the same
//!   integer steps as the reference, the requantization by
//!   [`crate::fixed::Requantizer`]) and the pixels are looked up.
//!
//! Bit-identical to [`super::generic::Reference`] by construction: the same
//! exact integer sums, the same requantization.

use super::generic::{moments, NormChannel};
use super::tile::{self, Acc, BlockWeights, Inner, Taps};
use super::{ConvLayer, Kernels, NormLayer};
use crate::config::Activation;
use crate::fixed::{leaky_relu, Requantizer, NORM_FRACTION_BITS};

/// The optimised portable backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fast;

impl Kernels for Fast {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        tile::conv(&Products, layer, input, output)
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        tile::conv_transposed(&Products, layer, input, output)
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        norm_act(layer, data)
    }
}

/// The inner step: per output channel, one pass over the tile adding the
/// four exact `i16` products of each pixel, widened to `i32`.
struct Products;

impl Inner for Products {
    #[inline]
    fn group(&self, acc: &mut Acc, taps: &Taps, w: &BlockWeights, count: usize, n: usize) {
        let [t0, t1, t2, t3] = taps;
        let (t0, t1, t2, t3) = (&t0[..n], &t1[..n], &t2[..n], &t3[..n]);
        for (a, wj) in acc.iter_mut().zip(w).take(count) {
            let [w0, w1, w2, w3] = *wj;
            for ((((a, &x0), &x1), &x2), &x3) in a[..n].iter_mut().zip(t0).zip(t1).zip(t2).zip(t3) {
                *a += w0.wrapping_mul(x0) as i32
                    + w1.wrapping_mul(x1) as i32
                    + w2.wrapping_mul(x2) as i32
                    + w3.wrapping_mul(x3) as i32;
            }
        }
    }
}

/// Instance normalisation + activation through a per-channel table (see the
/// module documentation); same contract as the reference.
///
/// # Panics
/// If the slices do not match the layer (`channels * pixels` bytes of data).
pub fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    norm_act_with(layer, data, moments)
}

/// [`norm_act`] with the channel moments `(sum q, sum q^2)` of the raw int8
/// values computed by `moments`.
pub(crate) fn norm_act_with(
    layer: &NormLayer<'_>,
    data: &mut [u8],
    moments: impl Fn(&[u8]) -> (i64, i64),
) -> u64 {
    let n = layer.pixels;
    let mut saturated = 0;
    // Output byte in bits 0 to 7, 1 in bit 8 when clipped.
    let mut table = [0u16; 256];
    for c in 0..layer.channels {
        let values = &mut data[c * n..(c + 1) * n];
        let (sum, squares) = moments(values);
        let channel = Channel::new(&NormChannel::new(layer, c, sum, squares));
        if n <= 256 {
            let mut count = 0u32;
            for b in values.iter_mut() {
                let (out, clip) = channel.apply(*b);
                count += u32::from(clip);
                *b = out;
            }
            saturated += u64::from(count);
            continue;
        }
        for (byte, t) in table.iter_mut().enumerate() {
            let (out, clip) = channel.apply(byte as u8);
            *t = u16::from(out) | u16::from(clip) << 8;
        }
        let mut count = 0u32;
        for b in values.iter_mut() {
            let t = table[*b as usize];
            count += u32::from(t >> 8);
            *b = t as u8;
        }
        saturated += u64::from(count);
    }
    saturated
}

/// [`NormChannel::apply`] with the requantization by [`Requantizer`] (the
/// same function, fewer instructions).
struct Channel {
    n: i32,
    sum: i32,
    requant: Requantizer,
    beta: i32,
    activation: Activation,
    zero_point: i32,
}

impl Channel {
    fn new(c: &NormChannel) -> Self {
        Channel {
            n: c.n,
            sum: c.sum,
            requant: Requantizer::new(c.multiplier, c.shift),
            beta: c.beta,
            activation: c.activation,
            zero_point: c.zero_point as i32,
        }
    }

    /// The output byte for the raw input byte `b`, and whether it was clipped.
    #[inline(always)]
    fn apply(&self, b: u8) -> (u8, bool) {
        let centred = self.n * (b as i8 as i32) - self.sum;
        // saturate_i32(requantize(..) + beta), as the reference adds in i64.
        let v = self.requant.apply(centred).saturating_add(self.beta);
        let v = match self.activation {
            Activation::Relu => v.max(0),
            Activation::LeakyRelu => leaky_relu(v),
        };
        // rounding_shift_right(v, 16) in 32 bits (|v| + 2^15 < 2^32), then
        // the zero point: |q| <= 2^15 + 128.
        let r = ((v.unsigned_abs() + (1 << (NORM_FRACTION_BITS - 1))) >> NORM_FRACTION_BITS) as i32;
        let q = if v < 0 { -r } else { r } + self.zero_point;
        let clipped = q.clamp(-128, 127);
        (clipped as i8 as u8, clipped != q)
    }
}
