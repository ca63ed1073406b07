//! Random kernel layers shared by the kernel and conformance tests.

use cat_int8::config::{Activation, StageKind, StageShape};
use cat_int8::fixed::{split_q31, Epsilon, NORM_FRACTION_BITS};
use cat_int8::kernels::{ConvLayer, NormLayer};
use cat_int8::rng::SplitMix64;

pub use cat_int8::conformance::Limits;

/// Little-endian byte image of `i32` values.
pub fn le_i32(values: &[i32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// A random (transposed) convolution layer with its input.
pub struct RandomConv {
    pub shape: StageShape,
    pub weights: Vec<u8>,
    pub bias: Vec<i32>,
    pub multiplier: Vec<i32>,
    pub shift: Vec<u8>,
    pub zp_in: i32,
    pub zp_out: i32,
    pub input: Vec<u8>,
}

impl RandomConv {
    /// A layer of `kind` within `limits`.
    pub fn new(rng: &mut SplitMix64, kind: StageKind, limits: Limits) -> Self {
        let shape = cat_int8::conformance::random_shape(rng, kind, limits);
        Self::with_shape(rng, shape)
    }

    /// Random weights, parameters and input for `shape`.
    pub fn with_shape(rng: &mut SplitMix64, shape: StageShape) -> Self {
        let (in_channels, out_channels, kernel) =
            (shape.in_channels, shape.out_channels, shape.kernel);
        let weights = (0..shape.weight_len())
            .map(|_| rng.next_u64() as u8)
            .collect();
        let bias = (0..out_channels)
            .map(|_| rng.range_i64(-(1 << 20), 1 << 20) as i32)
            .collect();
        let multiplier = (0..out_channels)
            .map(|_| rng.range_i64(1 << 30, (1 << 31) - 1) as i32)
            .collect();
        // Shifts that saturate some outputs and not others: one more
        // per doubling of the taps past 96.
        let taps = (in_channels * kernel.0 * kernel.1) as f64;
        let base = 34 + (taps / 96.0).log2().ceil().max(0.0) as i64;
        let shift = (0..out_channels)
            .map(|_| rng.range_i64(base, base + 12) as u8)
            .collect();
        let input = (0..shape.input_len())
            .map(|_| rng.next_u64() as u8)
            .collect();
        Self {
            shape,
            weights,
            bias,
            multiplier,
            shift,
            zp_in: rng.range_i64(-128, 127) as i32,
            zp_out: rng.range_i64(-128, 127) as i32,
            input,
        }
    }

    /// Byte images of the per-channel arrays, kept alive by the caller.
    pub fn bytes(&self) -> (Vec<u8>, Vec<u8>) {
        (le_i32(&self.bias), le_i32(&self.multiplier))
    }

    /// The layer view over `bytes()`.
    pub fn layer<'a>(&'a self, bias: &'a [u8], multiplier: &'a [u8]) -> ConvLayer<'a> {
        ConvLayer {
            shape: self.shape,
            input_zero_point: self.zp_in,
            output_zero_point: self.zp_out,
            weights: &self.weights,
            bias,
            multiplier,
            shift: &self.shift,
        }
    }

    /// Weight `(o, c, ky, kx)`.
    pub fn weight(&self, o: usize, c: usize, ky: usize, kx: usize) -> f64 {
        let (kh, kw) = self.shape.kernel;
        self.weights[((o * self.shape.in_channels + c) * kh + ky) * kw + kx] as i8 as f64
    }

    /// Input `(c, y, x)` minus the zero point.
    pub fn centred_input(&self, c: usize, y: usize, x: usize) -> f64 {
        let s = &self.shape;
        (self.input[(c * s.in_height + y) * s.in_width + x] as i8 as i32 - self.zp_in) as f64
    }
}

/// A random normalisation layer (one part, or two as a skip concatenation)
/// with its data and the float parameters it quantizes.
pub struct RandomNorm {
    pub channels: usize,
    pub split: usize,
    pub pixels: usize,
    pub data: Vec<u8>,
    pub part_scale: [f64; 2],
    pub part_zp: [i32; 2],
    pub gamma: Vec<f64>,
    pub beta: Vec<f64>,
    pub activation: Activation,
    pub out_scale: f64,
    pub out_zp: i32,
}

impl RandomNorm {
    /// A layer of 2 to `max_pixels` pixels per channel, 1 to 5 channels a
    /// part.
    pub fn new(rng: &mut SplitMix64, max_pixels: i64) -> Self {
        Self::with_parts(rng, max_pixels, 5)
    }

    /// [`RandomNorm::new`] with 1 to `max_part` channels a part.
    pub fn with_parts(rng: &mut SplitMix64, max_pixels: i64, max_part: i64) -> Self {
        let split = rng.range_i64(1, max_part) as usize;
        let parts = rng.range_i64(1, 2) as usize;
        let channels = if parts == 2 {
            split + rng.range_i64(1, max_part) as usize
        } else {
            split
        };
        let pixels = rng.range_i64(2, max_pixels) as usize;
        let mut data = Vec::with_capacity(channels * pixels);
        for _ in 0..channels {
            let mean = rng.range_i64(-100, 100) as f64;
            let std = 1.0 + rng.uniform() * 40.0;
            for _ in 0..pixels {
                let q = (mean + std * rng.normal(0.0, 1.0))
                    .round()
                    .clamp(-128.0, 127.0);
                data.push(q as i8 as u8);
            }
        }
        // Parts with very different scales, as d_i and u_(i+1) can have.
        let part_scale = [
            libm::exp2(rng.uniform() * 8.0 - 10.0),
            libm::exp2(rng.uniform() * 8.0 - 10.0),
        ];
        let part_zp = [rng.range_i64(-20, 20) as i32, rng.range_i64(-20, 20) as i32];
        let gamma = (0..channels)
            .map(|_| rng.normal(1.0, 0.5) * if rng.uniform() < 0.1 { -1.0 } else { 1.0 })
            .collect();
        let beta = (0..channels).map(|_| rng.normal(0.0, 0.5)).collect();
        let activation = if rng.uniform() < 0.5 {
            Activation::Relu
        } else {
            Activation::LeakyRelu
        };
        let out_scale = 4.0 / 255.0 * (0.5 + rng.uniform());
        let out_zp = match activation {
            Activation::Relu => -128,
            Activation::LeakyRelu => rng.range_i64(-110, -60) as i32,
        };
        Self {
            channels,
            split,
            pixels,
            data,
            part_scale,
            part_zp,
            gamma,
            beta,
            activation,
            out_scale,
            out_zp,
        }
    }

    /// Part of channel `c`.
    pub fn part(&self, c: usize) -> usize {
        usize::from(c >= self.split)
    }

    /// Quantized gamma mantissas, exponents, betas (byte images) and `E`s.
    pub fn params(&self) -> (Vec<u8>, Vec<u8>, Vec<u8>, [Epsilon; 2]) {
        let mut gm = Vec::new();
        let mut ge = Vec::new();
        for &g in &self.gamma {
            let (m, e) = split_q31(g / self.out_scale);
            gm.push(m);
            ge.push(e as i8 as u8);
        }
        let beta: Vec<i32> = self
            .beta
            .iter()
            .map(|&b| (b / self.out_scale * (1u64 << NORM_FRACTION_BITS) as f64).round() as i32)
            .collect();
        let n = self.pixels as f64;
        let eps = [0, 1].map(|p| Epsilon::from_f64(n * n * 1e-5 / self.part_scale[p].powi(2)));
        (le_i32(&gm), ge, le_i32(&beta), eps)
    }

    /// The layer view over `params` (kept alive by the caller).
    pub fn layer<'a>(
        &'a self,
        params: &'a (Vec<u8>, Vec<u8>, Vec<u8>, [Epsilon; 2]),
    ) -> NormLayer<'a> {
        NormLayer {
            channels: self.channels,
            pixels: self.pixels,
            split: self.split,
            eps: params.3,
            activation: self.activation,
            output_zero_point: self.out_zp,
            gamma_multiplier: &params.0,
            gamma_exponent: &params.1,
            beta: &params.2,
        }
    }
}
