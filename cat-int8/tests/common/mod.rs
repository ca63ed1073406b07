//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod layers;

use cat_int8::rng::SplitMix64;

/// A smooth random image, planar CHW in [0, 1]: two octaves of bilinearly
/// interpolated random grids (cells of 16 and 4 pixels) plus a little noise.
pub fn smooth_image(channels: usize, height: usize, width: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let mut out = vec![0f32; channels * height * width];
    for c in 0..channels {
        let plane = &mut out[c * height * width..(c + 1) * height * width];
        for (cell, amplitude) in [(16usize, 0.8f64), (4, 0.2)] {
            let gh = height / cell + 2;
            let gw = width / cell + 2;
            let grid: Vec<f64> = (0..gh * gw).map(|_| rng.uniform()).collect();
            for y in 0..height {
                for x in 0..width {
                    let fy = y as f64 / cell as f64;
                    let fx = x as f64 / cell as f64;
                    let (y0, x0) = (fy as usize, fx as usize);
                    let (ty, tx) = (fy - y0 as f64, fx - x0 as f64);
                    let g = |yy: usize, xx: usize| grid[yy * gw + xx];
                    let v = g(y0, x0) * (1.0 - ty) * (1.0 - tx)
                        + g(y0, x0 + 1) * (1.0 - ty) * tx
                        + g(y0 + 1, x0) * ty * (1.0 - tx)
                        + g(y0 + 1, x0 + 1) * ty * tx;
                    plane[y * width + x] += (amplitude * v) as f32;
                }
            }
        }
        for v in plane.iter_mut() {
            *v = (*v + 0.02 * rng.normal(0.0, 1.0) as f32).clamp(0.0, 1.0);
        }
    }
    out
}

/// u8 pixels of an image in [0, 1].
pub fn to_u8(image: &[f32]) -> Vec<u8> {
    image
        .iter()
        .map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect()
}

/// PSNR in dB of `a` against `b`, both in [0, 1].
pub fn psnr(a: &[f32], b: &[f32]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = x as f64 - y as f64;
            d * d
        })
        .sum::<f64>()
        / a.len() as f64;
    cat_int8::quant::psnr_db(mse, 1.0)
}

/// A small configuration that keeps the paper's structure (innermost 3 x 4
/// -> 2 x 2 with a (3, 4) kernel): 4 levels, 4 features capped at 16, 24 x 32.
pub fn small_config(channels: u8) -> cat_int8::UNetConfig {
    let mut c = cat_int8::UNetConfig::micro();
    c.levels = 4;
    c.base_features = 4;
    c.feature_cap = 16;
    c.in_channels = channels;
    c.out_channels = channels;
    c.height = 24;
    c.width = 32;
    c
}

/// A random float model with the reference initialisation, then biases and
/// norm shifts drawn from N(0, 0.1) so that every parameter path is used.
pub fn random_model(config: cat_int8::UNetConfig, seed: u64) -> cat_int8::float::FloatModel {
    let mut m = cat_int8::float::FloatModel::random(config, seed).unwrap();
    let mut rng = SplitMix64::new(seed ^ 0xABCD);
    for st in m.stages_mut() {
        for b in st.bias_mut() {
            *b = rng.normal(0.0, 0.1) as f32;
        }
        if let Some(n) = st.norm_mut() {
            for b in n.beta_mut() {
                *b = rng.normal(0.0, 0.1) as f32;
            }
        }
    }
    m
}

/// `count` smooth calibration frames for `config`, quantized to u8 levels
/// (as real frames are), seeds from `first`.
pub fn frames(config: &cat_int8::UNetConfig, first: u64, count: u64) -> Vec<Vec<f32>> {
    (first..first + count)
        .map(|s| {
            let img = smooth_image(
                config.in_channels as usize,
                config.height as usize,
                config.width as usize,
                s,
            );
            to_u8(&img).iter().map(|&p| p as f32 / 255.0).collect()
        })
        .collect()
}

/// Rewrites the CRC-32 at the end of a blob after an edit.
pub fn fix_crc(blob: &mut [u8]) {
    let n = blob.len() - 4;
    let crc = cat_int8::crc32(&blob[..n]);
    blob[n..].copy_from_slice(&crc.to_le_bytes());
}
