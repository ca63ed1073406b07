//! Kernel correctness: every backend against independent exact references on
//! random layers. A new backend is added to `backends()`.

use cat_int8::config::{Activation, StageKind};
use cat_int8::fixed::{split_q31, Epsilon, NORM_FRACTION_BITS};
use cat_int8::kernels::fast::{Baseline, Fast, InstructionSet, Limited};
use cat_int8::kernels::mve::Mve;
use cat_int8::kernels::{dsp::Dsp, generic::Reference, Kernels, NormLayer};
use cat_int8::rng::SplitMix64;
use common::layers::{le_i32, Limits, RandomConv, RandomNorm};

mod common;

fn backends() -> Vec<(&'static str, Box<dyn Kernels>)> {
    vec![
        ("reference", Box::new(Reference)),
        ("fast", Box::new(Fast)),
        ("fast avx2", Box::new(Limited(InstructionSet::Avx2))),
        ("fast baseline", Box::new(Baseline)),
        ("dsp", Box::new(Dsp)),
        ("mve", Box::new(Mve)),
        #[cfg(feature = "tract")]
        (
            "tract",
            Box::new(cat_int8::kernels::tract::Tract::new().expect("an int8 kernel")),
        ),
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

impl RandomConv {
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
        let c = RandomConv::new(&mut rng, kind, Limits::SMALL);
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

/// Layers whose padded input passes the Helium backend's band
/// ([`cat_int8::kernels::mve::BAND`]), so that it holds a window of rows at a
/// time and moves it down (re-filling the rows past the input with the zero
/// point), both kinds; the convolution's rows are too wide for byte gather
/// offsets too.
#[test]
fn mve_band_windows_match_exact_reference() {
    use cat_int8::conformance::square;
    use cat_int8::kernels::mve::BAND;
    let mut rng = SplitMix64::new(14);
    for shape in [
        square(StageKind::Down, 16, (10, 300), 3, (5, 150)),
        square(StageKind::Up, 24, (5, 300), 3, (10, 600)),
    ] {
        let padded = shape.in_channels * (shape.in_height + 4) * (shape.in_width + 4);
        assert!(padded > BAND, "{shape:?} fits the band whole");
        check_mve(&RandomConv::with_shape(&mut rng, shape));
    }
}

/// The Helium backend's output and saturation count on `c` equal the exact reference's.
fn check_mve(c: &RandomConv) {
    let (bias, multiplier) = c.bytes();
    let layer = c.layer(&bias, &multiplier);
    let (expected, saturated) = c.expected();
    let mut out = vec![0u8; c.shape.output_len()];
    let got = match c.shape.kind {
        StageKind::Down => Mve.conv(&layer, &c.input, &mut out),
        StageKind::Up => Mve.conv_transposed(&layer, &c.input, &mut out),
    };
    assert_eq!(out, expected, "{:?}", c.shape);
    assert_eq!(got, saturated, "{:?} saturation count", c.shape);
}

/// The layers the Helium backend runs with pixels in the lanes: transposed
/// convolutions with one output channel (16 pixels) and convolutions with
/// one input channel (8 pixels): rows that end inside a block, and layers
/// too small for the blocks' reads (run the other way).
#[test]
fn mve_pixel_lanes_match_exact_reference() {
    use cat_int8::conformance::square;
    let mut rng = SplitMix64::new(15);
    for shape in [
        square(StageKind::Up, 16, (6, 10), 1, (12, 20)),
        square(StageKind::Up, 5, (3, 37), 1, (6, 74)),
        square(StageKind::Up, 2, (1, 1), 1, (2, 2)),
        square(StageKind::Down, 1, (10, 38), 3, (5, 19)),
        square(StageKind::Down, 1, (12, 16), 8, (6, 8)),
        square(StageKind::Down, 1, (2, 2), 2, (1, 1)),
    ] {
        for _ in 0..4 {
            check_mve(&RandomConv::with_shape(&mut rng, shape));
        }
    }
}

impl RandomNorm {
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
}

#[test]
fn norm_act_and_skip_concat_match_float_instance_norm() {
    let mut rng = SplitMix64::new(13);
    let mut values = 0usize;
    let mut mismatches = 0usize;
    let mut concatenations = 0;
    for case in 0..300 {
        let r = RandomNorm::new(&mut rng, 300);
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

#[test]
fn dsp_instructions_match_their_definitions() {
    use cat_int8::kernels::dsp::portable::{
        band_block, block, gather_columns, gather_rows, moments_words, pair_block, pair_block4,
        quad_block, quad_blocks, ssub16, sxtb16, unpack_columns, unpack_rows,
    };
    use cat_int8::kernels::dsp::{pack, smlad};
    // Bytes and halves taken apart by hand, the arithmetic in i64.
    let byte = |w: u32, i: u32| (w >> (8 * i)) as u8 as i8 as i16;
    let half = |w: u32, i: u32| (w >> (16 * i)) as u16 as i16 as i64;
    let mut rng = SplitMix64::new(22);
    let extremes = [0u32, 0xFFFF_FFFF, 0x8000_8000, 0x7FFF_7FFF, 0x0080_807F];
    let words: Vec<u32> = (0..20_000)
        .map(|i| match i % 8 {
            0 => extremes[i / 8 % extremes.len()],
            _ => rng.next_u64() as u32,
        })
        .collect();
    for pair in words.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        assert_eq!(sxtb16::<0>(a), pack(byte(a, 0), byte(a, 2)), "{a:#x}");
        assert_eq!(sxtb16::<8>(a), pack(byte(a, 1), byte(a, 3)), "{a:#x}");
        assert_eq!(sxtb16::<16>(a), pack(byte(a, 2), byte(a, 0)), "{a:#x}");
        assert_eq!(sxtb16::<24>(a), pack(byte(a, 3), byte(a, 1)), "{a:#x}");
        let difference = |i| (half(a, i) - half(b, i)) as u16 as u32;
        assert_eq!(
            ssub16(a, b),
            difference(0) | difference(1) << 16,
            "{a:#x} {b:#x}"
        );
    }
    // The blocks: every sum in i64, kept modulo 2^32 as SMLAD does.
    let dot = |acc: i32, terms: &mut dyn Iterator<Item = (u32, u32)>| -> i32 {
        let sum = terms.fold(acc as i64, |s, (x, w)| {
            s + half(x, 0) * half(w, 0) + half(x, 1) * half(w, 1)
        });
        sum as u32 as i32
    };
    for len in (4..=64).step_by(4) {
        let x: Vec<u32> = (0..len).map(|_| rng.next_u64() as u32).collect();
        let w: Vec<u32> = (0..len).map(|_| rng.next_u64() as u32).collect();
        let acc = [1, -2, i32::MAX, i32::MIN];
        let got = block(&x, &w, acc);
        for (j, i) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let terms = &mut (0..len / 2).map(|k| (x[2 * k + i], w[2 * k + j]));
            assert_eq!(got[2 * j + i], dot(acc[2 * j + i], terms), "{len} {j} {i}");
        }
    }
    let band: Vec<u16> = (0..400).map(|_| rng.next_u64() as u16).collect();
    for rows in 0..20 {
        let (start, stride) = (rows % 5, 3 + rows % 7);
        let w: Vec<u32> = (0..2 * rows).map(|_| rng.next_u64() as u32).collect();
        let acc = [7, -7, 0, 1 << 30];
        let got = band_block(&band, start, stride, &w, acc);
        let pixel = |k: usize, i: usize| {
            let at = start + k * stride + i;
            band[at] as u32 | (band[at + 1] as u32) << 16
        };
        for (j, i) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let terms = &mut (0..rows).map(|k| (pixel(k, i), w[2 * k + j]));
            assert_eq!(got[2 * j + i], dot(acc[2 * j + i], terms), "{rows} {j} {i}");
        }
    }
    // The pair-band blocks: rows 7 words apart, 0 to 3 blocks 3 words apart.
    let pairs: Vec<u32> = (0..200).map(|_| rng.next_u64() as u32).collect();
    for rows in 0..20 {
        let (start, blocks) = (rows % 5, rows % 4);
        let w: Vec<u32> = (0..2 * rows).map(|_| rng.next_u64() as u32).collect();
        let acc = [3, -3, i32::MIN, 1 << 30];
        let mut got = [[0; 4]; 3];
        pair_block::<7>(&pairs, start, 3, &w, acc, blocks, |b, sums| got[b] = sums);
        for (b, got) in got[..blocks].iter().enumerate() {
            let at = start + 3 * b;
            for (j, i) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let terms = &mut (0..rows).map(|k| (pairs[at + 7 * k + i], w[2 * k + j]));
                assert_eq!(
                    got[2 * j + i],
                    dot(acc[2 * j + i], terms),
                    "{rows} {b} {j} {i}"
                );
            }
        }
        pair_block4::<7>(&pairs, start, 3, &w, acc, blocks, |b, sums| got[b] = sums);
        for (b, got) in got[..blocks].iter().enumerate() {
            let at = start + 3 * b;
            for i in 0..4 {
                let terms = &mut (0..rows).map(|k| (pairs[at + 7 * k + i], w[2 * k]));
                assert_eq!(got[i], dot(acc[i], terms), "{rows} {b} {i}");
            }
        }
    }
    // The 4 x 2 block: rows 4 (a convolution's weights) and 9 words apart.
    for rows in 0..20 {
        let b: Vec<u32> = (0..2 * rows).map(|_| rng.next_u64() as u32).collect();
        let acc = [5, -5, i32::MAX, i32::MIN, 0, 1, -1 << 30, 1 << 30];
        let check = |got: [i32; 8], stride: usize| {
            for (j, i) in (0..2).flat_map(|j| (0..4).map(move |i| (j, i))) {
                let terms = &mut (0..rows).map(|k| (pairs[stride * k + i], b[2 * k + j]));
                assert_eq!(got[4 * j + i], dot(acc[4 * j + i], terms), "{rows} {j} {i}");
            }
        };
        check(quad_block::<4>(&pairs, &b, acc), 4);
        check(quad_block::<9>(&pairs, &b, acc), 9);
    }
    // Blocks of them: three blocks, a 5 words on, b 2 on, rows of sums 32 words apart; the
    // sums of both layouts where they belong, nothing else written.
    let rows = 6;
    let b: Vec<u32> = (0..2 * rows + 4).map(|_| rng.next_u64() as u32).collect();
    let init = [9, -9, 1, 2, 3, 4, 5, 6];
    for pixels in [true, false] {
        let mut out = [i32::MIN; 128];
        if pixels {
            quad_blocks::<4, 32, true>(&pairs, 5, &b, 2, rows, 3, &init, &mut out);
        } else {
            quad_blocks::<4, 32, false>(&pairs, 5, &b, 2, rows, 3, &init, &mut out);
        }
        let mut written = 0;
        for (n, j, i) in
            (0..3).flat_map(|n| (0..2).flat_map(move |j| (0..4).map(move |i| (n, j, i))))
        {
            let terms = &mut (0..rows).map(|k| (pairs[5 * n + 4 * k + i], b[2 * n + 2 * k + j]));
            let at = if pixels {
                8 * n + 32 * j + 2 * i
            } else {
                2 * n + 32 * i + j
            };
            assert_eq!(out[at], dot(init[4 * j + i], terms), "{pixels} {n} {j} {i}");
            written += 1;
        }
        assert_eq!(
            out.iter().filter(|&&v| v != i32::MIN).count(),
            written,
            "{pixels}"
        );
    }
    // The weights' unpacking: bytes taken apart by hand.
    let bytes: Vec<u8> = (0..96).map(|_| rng.next_u64() as u8).collect();
    let pair = |f: &[u8], i: usize, j: usize| pack(f[i] as i8 as i16, f[j] as i8 as i16);
    let mut dst = [0u32; 48];
    unpack_rows::<4>(&bytes[..48], &bytes[48..], &mut dst);
    for r in 0..12 {
        let (f0, f1) = (&bytes[4 * r..], &bytes[48 + 4 * r..]);
        let want = [
            pair(f0, 0, 2),
            pair(f1, 0, 2),
            pair(f0, 1, 3),
            pair(f1, 1, 3),
        ];
        assert_eq!(dst[4 * r..][..4], want, "{r}");
    }
    // ... and rows 8 words apart, from word 2 on: six rows, the words
    // between untouched.
    let mut dst = [u32::MAX; 48];
    unpack_rows::<8>(&bytes[..48], &bytes[48..], &mut dst[2..]);
    for r in 0..6 {
        let (f0, f1) = (&bytes[4 * r..], &bytes[48 + 4 * r..]);
        let want = [
            u32::MAX,
            u32::MAX,
            pair(f0, 0, 2),
            pair(f1, 0, 2),
            u32::MAX,
            u32::MAX,
            pair(f0, 1, 3),
            pair(f1, 1, 3),
        ];
        assert_eq!(dst[8 * r..][..8], want, "{r}");
    }
    let (mut d0, mut d1) = ([0u32; 10], [0u32; 10]);
    unpack_columns(&bytes[3..], &bytes[50..], 9, &mut d0, &mut d1);
    for c in 0..5 {
        let (f0, f1) = (&bytes[3 + 9 * c..], &bytes[50 + 9 * c..]);
        assert_eq!(d0[2 * c..][..2], [pair(f0, 3, 1), pair(f1, 3, 1)], "{c}");
        assert_eq!(d1[2 * c..][..2], [pair(f0, 2, 0), pair(f1, 2, 0)], "{c}");
    }
    // The moments and bounds of whole words, lane by lane.
    for len in 0..40 {
        let values = &bytes[len..][..len];
        let (hi, lo) = (rng.next_u64() as u32, rng.next_u64() as u32);
        let (sum, squares, got_hi, got_lo) = moments_words(values, hi, lo);
        let words = &values[..len / 4 * 4];
        let q = |b: &u8| *b as i8 as i32;
        assert_eq!(sum, words.iter().map(q).sum::<i32>(), "{len}");
        assert_eq!(
            squares,
            words.iter().map(|b| q(b) * q(b)).sum::<i32>(),
            "{len}"
        );
        for i in 0..4 {
            let lane = words.iter().skip(i).step_by(4).map(|&b| b as i8);
            let byte = |w: u32| (w >> (8 * i)) as u8 as i8;
            assert_eq!(
                byte(got_hi),
                lane.clone().fold(byte(hi), i8::max),
                "{len} {i}"
            );
            assert_eq!(byte(got_lo), lane.fold(byte(lo), i8::min), "{len} {i}");
        }
    }
    // The pixel pairs of two pixels two columns apart, channels 11 bytes
    // apart, every sixth word pair.
    let zp = pack(-3, 100);
    let mut dst = [0u32; 28];
    gather_columns(&bytes, 5, 11, zp, &mut dst, 6);
    let centred = |at: usize, i: usize, j: usize| {
        let c = |k: usize| (bytes[at + k] as i8 as i16).wrapping_sub(zp as u16 as i16);
        let high = (bytes[at + j] as i8 as i16).wrapping_sub((zp >> 16) as u16 as i16);
        pack(c(i), high)
    };
    for c in 0..5 {
        let at = 5 + 11 * c;
        let want = [
            centred(at, 0, 2),
            centred(at + 2, 0, 2),
            centred(at, 1, 3),
            centred(at + 2, 1, 3),
        ];
        assert_eq!(dst[6 * c..][..4], want, "{c}");
    }
    // ... and at every kernel row: 3 rows 9 bytes apart, 2 channels 30
    // apart.
    let mut rows = [0u32; 24];
    gather_rows(&bytes, 4, 9, 30, 3, zp, &mut rows);
    for (c, ky) in (0..2).flat_map(|c| (0..3).map(move |ky| (c, ky))) {
        let at = 4 + 30 * c + 9 * ky;
        let want = [
            centred(at, 0, 2),
            centred(at + 2, 0, 2),
            centred(at, 1, 3),
            centred(at + 2, 1, 3),
        ];
        assert_eq!(rows[4 * (3 * c + ky)..][..4], want, "{c} {ky}");
    }
    // smlad is the block of one pair step.
    assert_eq!(
        block(&[pack(2, 3), 0, 0, 0], &[pack(5, 7), 0, 0, 0], [1, 0, 0, 0])[0],
        smlad(pack(2, 3), pack(5, 7), 1)
    );
}
