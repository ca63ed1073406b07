//! The CAT U-Net in burn: its configuration, seeded initialisation and forward pass.
//!
//! The network is the one of `REFERENCE.md` section 1 and of `cat-int8`'s
//! `UNetConfig`. With `L = levels` and `f(i) = min(base_features * 2^i, feature_cap)`:
//!
//! * down level 0: `conv(in -> f(0))`; down level `i >= 1`: instance norm (affine),
//!   LeakyReLU(0.2), `conv(f(i-1) -> f(i))`. All convolutions have stride 2 and
//!   padding 1; the innermost one (`i = L - 1`) has the configured kernel, the
//!   others 4 x 4. The output of down level `i` is `d_i`.
//! * up level `i` (from `L - 1` down to 0): instance norm (affine), ReLU, transposed
//!   convolution (same kernel as down level `i`) of `d_(L-1)` for the innermost
//!   level, else of `[d_i, u_(i+1)]` (the skip first); it outputs `f(i-1)` channels
//!   (`u_i`), or `out_channels` followed by `tanh` at level 0.
//! * Dropout2d(0.5), training only, after the down and the up convolution of the
//!   `dropout_levels` innermost levels (the paper: its three 512 -> 512 levels).
//!
//! The network works in the normalised space `[-1, 1]` (`x = (v - 0.5) / 0.5`), on
//! `N x C x H x W` tensors. Initialisation (seeded, independent of burn's RNG):
//! convolution weights N(0, 0.02), biases 0, norm scales N(1, 0.02), shifts 0.

use super::rng::Rng;
use crate::{Error, Result};
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{InstanceNorm, InstanceNormConfig, PaddingConfig2d};
use burn::tensor::activation::{leaky_relu, relu};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Kernel side of every (transposed) convolution but the innermost.
pub const KERNEL: usize = 4;
/// Epsilon of the instance normalisation (PyTorch's default).
pub const NORM_EPS: f64 = 1e-5;
/// Slope of the LeakyReLU on the down path.
pub const LEAKY_SLOPE: f64 = 0.2;
/// Probability of dropping a channel in the dropout levels.
pub const DROPOUT: f64 = 0.5;

/// Shape and size of a CAT U-Net.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Down-sampling levels `L` (at least 2).
    pub levels: usize,
    /// Features of the first level.
    pub base_features: usize,
    /// Upper bound on the features of any level.
    pub feature_cap: usize,
    /// Channels of the input image (1 gray, 3 RGB).
    pub in_channels: usize,
    /// Channels of the output image (1 gray, 3 RGB).
    pub out_channels: usize,
    /// Input and output height, pixels.
    pub height: usize,
    /// Input and output width, pixels.
    pub width: usize,
    /// Kernel `(rows, cols)` of the innermost level.
    pub innermost_kernel: (usize, usize),
    /// How many innermost levels have dropout (training only).
    pub dropout_levels: usize,
}

impl NetConfig {
    /// The paper's network: 7 levels, 64 features capped at 512, RGB to RGB, 192 x 256,
    /// innermost kernel (3, 4), dropout on the three innermost levels.
    pub fn paper() -> Self {
        NetConfig {
            levels: 7,
            base_features: 64,
            feature_cap: 512,
            in_channels: 3,
            out_channels: 3,
            height: 192,
            width: 256,
            innermost_kernel: (3, 4),
            dropout_levels: 3,
        }
    }

    /// The microcontroller network, as `cat-int8`'s `UNetConfig::micro()`: 6 levels,
    /// 8 features capped at 64, gray to gray, 96 x 128, innermost kernel (3, 4). It has
    /// no dropout: with 8 features a level, dropping half the channels costs more than
    /// it regularises (training-only, so the exported weights do not depend on it).
    pub fn micro() -> Self {
        NetConfig {
            levels: 6,
            base_features: 8,
            feature_cap: 64,
            in_channels: 1,
            out_channels: 1,
            height: 96,
            width: 128,
            innermost_kernel: (3, 4),
            dropout_levels: 0,
        }
    }

    /// The named configuration (`paper` or `micro`).
    ///
    /// # Errors
    /// [`Error::Usage`] for any other name.
    pub fn by_name(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "micro" => Ok(Self::micro()),
            _ => Err(Error::Usage(format!(
                "unknown network configuration {name:?} (known: paper, micro)"
            ))),
        }
    }

    /// Features of level `i`: `min(base_features * 2^i, feature_cap)`.
    pub fn features(&self, i: usize) -> usize {
        let mut f = self.base_features;
        for _ in 0..i {
            if f >= self.feature_cap {
                break;
            }
            f *= 2;
        }
        f.min(self.feature_cap)
    }

    /// Kernel `(rows, cols)` of level `i`.
    pub fn kernel(&self, i: usize) -> (usize, usize) {
        if i + 1 == self.levels {
            self.innermost_kernel
        } else {
            (KERNEL, KERNEL)
        }
    }

    /// `(rows, cols)` of `d_i`, the output of down level `i`.
    pub fn level_size(&self, i: usize) -> (usize, usize) {
        let (mut h, mut w) = (self.height, self.width);
        for l in 0..=i {
            let (kh, kw) = self.kernel(l);
            h = (h + 2 - kh) / 2 + 1;
            w = (w + 2 - kw) / 2 + 1;
        }
        (h, w)
    }

    /// Checks that every level is well formed: at least 2 levels, non-zero features and
    /// channels, and sizes that the transposed convolutions restore exactly.
    ///
    /// # Errors
    /// [`Error::Usage`] naming the first problem.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::Usage(format!("network configuration: {msg}")));
        if self.levels < 2 {
            return bad(format!("needs at least 2 levels, got {}", self.levels));
        }
        if self.base_features == 0 || self.feature_cap < self.base_features {
            return bad(format!(
                "base features {} must be positive and at most the cap {}",
                self.base_features, self.feature_cap
            ));
        }
        if self.in_channels == 0 || self.out_channels == 0 {
            return bad("image channels must be positive".into());
        }
        let (kh, kw) = self.innermost_kernel;
        if !(1..=4).contains(&kh) || !(1..=4).contains(&kw) {
            return bad(format!("innermost kernel {kh}x{kw} must be 1 to 4 a side"));
        }
        if self.dropout_levels > self.levels {
            return bad(format!(
                "{} dropout levels but only {} levels",
                self.dropout_levels, self.levels
            ));
        }
        let (mut h, mut w) = (self.height, self.width);
        for i in 0..self.levels {
            let (kh, kw) = self.kernel(i);
            if h + 2 < kh || w + 2 < kw {
                return bad(format!(
                    "level {i} input {h}x{w} is smaller than its kernel"
                ));
            }
            let (ho, wo) = ((h + 2 - kh) / 2 + 1, (w + 2 - kw) / 2 + 1);
            // A transposed convolution gives back (n - 1) * 2 - 2 + k.
            if (ho - 1) * 2 + kh - 2 != h || (wo - 1) * 2 + kw - 2 != w {
                return bad(format!(
                    "level {i}: {h}x{w} does not halve exactly with a {kh}x{kw} kernel"
                ));
            }
            (h, w) = (ho, wo);
        }
        Ok(())
    }

    /// Number of trainable parameters (weights, biases, norm scales and shifts).
    pub fn param_count(&self) -> usize {
        let l = self.levels;
        let mut n = 0;
        for i in 0..l {
            let (kh, kw) = self.kernel(i);
            let k = kh * kw;
            // Down: the norm of d_(i-1) (scale and shift) and the convolution.
            let down_in = if i == 0 {
                self.in_channels
            } else {
                n += 2 * self.features(i - 1);
                self.features(i - 1)
            };
            n += down_in * self.features(i) * k + self.features(i);
            // Up: the norm of its input and the transposed convolution.
            let up_in = if i + 1 == l {
                self.features(i)
            } else {
                2 * self.features(i)
            };
            let up_out = if i == 0 {
                self.out_channels
            } else {
                self.features(i - 1)
            };
            n += 2 * up_in + up_in * up_out * k + up_out;
        }
        n
    }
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
    let v: Vec<f32> = (0..n).map(|_| mean + std * rng.normal()).collect();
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
    /// A freshly initialised network for `cfg`, seeded by `seed`, on `device`.
    ///
    /// # Errors
    /// As [`NetConfig::validate`].
    pub fn new(cfg: &NetConfig, seed: u64, device: &Device) -> Result<Self> {
        cfg.validate()?;
        let mut rng = Rng::new(seed);
        let l = cfg.levels;
        let mut down = Vec::with_capacity(l);
        let mut up = Vec::with_capacity(l);
        for i in 0..l {
            let (kh, kw) = cfg.kernel(i);
            let cin = if i == 0 {
                cfg.in_channels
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
                cfg.out_channels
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
            dropout_from: l - cfg.dropout_levels,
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
        h.tanh()
    }
}

/// Zeroes whole channels with probability [`DROPOUT`] and scales the rest by
/// `1 / (1 - p)`; the mask comes from `rng`.
fn dropout2d(x: Tensor<4>, rng: &mut Rng) -> Tensor<4> {
    let [n, c, _, _] = x.dims();
    let keep = 1.0 / (1.0 - DROPOUT as f32);
    let mask: Vec<f32> = (0..n * c)
        .map(|_| if rng.uniform() < DROPOUT { 0.0 } else { keep })
        .collect();
    let mask = Tensor::<4>::from_data(TensorData::new(mask, [n, c, 1, 1]), &x.device());
    x * mask
}
