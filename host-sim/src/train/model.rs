//! The CAT U-Net in burn: its configuration, seeded initialisation and forward pass.
//!
//! The network is the paper's pix2pix-style U-Net, configured by `cat-int8`'s
//! [`UNetConfig`] (the same type the int8 engine and the model files use). With
//! `L = levels` and `f(i) = min(base_features * 2^i, feature_cap)`:
//!
//! * down level 0: `conv(in -> f(0))`; down level `i >= 1`: instance norm (affine),
//!   LeakyReLU(0.2), `conv(f(i-1) -> f(i))`. All convolutions have stride 2 and
//!   padding 1; the innermost one (`i = L - 1`) has the configured kernel, the
//!   others 4 x 4. The output of down level `i` is `d_i`.
//! * up level `i` (from `L - 1` down to 0): instance norm (affine), ReLU, transposed
//!   convolution (same kernel as down level `i`) of `d_(L-1)` for the innermost
//!   level, else of `[d_i, u_(i+1)]` (the skip first); it outputs `f(i-1)` channels
//!   (`u_i`), or `out_channels` followed by `tanh` at level 0. With a residual output
//!   ([`UNetConfig::residual`]) `tanh` gives a correction added to the input:
//!   `clamp(x + 2 tanh(z), -1, 1)` in the normalised space, i.e.
//!   `clamp(v + tanh(z), 0, 1)` on the image `v`, as `cat-int8` computes it.
//! * Dropout2d(0.5), training only, after the down and the up convolution of the
//!   `dropout_levels` innermost levels (the paper: its three 512 -> 512 levels).
//!
//! The network works in the normalised space `[-1, 1]` (`x = (v - 0.5) / 0.5`), on
//! `N x C x H x W` tensors. Initialisation (seeded, independent of burn's RNG):
//! convolution weights N(0, 0.02), biases 0, norm scales N(1, 0.02), shifts 0.

use super::trainer::Recipe;
use crate::rng::Rng;
use crate::{Error, Result};
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{InstanceNorm, InstanceNormConfig, PaddingConfig2d};
use burn::tensor::activation::{leaky_relu, relu};
use burn::tensor::{Device, Tensor, TensorData};
use cat_int8::UNetConfig;

/// Epsilon of the instance normalisation (PyTorch's default).
pub const NORM_EPS: f64 = 1e-5;
/// Slope of the LeakyReLU on the down path.
pub const LEAKY_SLOPE: f64 = 0.2;
/// Probability of dropping a channel in the dropout levels.
pub const DROPOUT: f64 = 0.5;

/// The networks `host-sim train --config` names: a `cat-int8` configuration and how many
/// of its innermost levels have dropout in training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NetPreset {
    /// [`UNetConfig::micro`], without dropout: with 8 features a level, dropping half the
    /// channels costs more than it regularises (training only, so the exported weights do
    /// not depend on it).
    Micro,
    /// [`UNetConfig::paper`], with dropout on its three innermost (512 -> 512) levels.
    Paper,
}

impl NetPreset {
    /// The network.
    pub const fn config(self) -> UNetConfig {
        match self {
            NetPreset::Micro => UNetConfig::micro(),
            NetPreset::Paper => UNetConfig::paper(),
        }
    }

    /// The training recipe `--config` sets by default. `paper`: the paper's (Adam with
    /// learning rate 1e-4 and pix2pix's beta1 0.5, batch 64, 100 epochs, L2 loss).
    /// `micro`: what fits the 2-core host (beta1 0.9, batch 16, 10 epochs, L2 loss).
    pub const fn recipe(self) -> Recipe {
        match self {
            NetPreset::Micro => Recipe {
                epochs: 10,
                batch: 16,
                lr: 1e-4,
                beta1: 0.9,
                grad_weight: 0.0,
            },
            NetPreset::Paper => Recipe {
                epochs: 100,
                batch: 64,
                lr: 1e-4,
                beta1: 0.5,
                grad_weight: 0.0,
            },
        }
    }

    /// Innermost levels with dropout in training.
    pub const fn dropout_levels(self) -> usize {
        match self {
            NetPreset::Micro => 0,
            NetPreset::Paper => 3,
        }
    }
}

/// Checks that `cfg` is a valid network (`cat-int8`'s checks: levels, features, channels,
/// kernels, sizes the transposed convolutions restore exactly) with at most as many
/// dropout levels as levels.
///
/// # Errors
/// [`Error::Usage`] naming the first problem.
pub fn validate(cfg: &UNetConfig, dropout_levels: usize) -> Result<()> {
    cfg.validate()
        .map_err(|e| Error::Usage(format!("network configuration: {e}")))?;
    if dropout_levels > cfg.levels as usize {
        return Err(Error::Usage(format!(
            "network configuration: {dropout_levels} dropout levels but only {} levels",
            cfg.levels
        )));
    }
    Ok(())
}

/// One down level: optional norm (every level but the first), then the convolution.
#[derive(Module, Debug)]
pub struct Down {
    /// Instance norm of the input (`None` on level 0).
    pub norm: Option<InstanceNorm>,
    /// Strided convolution.
    pub conv: Conv2d,
}

/// One up level: norm, then the transposed convolution.
#[derive(Module, Debug)]
pub struct Up {
    /// Instance norm of the input.
    pub norm: InstanceNorm,
    /// Strided transposed convolution.
    pub conv: ConvTranspose2d,
}

/// The CAT U-Net. `down[i]` and `up[i]` are level `i`.
#[derive(Module, Debug)]
pub struct UNet {
    /// Down levels, outermost first.
    pub down: Vec<Down>,
    /// Up levels, outermost first (they run innermost first).
    pub up: Vec<Up>,
    /// Levels `>= dropout_from` have dropout in training.
    pub dropout_from: usize,
    /// Residual output ([`UNetConfig::residual`]): the output is the input plus a
    /// correction.
    pub residual: bool,
}

/// A tensor of `N(mean, std)` values from `rng`.
fn normal<const D: usize>(
    rng: &mut Rng,
    shape: [usize; D],
    mean: f32,
    std: f32,
    device: &Device,
) -> Param<Tensor<D>> {
    let n = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| mean + std * rng.normal() as f32).collect();
    Param::from_data(TensorData::new(v, shape), device)
}

fn zeros(n: usize, device: &Device) -> Param<Tensor<1>> {
    Param::from_data(TensorData::new(vec![0f32; n], [n]), device)
}

fn norm(rng: &mut Rng, channels: usize, device: &Device) -> InstanceNorm {
    let mut n = InstanceNormConfig::new(channels)
        .with_epsilon(NORM_EPS)
        .init(device);
    n.gamma = Some(normal(rng, [channels], 1.0, 0.02, device));
    n.beta = Some(zeros(channels, device));
    n
}

impl UNet {
    /// A freshly initialised network for `cfg`, seeded by `seed`, on `device`, with dropout
    /// in training on its `dropout_levels` innermost levels.
    ///
    /// # Errors
    /// As [`validate`].
    pub fn new(
        cfg: &UNetConfig,
        dropout_levels: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self> {
        validate(cfg, dropout_levels)?;
        let mut rng = Rng::new(seed);
        let l = cfg.levels as usize;
        let mut down = Vec::with_capacity(l);
        let mut up = Vec::with_capacity(l);
        for i in 0..l {
            let (kh, kw) = cfg.kernel(i);
            let cin = if i == 0 {
                cfg.in_channels as usize
            } else {
                cfg.features(i - 1)
            };
            let cout = cfg.features(i);
            let mut conv = Conv2dConfig::new([cin, cout], [kh, kw])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device);
            conv.weight = normal(&mut rng, [cout, cin, kh, kw], 0.0, 0.02, device);
            conv.bias = Some(zeros(cout, device));
            let norm_in = (i > 0).then(|| norm(&mut rng, cin, device));
            down.push(Down {
                norm: norm_in,
                conv,
            });
        }
        for i in 0..l {
            let (kh, kw) = cfg.kernel(i);
            let cin = if i + 1 == l {
                cfg.features(i)
            } else {
                2 * cfg.features(i)
            };
            let cout = if i == 0 {
                cfg.out_channels as usize
            } else {
                cfg.features(i - 1)
            };
            let n = norm(&mut rng, cin, device);
            let mut conv = ConvTranspose2dConfig::new([cin, cout], [kh, kw])
                .with_stride([2, 2])
                .with_padding([1, 1])
                .init(device);
            conv.weight = normal(&mut rng, [cin, cout, kh, kw], 0.0, 0.02, device);
            conv.bias = Some(zeros(cout, device));
            up.push(Up { norm: n, conv });
        }
        Ok(UNet {
            down,
            up,
            dropout_from: l - dropout_levels,
            residual: cfg.residual,
        })
    }

    /// Inference: `N x in x H x W` in `[-1, 1]` to `N x out x H x W` in `[-1, 1]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.run(x, None)
    }

    /// Training forward pass: as [`UNet::forward`], with Dropout2d masks drawn from `rng`.
    pub fn forward_train(&self, x: Tensor<4>, rng: &mut Rng) -> Tensor<4> {
        self.run(x, Some(rng))
    }

    fn run(&self, x: Tensor<4>, mut rng: Option<&mut Rng>) -> Tensor<4> {
        let l = self.down.len();
        let mut skips: Vec<Tensor<4>> = Vec::with_capacity(l);
        let input = self.residual.then(|| x.clone());
        let mut h = x;
        for (i, d) in self.down.iter().enumerate() {
            if let Some(n) = &d.norm {
                h = leaky_relu(n.forward(h), LEAKY_SLOPE);
            }
            h = d.conv.forward(h);
            if i >= self.dropout_from {
                if let Some(r) = rng.as_deref_mut() {
                    h = dropout2d(h, r);
                }
            }
            skips.push(h.clone());
        }
        // `h` is d_(L-1); the innermost up level takes it alone.
        for i in (0..l).rev() {
            let input = if i + 1 == l {
                h
            } else {
                Tensor::cat(vec![skips[i].clone(), h], 1)
            };
            let u = &self.up[i];
            h = u.conv.forward(relu(u.norm.forward(input)));
            if i >= self.dropout_from {
                if let Some(r) = rng.as_deref_mut() {
                    h = dropout2d(h, r);
                }
            }
        }
        match input {
            Some(x) => (x + h.tanh().mul_scalar(2.0)).clamp(-1.0, 1.0),
            None => h.tanh(),
        }
    }
}

/// Zeroes whole channels with probability [`DROPOUT`] and scales the rest by
/// `1 / (1 - p)`; the mask comes from `rng`.
fn dropout2d(x: Tensor<4>, rng: &mut Rng) -> Tensor<4> {
    let [n, c, _, _] = x.dims();
    let keep = 1.0 / (1.0 - DROPOUT as f32);
    let mask: Vec<f32> = (0..n * c)
        .map(|_| if rng.unit() < DROPOUT { 0.0 } else { keep })
        .collect();
    let mask = Tensor::<4>::from_data(TensorData::new(mask, [n, c, 1, 1]), &x.device());
    x * mask
}
