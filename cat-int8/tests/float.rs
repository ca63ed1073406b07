//! The float reference against straightforward f64 implementations of the
//! PyTorch semantics, including a recursive U-Net written like pix2pix's
//! nested blocks (independent of the crate's flat stage order).

mod common;

use cat_int8::config::{Activation, StageKind, StageShape, UNetConfig};
use cat_int8::float::{self, conv2d, conv_transpose2d, instance_norm_act, FloatModel};
use cat_int8::rng::SplitMix64;
use cat_int8::RunError;
use common::smooth_image;

/// PyTorch Conv2d(k, stride 2, padding 1), f64, explicit zero padding.
fn naive_conv(s: &StageShape, x: &[f64], w: &[f32], b: &[f32]) -> Vec<f64> {
    let (kh, kw) = s.kernel;
    let get = |c: usize, y: isize, xx: isize| {
        if y < 0 || xx < 0 || y >= s.in_height as isize || xx >= s.in_width as isize {
            0.0
        } else {
            x[(c * s.in_height + y as usize) * s.in_width + xx as usize]
        }
    };
    let mut out = vec![0.0; s.output_len()];
    for o in 0..s.out_channels {
        for y in 0..s.out_height {
            for xx in 0..s.out_width {
                let mut a = b[o] as f64;
                for c in 0..s.in_channels {
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let wv = w[((o * s.in_channels + c) * kh + ky) * kw + kx] as f64;
                            a += wv * get(c, (2 * y + ky) as isize - 1, (2 * xx + kx) as isize - 1);
                        }
                    }
                }
                out[(o * s.out_height + y) * s.out_width + xx] = a;
            }
        }
    }
    out
}

/// PyTorch ConvTranspose2d(k, stride 2, padding 1), f64, by its definition:
/// every input element scatters `x * W[in][out]` to `2 i - 1 + k`.
fn naive_conv_transpose(s: &StageShape, x: &[f64], w: &[f32], b: &[f32]) -> Vec<f64> {
    let (kh, kw) = s.kernel;
    let mut out = vec![0.0; s.output_len()];
    for (i, v) in out.iter_mut().enumerate() {
        *v = b[i / (s.out_height * s.out_width)] as f64;
    }
    for c in 0..s.in_channels {
        for iy in 0..s.in_height {
            for ix in 0..s.in_width {
                let v = x[(c * s.in_height + iy) * s.in_width + ix];
                for o in 0..s.out_channels {
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let oy = (2 * iy + ky) as isize - 1;
                            let ox = (2 * ix + kx) as isize - 1;
                            if oy < 0
                                || ox < 0
                                || oy >= s.out_height as isize
                                || ox >= s.out_width as isize
                            {
                                continue;
                            }
                            let wv = w[((c * s.out_channels + o) * kh + ky) * kw + kx] as f64;
                            out[(o * s.out_height + oy as usize) * s.out_width + ox as usize] +=
                                wv * v;
                        }
                    }
                }
            }
        }
    }
    out
}

fn naive_norm(x: &[f64], pixels: usize, gamma: &[f32], beta: &[f32], act: Activation) -> Vec<f64> {
    let mut out = Vec::with_capacity(x.len());
    for (c, ch) in x.chunks(pixels).enumerate() {
        let mean = ch.iter().sum::<f64>() / pixels as f64;
        let var = ch.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / pixels as f64;
        for v in ch {
            let y = (v - mean) / (var + 1e-5).sqrt() * gamma[c] as f64 + beta[c] as f64;
            out.push(match act {
                Activation::Relu => y.max(0.0),
                Activation::LeakyRelu => {
                    if y < 0.0 {
                        0.2 * y
                    } else {
                        y
                    }
                }
            });
        }
    }
    out
}

fn random_shape(rng: &mut SplitMix64, kind: StageKind) -> StageShape {
    let limits = cat_int8::conformance::Limits {
        channels: 5,
        side: 9,
    };
    cat_int8::conformance::random_shape(rng, kind, limits)
}

#[test]
fn float_layers_match_naive_definitions() {
    let mut rng = SplitMix64::new(21);
    for kind in [StageKind::Down, StageKind::Up] {
        for _ in 0..300 {
            let s = random_shape(&mut rng, kind);
            let x: Vec<f32> = (0..s.input_len())
                .map(|_| rng.normal(0.0, 1.0) as f32)
                .collect();
            let w: Vec<f32> = (0..s.weight_len())
                .map(|_| rng.normal(0.0, 0.5) as f32)
                .collect();
            let b: Vec<f32> = (0..s.out_channels)
                .map(|_| rng.normal(0.0, 0.5) as f32)
                .collect();
            let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
            let (got, want) = match kind {
                StageKind::Down => (conv2d(&s, &x, &w, &b), naive_conv(&s, &x64, &w, &b)),
                StageKind::Up => (
                    conv_transpose2d(&s, &x, &w, &b),
                    naive_conv_transpose(&s, &x64, &w, &b),
                ),
            };
            for (g, w) in got.iter().zip(&want) {
                assert!((*g as f64 - w).abs() < 1e-5, "{s:?}: {g} vs {w}");
            }
        }
    }
}

#[test]
fn instance_norm_normalises_each_channel() {
    let mut rng = SplitMix64::new(22);
    let (channels, pixels) = (5, 200);
    let x: Vec<f32> = (0..channels * pixels)
        .map(|i| (3.0 * (i / pixels) as f64 + rng.normal(0.0, 0.1 + (i / pixels) as f64)) as f32)
        .collect();
    let mut y = x.clone();
    let ones = vec![1.0; channels];
    let zeros = vec![0.0; channels];
    // LeakyReLU with unit gamma: the non-negative part is the plain norm.
    instance_norm_act(&mut y, pixels, &ones, &zeros, Activation::LeakyRelu);
    let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let want = naive_norm(&x64, pixels, &ones, &zeros, Activation::LeakyRelu);
    for (g, w) in y.iter().zip(&want) {
        assert!((*g as f64 - w).abs() < 1e-5);
    }
    let gamma: Vec<f32> = (0..channels).map(|c| 0.5 + c as f32).collect();
    let beta: Vec<f32> = (0..channels).map(|c| c as f32 - 2.0).collect();
    let mut y = x.clone();
    instance_norm_act(&mut y, pixels, &gamma, &beta, Activation::Relu);
    let want = naive_norm(&x64, pixels, &gamma, &beta, Activation::Relu);
    for (g, w) in y.iter().zip(&want) {
        assert!((*g as f64 - w).abs() < 1e-4);
    }
    assert!(y.iter().all(|&v| v >= 0.0));
}

/// The U-Net as pix2pix nests it: block(i) returns concat(x, up(sub(down(x)))).
fn naive_block(m: &FloatModel, level: usize, x: &[f64]) -> Vec<f64> {
    let levels = m.config().levels as usize;
    let shapes = m.shapes().stages();
    let (ds, dp) = (&shapes[level], &m.stages()[level]);
    let input = match (ds.norm, dp.norm()) {
        (Some(n), Some(p)) => naive_norm(x, n.pixels, p.gamma(), p.beta(), Activation::LeakyRelu),
        _ => x.to_vec(),
    };
    let d = naive_conv(ds, &input, dp.weight(), dp.bias());
    let inner = if level + 1 == levels {
        d
    } else {
        naive_block(m, level + 1, &d)
    };
    let (us, up) = (
        &shapes[2 * levels - 1 - level],
        &m.stages()[2 * levels - 1 - level],
    );
    let n = us.norm.unwrap();
    let a = naive_norm(
        &inner,
        n.pixels,
        up.norm().unwrap().gamma(),
        up.norm().unwrap().beta(),
        Activation::Relu,
    );
    let u = naive_conv_transpose(us, &a, up.weight(), up.bias());
    if level == 0 {
        u
    } else {
        let mut cat = x.to_vec();
        cat.extend(u);
        cat
    }
}

#[test]
fn forward_matches_nested_unet_in_f64() {
    let mut config = UNetConfig::micro();
    config.levels = 3;
    config.base_features = 3;
    config.feature_cap = 5;
    config.in_channels = 2;
    config.out_channels = 3;
    config.height = 12;
    config.width = 16;
    for seed in 0..3 {
        let m = common::random_model(config, seed);
        let image = smooth_image(2, 12, 16, seed);
        let got = m.forward(&image).unwrap();
        let x: Vec<f64> = image.iter().map(|&p| (p as f64 - 0.5) / 0.5).collect();
        let z = naive_block(&m, 0, &x);
        let mut worst = 0f64;
        for (g, z) in got.iter().zip(&z) {
            let want = (z.tanh() * 0.5 + 0.5).clamp(0.0, 1.0);
            worst = worst.max((*g as f64 - want).abs());
        }
        println!("seed {seed}: max |f32 forward - f64 nested U-Net| = {worst:.2e}");
        assert!(worst < 1e-5, "{worst}");
    }
}

#[test]
fn forward_checks_input_and_maps_to_unit_range() {
    let config = common::small_config(3);
    let m = common::random_model(config, 4);
    assert_eq!(
        m.forward(&[0.5; 10]),
        Err(RunError::InputLength {
            expected: config.input_len(),
            found: 10
        })
    );
    let image = smooth_image(3, 24, 32, 4);
    let y = m.forward(&image).unwrap();
    assert_eq!(y.len(), config.output_len());
    assert!(y.iter().all(|v| (0.0..=1.0).contains(v)));
    assert_eq!(m.forward(&image).unwrap(), y, "deterministic");
    let pixels = common::to_u8(&image);
    let out = m.forward_u8(&pixels).unwrap();
    assert_eq!(
        out,
        float::output_to_u8(&m.forward(&float::input_from_u8(&pixels)).unwrap())
    );
    assert_eq!(
        float::output_to_u8(&[0.0, 0.5, 1.0, 2.0]),
        vec![0, 128, 255, 255]
    );
    assert_eq!(float::output_from_pre_tanh(100.0), 1.0);
}

#[test]
fn random_init_follows_the_reference() {
    let config = common::small_config(3);
    let m = FloatModel::random(config, 5).unwrap();
    assert_eq!(m, FloatModel::random(config, 5).unwrap());
    assert_ne!(m, FloatModel::random(config, 6).unwrap());
    let weights: Vec<f64> = m
        .stages()
        .iter()
        .flat_map(|s| s.weight())
        .map(|&v| v as f64)
        .collect();
    let mean = weights.iter().sum::<f64>() / weights.len() as f64;
    let std =
        (weights.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / weights.len() as f64).sqrt();
    assert!(
        mean.abs() < 1e-3 && (std - 0.02).abs() < 1e-3,
        "{mean} {std}"
    );
    let gammas: Vec<f64> = m
        .stages()
        .iter()
        .filter_map(|s| s.norm())
        .flat_map(|n| n.gamma())
        .map(|&v| v as f64)
        .collect();
    let gmean = gammas.iter().sum::<f64>() / gammas.len() as f64;
    assert!((gmean - 1.0).abs() < 0.01 && gammas.iter().all(|g| (g - 1.0).abs() < 0.1));
    assert!(m
        .stages()
        .iter()
        .all(|s| s.bias().iter().all(|&b| b == 0.0)));
    assert!(m
        .stages()
        .iter()
        .filter_map(|s| s.norm())
        .all(|n| n.beta().iter().all(|&b| b == 0.0)));
}
