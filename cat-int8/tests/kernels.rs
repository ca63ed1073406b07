//! Kernel conformance: every backend against independent exact references on
//! random layers. A new backend is added to `backends()`.

use cat_int8::config::{Activation, StageKind, StageShape};
use cat_int8::fixed::{split_q31, Epsilon, NORM_FRACTION_BITS};
use cat_int8::kernels::{dsp::Dsp, fast::Fast, generic::Reference, ConvLayer, Kernels, NormLayer};
use cat_int8::rng::SplitMix64;

fn backends() -> Vec<(&'static str, Box<dyn Kernels>)> {
    vec![
        ("reference", Box::new(Reference)),
        ("fast", Box::new(Fast)),
        ("dsp", Box::new(Dsp)),
    ]
}

/// round(x / 2^n) ties away from zero, saturated to i32, in i128.
fn exact_requantize(acc: i64, m: i32, shift: i32) -> i64 {
    let p = acc as i128 * m as i128;
    let d = 1i128 << shift;
    let q = p.abs() / d + i128::from(2 * (p.abs() % d) >= d);
    let v = if p < 0 { -q } else { q };
    v.clamp(i32::MIN as i128, i32::MAX as i128) as i64
}

fn le_i32(values: &[i32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

struct RandomConv {
    shape: StageShape,
    weights: Vec<u8>,
    bias: Vec<i32>,
    multiplier: Vec<i32>,
    shift: Vec<u8>,
    zp_in: i32,
    zp_out: i32,
    input: Vec<u8>,
}

impl RandomConv {
    fn new(rng: &mut SplitMix64, kind: StageKind) -> Self {
        loop {
            let kernel = (rng.range_i64(1, 4) as usize, rng.range_i64(1, 4) as usize);
            let in_channels = rng.range_i64(1, 6) as usize;
            let out_channels = rng.range_i64(1, 6) as usize;
            let (ih, iw) = (rng.range_i64(1, 9) as usize, rng.range_i64(1, 9) as usize);
            let out = |n: usize, k: usize| -> Option<usize> {
                match kind {
                    StageKind::Down => (n + 2 >= k).then(|| (n + 2 - k) / 2 + 1),
                    StageKind::Up => (2 * n + k).checked_sub(4).filter(|&o| o >= 1),
                }
            };
            let (Some(oh), Some(ow)) = (out(ih, kernel.0), out(iw, kernel.1)) else {
                continue;
            };
            let shape = StageShape {
                kind,
                level: 0,
                norm: None,
                in_channels,
                in_height: ih,
                in_width: iw,
                out_channels,
                out_height: oh,
                out_width: ow,
                kernel,
            };
            let weights = (0..shape.weight_len())
                .map(|_| rng.next_u64() as u8)
                .collect();
            let bias = (0..out_channels)
                .map(|_| rng.range_i64(-(1 << 20), 1 << 20) as i32)
                .collect();
            let multiplier = (0..out_channels)
                .map(|_| rng.range_i64(1 << 30, (1 << 31) - 1) as i32)
                .collect();
            let shift = (0..out_channels)
                .map(|_| rng.range_i64(34, 46) as u8)
                .collect();
            let input = (0..shape.input_len())
                .map(|_| rng.next_u64() as u8)
                .collect();
            return Self {
                shape,
                weights,
                bias,
                multiplier,
                shift,
                zp_in: rng.range_i64(-128, 127) as i32,
                zp_out: rng.range_i64(-128, 127) as i32,
                input,
            };
        }
    }

    /// Byte images of the per-channel arrays, kept alive by the caller.
    fn bytes(&self) -> (Vec<u8>, Vec<u8>) {
        (le_i32(&self.bias), le_i32(&self.multiplier))
    }

    fn layer<'a>(&'a self, bias: &'a [u8], multiplier: &'a [u8]) -> ConvLayer<'a> {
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

    fn weight(&self, o: usize, c: usize, ky: usize, kx: usize) -> f64 {
        let (kh, kw) = self.shape.kernel;
        self.weights[((o * self.shape.in_channels + c) * kh + ky) * kw + kx] as i8 as f64
    }

    fn centred_input(&self, c: usize, y: usize, x: usize) -> f64 {
        let s = &self.shape;
        (self.input[(c * s.in_height + y) * s.in_width + x] as i8 as i32 - self.zp_in) as f64
    }

    /// Accumulators in f64 (exact: every value is an integer below 2^53).
    /// Down: the input is explicitly zero-padded and every tap summed. Up:
    /// every input element is scattered into a padded output, then cropped.
    fn accumulators(&self) -> Vec<f64> {
        let s = &self.shape;
        let (kh, kw) = s.kernel;
        let mut acc = vec![0f64; s.output_len()];
        match s.kind {
            StageKind::Down => {
                let (ph, pw) = (s.in_height + 2, s.in_width + 2);
                let mut padded = vec![0f64; s.in_channels * ph * pw];
                for c in 0..s.in_channels {
                    for y in 0..s.in_height {
                        for x in 0..s.in_width {
                            padded[(c * ph + y + 1) * pw + x + 1] = self.centred_input(c, y, x);
                        }
                    }
                }
                for o in 0..s.out_channels {
                    for y in 0..s.out_height {
                        for x in 0..s.out_width {
                            let mut a = 0f64;
                            for c in 0..s.in_channels {
                                for ky in 0..kh {
                                    for kx in 0..kw {
                                        a += self.weight(o, c, ky, kx)
                                            * padded[(c * ph + 2 * y + ky) * pw + 2 * x + kx];
                                    }
                                }
                            }
                            acc[(o * s.out_height + y) * s.out_width + x] = a;
                        }
                    }
                }
            }
            StageKind::Up => {
                let (ph, pw) = (2 * s.in_height + kh, 2 * s.in_width + kw);
                for o in 0..s.out_channels {
                    let mut full = vec![0f64; ph * pw];
                    for c in 0..s.in_channels {
                        for iy in 0..s.in_height {
                            for ix in 0..s.in_width {
                                let v = self.centred_input(c, iy, ix);
                                for ky in 0..kh {
                                    for kx in 0..kw {
                                        full[(2 * iy + ky) * pw + 2 * ix + kx] +=
                                            self.weight(o, c, ky, kx) * v;
                                    }
                                }
                            }
                        }
                    }
                    // Output (y, x) is padded position (y + 1, x + 1).
                    for y in 0..s.out_height {
                        for x in 0..s.out_width {
                            acc[(o * s.out_height + y) * s.out_width + x] =
                                full[(y + 1) * pw + x + 1];
                        }
                    }
                }
            }
        }
        for (i, a) in acc.iter_mut().enumerate() {
            *a += self.bias[i / (s.out_height * s.out_width)] as f64;
        }
        acc
    }

    /// Expected output bytes and saturation count.
    fn expected(&self) -> (Vec<u8>, u64) {
        let s = &self.shape;
        let plane = s.out_height * s.out_width;
        let mut saturated = 0;
        let out = self
            .accumulators()
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                let o = i / plane;
                let v = exact_requantize(a as i64, self.multiplier[o], self.shift[o] as i32)
                    + self.zp_out as i64;
                saturated += u64::from(!(-128..=127).contains(&v));
                v.clamp(-128, 127) as i8 as u8
            })
            .collect();
        (out, saturated)
    }
}

fn check_conv(kind: StageKind, seed: u64) {
    let mut rng = SplitMix64::new(seed);
    let mut total_saturated = 0;
    for case in 0..400 {
        let c = RandomConv::new(&mut rng, kind);
        let (bias, multiplier) = c.bytes();
        let layer = c.layer(&bias, &multiplier);
        assert!(layer.is_consistent());
        let (expected, saturated) = c.expected();
        total_saturated += saturated;
        for (name, k) in backends() {
            let mut out = vec![0u8; c.shape.output_len()];
            let got = match kind {
                StageKind::Down => k.conv(&layer, &c.input, &mut out),
                StageKind::Up => k.conv_transposed(&layer, &c.input, &mut out),
            };
            assert_eq!(out, expected, "{name} case {case}: {:?}", c.shape);
            assert_eq!(got, saturated, "{name} case {case} saturation count");
        }
    }
    // The random layers exercise saturation, but not everywhere.
    assert!(total_saturated > 0);
}

#[test]
fn conv_matches_exact_reference() {
    check_conv(StageKind::Down, 11);
}

#[test]
fn transposed_conv_matches_exact_reference() {
    check_conv(StageKind::Up, 12);
}

/// A random two-part normalisation layer and its float expectation.
struct RandomNorm {
    channels: usize,
    split: usize,
    pixels: usize,
    data: Vec<u8>,
    part_scale: [f64; 2],
    part_zp: [i32; 2],
    gamma: Vec<f64>,
    beta: Vec<f64>,
    activation: Activation,
    out_scale: f64,
    out_zp: i32,
}

impl RandomNorm {
    fn new(rng: &mut SplitMix64) -> Self {
        let split = rng.range_i64(1, 5) as usize;
        let parts = rng.range_i64(1, 2) as usize;
        let channels = if parts == 2 {
            split + rng.range_i64(1, 5) as usize
        } else {
            split
        };
        let pixels = rng.range_i64(2, 300) as usize;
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

    fn part(&self, c: usize) -> usize {
        usize::from(c >= self.split)
    }

    /// Float instance norm of the dequantized input, affine, activation,
    /// quantized to the output scale.
    fn expected(&self) -> Vec<i32> {
        let n = self.pixels;
        let mut out = Vec::with_capacity(self.data.len());
        for c in 0..self.channels {
            let p = self.part(c);
            let x: Vec<f64> = self.data[c * n..(c + 1) * n]
                .iter()
                .map(|&b| self.part_scale[p] * (b as i8 as i32 - self.part_zp[p]) as f64)
                .collect();
            let mean = x.iter().sum::<f64>() / n as f64;
            let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
            for v in x {
                let y = (v - mean) / (var + 1e-5).sqrt() * self.gamma[c] + self.beta[c];
                let y = match self.activation {
                    Activation::Relu => y.max(0.0),
                    Activation::LeakyRelu => {
                        if y < 0.0 {
                            0.2 * y
                        } else {
                            y
                        }
                    }
                };
                out.push(((y / self.out_scale).round() as i32 + self.out_zp).clamp(-128, 127));
            }
        }
        out
    }

    fn params(&self) -> (Vec<u8>, Vec<u8>, Vec<u8>, [Epsilon; 2]) {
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
}

#[test]
fn norm_act_and_skip_concat_match_float_instance_norm() {
    let mut rng = SplitMix64::new(13);
    let mut values = 0usize;
    let mut mismatches = 0usize;
    let mut concatenations = 0;
    for case in 0..300 {
        let r = RandomNorm::new(&mut rng);
        concatenations += usize::from(r.split < r.channels);
        let (gm, ge, beta, eps) = r.params();
        let layer = NormLayer {
            channels: r.channels,
            pixels: r.pixels,
            split: r.split,
            eps,
            activation: r.activation,
            output_zero_point: r.out_zp,
            gamma_multiplier: &gm,
            gamma_exponent: &ge,
            beta: &beta,
        };
        assert!(layer.is_consistent());
        let expected = r.expected();
        for (name, k) in backends() {
            let mut data = r.data.clone();
            k.norm_act(&layer, &mut data);
            for (i, (&got, &want)) in data.iter().zip(&expected).enumerate() {
                let got = got as i8 as i32;
                assert!(
                    (got - want).abs() <= 1,
                    "{name} case {case} value {i}: {got} vs {want} ({} pixels, scales {:?})",
                    r.pixels,
                    r.part_scale
                );
                mismatches += usize::from(got != want);
                values += 1;
            }
        }
    }
    println!("norm: {mismatches} of {values} values off by one");
    // Both single tensors and two-part skip concatenations were checked.
    assert!(concatenations > 50 && concatenations < 250);
    // Off-by-one only where the float value is within rounding noise (about
    // 2^-16 of a step) of a half step: essentially never.
    assert!(mismatches * 10_000 < values, "{mismatches} of {values}");
}

#[test]
fn norm_act_counts_saturation_and_handles_constant_channels() {
    // A constant channel normalises to 0: the output is beta alone.
    let pixels = 16;
    let data = vec![(-7i8) as u8; pixels];
    let (gm, ge) = split_q31(10_000.0);
    let gm = le_i32(&[gm]);
    let ge = [ge as i8 as u8];
    let beta = le_i32(&[5 << NORM_FRACTION_BITS]);
    let layer = NormLayer {
        channels: 1,
        pixels,
        split: 1,
        eps: [Epsilon::from_f64(1.0), Epsilon::default()],
        activation: Activation::LeakyRelu,
        output_zero_point: -3,
        gamma_multiplier: &gm,
        gamma_exponent: &ge,
        beta: &beta,
    };
    for (_, k) in backends() {
        let mut d = data.clone();
        assert_eq!(k.norm_act(&layer, &mut d), 0);
        assert!(d.iter().all(|&b| b as i8 == 2), "{d:?}");
        // One outlier with a huge gain saturates both ways.
        let mut d = data.clone();
        d[0] = 100;
        let clipped = k.norm_act(&layer, &mut d);
        assert_eq!(d[0] as i8, 127);
        assert!(d[1..].iter().all(|&b| b as i8 == -128));
        assert_eq!(clipped, pixels as u64);
    }
}

#[test]
fn smlad_matches_the_instruction_definition() {
    use cat_int8::kernels::dsp::{pack, smlad};
    // The Arm definition: both signed 16-bit products and the accumulator
    // summed exactly, the low 32 bits written back.
    let definition = |a: u32, b: u32, acc: i32| -> i32 {
        let half =
            |w: u32, top: bool| (if top { w >> 16 } else { w & 0xFFFF }) as u16 as i16 as i64;
        let sum = acc as i64 + half(a, false) * half(b, false) + half(a, true) * half(b, true);
        (sum & 0xFFFF_FFFF) as u32 as i32
    };
    let mut rng = SplitMix64::new(21);
    let extremes = [0u32, 0x8000_8000, 0x7FFF_7FFF, 0xFFFF_FFFF, 0x8000_7FFF];
    for &a in &extremes {
        for &b in &extremes {
            for acc in [0, i32::MAX, i32::MIN, -1] {
                assert_eq!(
                    smlad(a, b, acc),
                    definition(a, b, acc),
                    "{a:#x} {b:#x} {acc}"
                );
            }
        }
    }
    for _ in 0..100_000 {
        let (a, b) = (rng.next_u64() as u32, rng.next_u64() as u32);
        let acc = rng.next_u64() as i32;
        assert_eq!(
            smlad(a, b, acc),
            definition(a, b, acc),
            "{a:#x} {b:#x} {acc}"
        );
    }
    // pack puts the first value in the low half, sign bits included.
    assert_eq!(pack(-1, 2), 0x0002_FFFF);
    assert_eq!(pack(-32768, 32767), 0x7FFF_8000);
    assert_eq!(
        smlad(pack(-128, 127), pack(255, -255), 7),
        7 - 128 * 255 - 127 * 255
    );
}
