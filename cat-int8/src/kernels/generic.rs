//! The portable scalar reference kernels.
//!
//! Written for clarity: one output element at a time, the padding handled by
//! computing which taps fall inside the input. Every other backend is checked
//! against these (see the module [`crate::kernels`] for the contract).

use super::{ConvLayer, Kernels, NormLayer};
use crate::config::Activation;
use crate::fixed::{
    isqrt, leaky_relu, norm_denominator, norm_from_root, norm_scaled, requantize,
    rounding_shift_right, saturate_i32, saturate_i8, NORM_FRACTION_BITS,
};

/// The reference backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Reference;

impl Kernels for Reference {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv(layer, input, output)
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv_transposed(layer, input, output)
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        norm_act(layer, data)
    }
}

/// Most taps of a transposed convolution that reach one output along an axis
/// (`ceil(k / 2)` for a kernel side `k <= 8`).
const MAX_TRANSPOSED_TAPS: usize = 4;

/// Requantizes an accumulator, adds the output zero point and saturates to
/// int8, counting the clipped values.
#[inline]
pub(crate) fn store(
    acc: i32,
    multiplier: i32,
    shift: i32,
    zero_point: i32,
    saturated: &mut u64,
) -> u8 {
    let v = requantize(acc, multiplier, shift) as i64 + zero_point as i64;
    if !(-128..=127).contains(&v) {
        *saturated += 1;
    }
    saturate_i8(v) as u8
}

/// Taps `t` of a stride-2 pad-1 convolution for output `o` that land inside an
/// input of `n` pixels: `0 <= 2 o - 1 + t < n`, as the range `lo..hi`.
#[inline]
pub(crate) fn conv_tap_range(o: usize, n: usize, k: usize) -> (usize, usize) {
    let lo = if o == 0 { 1 } else { 0 };
    let hi = (n + 1).saturating_sub(2 * o).min(k);
    (lo, hi.max(lo))
}

/// Reference stride-2 pad-1 convolution (see [`crate::kernels`]).
///
/// # Panics
/// If the slices do not match `layer.shape`.
pub fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
    let sh = &layer.shape;
    let (kh, kw) = sh.kernel;
    let plane = sh.in_height * sh.in_width;
    let taps = sh.in_channels * kh * kw;
    let zp = layer.input_zero_point;
    let mut saturated = 0;
    for o in 0..sh.out_channels {
        let bias = layer.bias(o);
        let (multiplier, shift) = layer.requant(o);
        let w_o = &layer.weights[o * taps..(o + 1) * taps];
        for y in 0..sh.out_height {
            let (ky0, ky1) = conv_tap_range(y, sh.in_height, kh);
            for x in 0..sh.out_width {
                let (kx0, kx1) = conv_tap_range(x, sh.in_width, kw);
                let mut acc = bias;
                for c in 0..sh.in_channels {
                    let w_c = &w_o[c * kh * kw..(c + 1) * kh * kw];
                    let in_c = &input[c * plane..(c + 1) * plane];
                    for ky in ky0..ky1 {
                        let iy = 2 * y + ky - 1;
                        let row = &in_c[iy * sh.in_width..(iy + 1) * sh.in_width];
                        for kx in kx0..kx1 {
                            let ix = 2 * x + kx - 1;
                            let w = w_c[ky * kw + kx] as i8 as i32;
                            acc += w * (row[ix] as i8 as i32 - zp);
                        }
                    }
                }
                output[(o * sh.out_height + y) * sh.out_width + x] = store(
                    acc,
                    multiplier,
                    shift,
                    layer.output_zero_point,
                    &mut saturated,
                );
            }
        }
    }
    saturated
}

/// `(tap, input index)` pairs of a stride-2 pad-1 transposed convolution that
/// reach output `o` along one axis: `2 i - 1 + t = o`, `0 <= i < n`.
#[inline]
pub(crate) fn transposed_taps(
    o: usize,
    n: usize,
    k: usize,
) -> ([(usize, usize); MAX_TRANSPOSED_TAPS], usize) {
    let mut taps = [(0, 0); MAX_TRANSPOSED_TAPS];
    let mut count = 0;
    // t must have the parity of o + 1; then i = (o + 1 - t) / 2.
    let mut t = (o + 1) % 2;
    while t < k && t <= o + 1 {
        let i = (o + 1 - t) / 2;
        if i < n {
            taps[count] = (t, i);
            count += 1;
        }
        t += 2;
    }
    (taps, count)
}

/// Reference stride-2 pad-1 transposed convolution, gathered per output
/// element (see [`crate::kernels`]).
///
/// # Panics
/// If the slices do not match `layer.shape`, or a kernel side exceeds 8.
pub fn conv_transposed(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
    let sh = &layer.shape;
    let (kh, kw) = sh.kernel;
    let plane = sh.in_height * sh.in_width;
    let taps = sh.in_channels * kh * kw;
    let zp = layer.input_zero_point;
    let mut saturated = 0;
    for o in 0..sh.out_channels {
        let bias = layer.bias(o);
        let (multiplier, shift) = layer.requant(o);
        let w_o = &layer.weights[o * taps..(o + 1) * taps];
        for y in 0..sh.out_height {
            let (rows, nr) = transposed_taps(y, sh.in_height, kh);
            for x in 0..sh.out_width {
                let (cols, nc) = transposed_taps(x, sh.in_width, kw);
                let mut acc = bias;
                for c in 0..sh.in_channels {
                    let w_c = &w_o[c * kh * kw..(c + 1) * kh * kw];
                    let in_c = &input[c * plane..(c + 1) * plane];
                    for &(ky, iy) in &rows[..nr] {
                        for &(kx, ix) in &cols[..nc] {
                            let w = w_c[ky * kw + kx] as i8 as i32;
                            acc += w * (in_c[iy * sh.in_width + ix] as i8 as i32 - zp);
                        }
                    }
                }
                output[(o * sh.out_height + y) * sh.out_width + x] = store(
                    acc,
                    multiplier,
                    shift,
                    layer.output_zero_point,
                    &mut saturated,
                );
            }
        }
    }
    saturated
}

/// `S = sum q` and `sum q^2` of one channel's raw values.
#[inline]
pub(crate) fn moments(values: &[u8]) -> (i64, i64) {
    let mut sum = 0i64;
    let mut squares = 0i64;
    for &b in values {
        let q = b as i8 as i64;
        sum += q;
        squares += q * q;
    }
    (sum, squares)
}

/// Everything the normalisation of one channel needs per value, derived from
/// the channel's moments once.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NormChannel {
    pub(crate) n: i32,
    pub(crate) sum: i32,
    pub(crate) multiplier: i32,
    pub(crate) shift: i32,
    pub(crate) beta: i32,
    pub(crate) activation: Activation,
    pub(crate) zero_point: i64,
}

impl NormChannel {
    /// Channel `c` of `layer` with moments `(sum, squares)` over its pixels.
    pub(crate) fn new(layer: &NormLayer<'_>, c: usize, sum: i64, squares: i64) -> Self {
        Self::with_root(layer, c, sum, squares, isqrt)
    }

    /// [`NormChannel::new`] with the integer square root of the scaled
    /// denominator computed by `root`, which must equal [`isqrt`].
    #[inline]
    pub(crate) fn with_root(
        layer: &NormLayer<'_>,
        c: usize,
        sum: i64,
        squares: i64,
        root: impl Fn(u64) -> u64,
    ) -> Self {
        let (scaled, k) = Self::scaled(layer, c, sum, squares);
        let (gamma_multiplier, gamma_exponent, _) = layer.channel(c);
        let requant = norm_from_root(root(scaled), k, gamma_multiplier, gamma_exponent);
        Self::with_requant(layer, c, sum, requant)
    }

    /// The scaled denominator `(Dn, k)` ([`norm_scaled`]) of channel `c`
    /// with moments `(sum, squares)`, whose root gives its multiplier.
    #[inline]
    pub(crate) fn scaled(layer: &NormLayer<'_>, c: usize, sum: i64, squares: i64) -> (u64, i32) {
        // N^2 times the variance, exact and non-negative (Cauchy-Schwarz).
        let spread = layer.pixels as i64 * squares - sum * sum;
        norm_scaled(norm_denominator(spread as u64, layer.eps_of(c)))
    }

    /// Channel `c` with sum `sum` and its normalisation's requantization
    /// `(multiplier, shift)` ([`crate::fixed::norm_multiplier`]).
    #[inline]
    pub(crate) fn with_requant(
        layer: &NormLayer<'_>,
        c: usize,
        sum: i64,
        (multiplier, shift): (i32, i32),
    ) -> Self {
        // |N q - S| <= 255 (N - 1) < 2^30 for N <= 2^22.
        NormChannel {
            n: layer.pixels as i32,
            sum: sum as i32,
            multiplier,
            shift,
            beta: layer.channel(c).2,
            activation: layer.activation,
            zero_point: layer.output_zero_point as i64,
        }
    }

    /// The output byte for the raw input byte `b`, and whether it was clipped.
    #[inline]
    pub(crate) fn apply(&self, b: u8) -> (u8, bool) {
        let centred = self.n * (b as i8 as i32) - self.sum;
        let v = saturate_i32(
            requantize(centred, self.multiplier, self.shift) as i64 + self.beta as i64,
        );
        let v = match self.activation {
            Activation::Relu => v.max(0),
            Activation::LeakyRelu => leaky_relu(v),
        };
        let q = rounding_shift_right(v as i64, NORM_FRACTION_BITS) + self.zero_point;
        (saturate_i8(q) as u8, !(-128..=127).contains(&q))
    }
}

/// Reference instance normalisation + activation, in place (see
/// [`crate::kernels`]).
///
/// # Panics
/// If the slices do not match the layer (`channels * pixels` bytes of data).
pub fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    let n = layer.pixels;
    let mut saturated = 0;
    for c in 0..layer.channels {
        let values = &mut data[c * n..(c + 1) * n];
        let (sum, squares) = moments(values);
        let channel = NormChannel::new(layer, c, sum, squares);
        for b in values.iter_mut() {
            let (out, clipped) = channel.apply(*b);
            saturated += u64::from(clipped);
            *b = out;
        }
    }
    saturated
}
