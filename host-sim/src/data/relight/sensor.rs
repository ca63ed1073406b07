//! The camera that records the relit radiance: exposure gain, white balance, sensor
//! noise, response curve, display gamma, 8-bit quantisation.

use super::shade::INPUT_GAMMA;
use crate::rng::Rng;

/// A camera response: linear `x` in `[0, 1]` to display `y = c(x^(1 / gamma))` with the
/// contrast curve `c(y) = y + m (y^2 (3 - 2 y) - y)`, monotone for `|m| <= 1`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Response {
    /// Encoding gamma.
    pub gamma: f32,
    /// Contrast `m` (0: a pure power law; positive: S-shaped, negative: flatter).
    pub contrast: f32,
}

impl Response {
    /// The inverse of the input linearisation ([`INPUT_GAMMA`], no contrast), so an
    /// unchanged radiance gives back the input image.
    pub const NEUTRAL: Response = Response {
        gamma: INPUT_GAMMA,
        contrast: 0.0,
    };

    /// Display value of linear `x` (clamped to `[0, 1]`).
    pub fn apply(&self, x: f32) -> f32 {
        let y = libm::powf(x.clamp(0.0, 1.0), 1.0 / self.gamma);
        y + self.contrast * (y * y * (3.0 - 2.0 * y) - y)
    }
}

/// Signal-dependent Gaussian noise on linear values: `sigma^2 = read^2 + shot x`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Noise {
    /// Read-noise standard deviation (linear units).
    pub read: f32,
    /// Shot-noise variance per unit signal.
    pub shot: f32,
}

/// Everything between radiance and the 8-bit file.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Sensor {
    /// Exposure gain on radiance.
    pub gain: f32,
    /// Per-channel gains (R, G, B).
    pub white_balance: [f32; 3],
    /// Sensor noise, if any.
    pub noise: Option<Noise>,
    /// Response curve.
    pub response: Response,
    /// Power applied to the display value (1: none).
    pub display_gamma: f32,
}

impl Sensor {
    /// Gain 1, neutral white balance, no noise, [`Response::NEUTRAL`], no display gamma.
    pub const NEUTRAL: Sensor = Sensor {
        gain: 1.0,
        white_balance: [1.0; 3],
        noise: None,
        response: Response::NEUTRAL,
        display_gamma: 1.0,
    };

    /// Records linear RGB `radiance` (interleaved) as 8-bit RGB:
    /// `x = gain wb_c L + sigma(x) N(0, 1)`, `y = response(x)^display_gamma`,
    /// `v = round(255 clamp(y, 0, 1))`. Noise samples are drawn from `rng` in sample order.
    pub fn record(&self, radiance: &[f32], rng: &mut Rng) -> Vec<u8> {
        radiance
            .iter()
            .enumerate()
            .map(|(k, &l)| {
                let mut x = self.gain * self.white_balance[k % 3] * l;
                if let Some(n) = &self.noise {
                    let var = n.read * n.read + n.shot * x.max(0.0);
                    x += (var.sqrt() as f64 * rng.normal()) as f32;
                }
                let mut y = self.response.apply(x);
                if self.display_gamma != 1.0 {
                    y = libm::powf(y.clamp(0.0, 1.0), self.display_gamma);
                }
                (255.0 * y.clamp(0.0, 1.0) + 0.5) as u8
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::relight::shade::linear_table;

    #[test]
    fn neutral_sensor_gives_back_every_input_value() {
        let table = linear_table();
        let lin: Vec<f32> = (0..=255u8)
            .flat_map(|v| [table[usize::from(v)]; 3])
            .collect();
        let out = Sensor::NEUTRAL.record(&lin, &mut Rng::new(1));
        let want: Vec<u8> = (0..=255u8).flat_map(|v| [v; 3]).collect();
        assert_eq!(out, want);
    }

    #[test]
    fn responses_are_monotone_and_keep_their_ends() {
        for contrast in [-1.0, -0.5, 0.0, 0.7, 1.0] {
            let r = Response {
                gamma: 1.8,
                contrast,
            };
            let ys: Vec<f32> = (0..=100).map(|i| r.apply(i as f32 / 100.0)).collect();
            assert!(ys.windows(2).all(|w| w[1] >= w[0]), "m {contrast}");
            assert!(ys[0].abs() < 1e-6 && (ys[100] - 1.0).abs() < 1e-6);
        }
    }
}
