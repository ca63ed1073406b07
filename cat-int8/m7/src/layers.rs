//! Random layers through a backend and the reference, on the target, without
//! a heap: every buffer is a static sized for the largest layer drawn.
//!
//! The shapes are the host conformance suite's (`cat_int8::conformance`):
//! (transposed) convolutions of every kernel 1..=4 x 1..=4 with small layers
//! (every padding case), layers larger than the optimised backend's channel
//! groups and pixel strips, rows wider than a strip, the innermost shapes of
//! a U-Net, layers too deep or too wide for the DSP backend's buffers (which
//! it hands to the optimised backend) or for the optimised backend's (which
//! it hands to the reference), transposed ones it runs on its halfword band;
//! and normalisation layers of one or two parts (constant channels and huge gains
//! included), all with random weights, zero points and requantization
//! parameters chosen so that some outputs saturate and others do not.

use cat_int8::config::{Activation, StageKind, StageShape};
use cat_int8::conformance::{innermost, past_the_buffers, random_shape, Limits};
use cat_int8::fixed::Epsilon;
use cat_int8::kernels::{generic::Reference, ConvLayer, Kernels, NormLayer};
use cat_int8::rng::SplitMix64;
use core::fmt;

/// Most channels of a random layer, and most output channels of any.
const MAX_CHANNELS: usize = 21;
/// Most input bytes of a drawn layer (`3 x 150 x 150`, the wide rows).
const MAX_INPUT: usize = 3 * 150 * 150;
/// Most output bytes (a transposed convolution doubles each side).
const MAX_OUTPUT: usize = 4 * MAX_INPUT + 4 * 21 * 42;
/// Most weight bytes: the convolution past the optimised backend's weight
/// block (`cat_int8::conformance::past_the_buffers`: 130 input channels on a
/// 32-bit target, 6 output channels, 4 x 4), more than any random layer.
const MAX_WEIGHTS: usize = 130 * 6 * 16;
/// Most normalisation bytes.
const MAX_NORM: usize = 10 * 1500;

struct Buffers {
    input: [u8; MAX_INPUT],
    expected: [u8; MAX_OUTPUT],
    output: [u8; MAX_OUTPUT],
    weights: [u8; MAX_WEIGHTS],
    bias: [u8; 4 * MAX_CHANNELS],
    multiplier: [u8; 4 * MAX_CHANNELS],
    shift: [u8; MAX_CHANNELS],
    norm: [u8; MAX_NORM],
    norm_expected: [u8; MAX_NORM],
}

static mut BUFFERS: Buffers = Buffers {
    input: [0; MAX_INPUT],
    expected: [0; MAX_OUTPUT],
    output: [0; MAX_OUTPUT],
    weights: [0; MAX_WEIGHTS],
    bias: [0; 4 * MAX_CHANNELS],
    multiplier: [0; 4 * MAX_CHANNELS],
    shift: [0; MAX_CHANNELS],
    norm: [0; MAX_NORM],
    norm_expected: [0; MAX_NORM],
};

/// The first layer on which a backend and the reference disagree.
pub struct Mismatch {
    what: &'static str,
    case: usize,
    /// The convolution, or `None` for a normalisation layer.
    shape: Option<StageShape>,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some(s) = &self.shape else {
            return write!(f, "{} case {}", self.what, self.case);
        };
        write!(
            f,
            "{} case {}: {:?} {}x{}x{} -> {}x{}x{} kernel {}x{}",
            self.what,
            self.case,
            s.kind,
            s.in_channels,
            s.in_height,
            s.in_width,
            s.out_channels,
            s.out_height,
            s.out_width,
            s.kernel.0,
            s.kernel.1
        )
    }
}

fn fill(rng: &mut SplitMix64, bytes: &mut [u8]) {
    for b in bytes {
        *b = rng.next_u64() as u8;
    }
}

fn put_i32(bytes: &mut [u8], i: usize, v: i32) {
    bytes[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
}

/// Draws the parameters and input of `shape`, runs it through the reference
/// and `k`; `true` when bytes and saturation counts agree.
fn check_conv(rng: &mut SplitMix64, k: &dyn Kernels, shape: StageShape) -> bool {
    // SAFETY: only `check` calls this, from the single-threaded `main`; no
    // other reference to the buffers exists while this one lives.
    let b = unsafe { &mut *core::ptr::addr_of_mut!(BUFFERS) };
    let weights = &mut b.weights[..shape.weight_len()];
    fill(rng, weights);
    let taps = shape.in_channels * shape.kernel.0 * shape.kernel.1;
    // One more shift per doubling of the taps past 96: some outputs saturate.
    let base = 34 + (usize::BITS - (taps.max(1) - 1).div_ceil(96).leading_zeros()) as i64;
    for o in 0..shape.out_channels {
        put_i32(&mut b.bias, o, rng.range_i64(-(1 << 20), 1 << 20) as i32);
        put_i32(
            &mut b.multiplier,
            o,
            rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
        );
        b.shift[o] = rng.range_i64(base, base + 12) as u8;
    }
    let input = &mut b.input[..shape.input_len()];
    fill(rng, input);
    let n = shape.out_channels;
    let layer = ConvLayer {
        shape,
        input_zero_point: rng.range_i64(-128, 127) as i32,
        output_zero_point: rng.range_i64(-128, 127) as i32,
        weights,
        bias: &b.bias[..4 * n],
        multiplier: &b.multiplier[..4 * n],
        shift: &b.shift[..n],
    };
    let len = shape.output_len();
    let (expected, output) = (&mut b.expected[..len], &mut b.output[..len]);
    // Stale bytes must not survive: every output is written.
    output.fill(0x5A);
    let (want, got) = match shape.kind {
        StageKind::Down => (
            Reference.conv(&layer, input, expected),
            k.conv(&layer, input, output),
        ),
        StageKind::Up => (
            Reference.conv_transposed(&layer, input, expected),
            k.conv_transposed(&layer, input, output),
        ),
    };
    want == got && expected == output
}

/// Draws a normalisation layer and checks `k` on it.
fn check_norm(rng: &mut SplitMix64, k: &dyn Kernels, case: usize) -> bool {
    // SAFETY: as in `check_conv`.
    let b = unsafe { &mut *core::ptr::addr_of_mut!(BUFFERS) };
    let split = rng.range_i64(1, 5) as usize;
    let channels = if rng.range_i64(1, 2) == 2 {
        split + rng.range_i64(1, 5) as usize
    } else {
        split
    };
    let pixels = rng.range_i64(2, 1500) as usize;
    let data = &mut b.norm[..channels * pixels];
    for plane in data.chunks_exact_mut(pixels) {
        let mean = rng.range_i64(-100, 100);
        let spread = rng.range_i64(1, 80);
        for q in plane.iter_mut() {
            // A triangular spread around the mean.
            let v = mean + rng.range_i64(-spread, spread) / 2 + rng.range_i64(-spread, spread) / 2;
            *q = v.clamp(-128, 127) as i8 as u8;
        }
    }
    let mut gain = [0u8; 4 * 10];
    let mut exponent = [0u8; 10];
    let mut beta = [0u8; 4 * 10];
    for (c, e) in exponent.iter_mut().enumerate().take(channels) {
        let m = rng.range_i64(1 << 30, (1 << 31) - 1);
        let m = if rng.range_i64(0, 9) == 0 { -m } else { m };
        put_i32(&mut gain, c, m as i32);
        *e = rng.range_i64(4, 9) as i8 as u8;
        put_i32(&mut beta, c, rng.range_i64(-(1 << 22), 1 << 22) as i32);
    }
    if case.is_multiple_of(10) {
        // Constant channels and huge gains: the edge cases of the table.
        let q = rng.next_u64() as u8;
        data[..pixels].fill(q);
        exponent[0] = 20;
    }
    let eps = [0, 1].map(|_| Epsilon {
        mantissa: rng.range_i64(1 << 31, (1 << 32) - 1) as u32,
        exponent: rng.range_i64(-40, 0) as i32,
    });
    let activation = if rng.range_i64(0, 1) == 0 {
        Activation::Relu
    } else {
        Activation::LeakyRelu
    };
    let layer = NormLayer {
        channels,
        pixels,
        split,
        eps,
        activation,
        output_zero_point: rng.range_i64(-128, -60) as i32,
        gamma_multiplier: &gain[..4 * channels],
        gamma_exponent: &exponent[..channels],
        beta: &beta[..4 * channels],
    };
    let expected = &mut b.norm_expected[..channels * pixels];
    expected.copy_from_slice(data);
    let want = Reference.norm_act(&layer, expected);
    let got = k.norm_act(&layer, data);
    want == got && expected == data
}

/// Checks `k` against the reference on the random layers; the number of
/// layers checked, or the first mismatch.
pub fn check(k: &dyn Kernels) -> Result<usize, Mismatch> {
    let mut rng = SplitMix64::new(71);
    let mut count = 0;
    for kind in [StageKind::Down, StageKind::Up] {
        for (limits, cases, what) in [
            (Limits::SMALL, 200, "small"),
            (Limits::LARGE, 16, "large"),
            (Limits::WIDE, 6, "wide"),
        ] {
            for case in 0..cases {
                let shape = random_shape(&mut rng, kind, limits);
                if !check_conv(&mut rng, k, shape) {
                    return Err(Mismatch {
                        what,
                        case,
                        shape: Some(shape),
                    });
                }
                count += 1;
            }
        }
    }
    let mut case = 0;
    innermost(&mut rng, |rng, shape| {
        case += 1;
        if check_conv(rng, k, shape) {
            Ok(())
        } else {
            Err(Mismatch {
                what: "innermost",
                case,
                shape: Some(shape),
            })
        }
    })?;
    count += case;
    for (case, shape) in past_the_buffers().into_iter().enumerate() {
        if !check_conv(&mut rng, k, shape) {
            return Err(Mismatch {
                what: "past the stack buffers",
                case,
                shape: Some(shape),
            });
        }
        count += 1;
    }
    for case in 0..100 {
        if !check_norm(&mut rng, k, case) {
            return Err(Mismatch {
                what: "norm",
                case,
                shape: None,
            });
        }
        count += 1;
    }
    Ok(count)
}
