//! The float (f32) model: the `.catf` file the trainer exports, a seeded
//! initialisation, and the float reference forward pass (host only).
//!
//! # Tensors
//!
//! Each stage (execution order, see [`crate::config`]) holds, in this order:
//! the normalisation's `gamma` and `beta` (absent for stage 0; one value per
//! input channel), the weights, and the biases (one per output channel).
//! Down-stage weights are `[out][in][rows][cols]` (PyTorch `Conv2d`), up-stage
//! weights `[in][out][rows][cols]` (PyTorch `ConvTranspose2d`), as PyTorch and
//! burn store them. The `.catf` file stores exactly these tensors in exactly
//! this order (`docs/model-format.md`).
//!
//! # Forward pass (inference mode)
//!
//! Input: f32 planar CHW in `[0, 1]`, normalised as `(x - 0.5) / 0.5`.
//! Instance normalisation uses the biased variance and `eps = 1e-5`
//! ([`EPS`]), with its statistics in f64; LeakyReLU has slope 0.2; dropout is
//! off. The output `tanh(z) * 0.5 + 0.5` is clamped to `[0, 1]`; with a
//! residual output ([`UNetConfig::residual`]) it is `x + tanh(z)` for the
//! input `x` (in `[0, 1]`, before normalisation), clamped. Every
//! operation has a fixed order and uses `libm` for `tanh`, so the result is
//! the same bits on every platform.

mod forward;

pub use forward::{conv2d, conv_transpose2d, instance_norm_act};

use crate::config::{ConfigError, Shapes, StageKind, UNetConfig};
use crate::crc32;
use crate::format::{
    check_envelope, decode_config, encode_config, u32_at, FormatError, CONFIG_LEN,
};
use crate::rng::SplitMix64;
use crate::run::RunError;
use std::path::{Path, PathBuf};
use std::vec::Vec;

/// First four bytes of a float model file.
pub const MAGIC: [u8; 4] = *b"CATF";
/// The float file version this crate reads and writes.
pub const VERSION: u16 = 1;
/// Bytes of the float file header.
pub const HEADER_LEN: usize = 32;
/// Instance normalisation epsilon.
pub const EPS: f64 = 1e-5;
/// Standard deviation of the reference initialisation.
pub const INIT_STD: f64 = 0.02;

/// Called after each stage of [`FloatModel::forward_observed`] with the stage
/// index, the convolution's input and its output.
pub type StageObserver<'a> = dyn FnMut(usize, &[f32], &[f32]) + 'a;

/// Affine parameters of an instance normalisation.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatNorm {
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

impl FloatNorm {
    /// Scales, one per channel.
    pub fn gamma(&self) -> &[f32] {
        &self.gamma
    }
    /// Scales, mutable.
    pub fn gamma_mut(&mut self) -> &mut [f32] {
        &mut self.gamma
    }
    /// Shifts, one per channel.
    pub fn beta(&self) -> &[f32] {
        &self.beta
    }
    /// Shifts, mutable.
    pub fn beta_mut(&mut self) -> &mut [f32] {
        &mut self.beta
    }
}

/// The float parameters of one stage. The lengths are fixed by the
/// configuration; only the values can change.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatStage {
    norm: Option<FloatNorm>,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl FloatStage {
    /// The normalisation (absent for stage 0).
    pub fn norm(&self) -> Option<&FloatNorm> {
        self.norm.as_ref()
    }
    /// The normalisation, mutable.
    pub fn norm_mut(&mut self) -> Option<&mut FloatNorm> {
        self.norm.as_mut()
    }
    /// Weights (layout in the module documentation).
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }
    /// Weights, mutable.
    pub fn weight_mut(&mut self) -> &mut [f32] {
        &mut self.weight
    }
    /// Biases, one per output channel.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
    /// Biases, mutable.
    pub fn bias_mut(&mut self) -> &mut [f32] {
        &mut self.bias
    }
    /// The stage's tensors in file order.
    fn tensors(&self) -> impl Iterator<Item = &[f32]> {
        let (g, b) = match &self.norm {
            Some(n) => (&n.gamma[..], &n.beta[..]),
            None => (&[][..], &[][..]),
        };
        [g, b, &self.weight[..], &self.bias[..]].into_iter()
    }
    fn tensors_mut(&mut self) -> impl Iterator<Item = &mut [f32]> {
        let (g, b): (&mut [f32], &mut [f32]) = match &mut self.norm {
            Some(n) => (&mut n.gamma, &mut n.beta),
            None => (&mut [], &mut []),
        };
        [g, b, &mut self.weight[..], &mut self.bias[..]].into_iter()
    }
}

/// A float CAT model.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatModel {
    config: UNetConfig,
    shapes: Shapes,
    stages: Vec<FloatStage>,
}

/// A model file could not be read or written.
#[derive(Debug)]
#[non_exhaustive]
pub enum FileError {
    /// The file system failed.
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The contents are not a valid model.
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: FormatError,
    },
}

impl core::fmt::Display for FileError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FileError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            FileError::Format { path, source } => write!(f, "{}: {source}", path.display()),
        }
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            FileError::Io { source, .. } => Some(source),
            FileError::Format { source, .. } => Some(source),
        }
    }
}

impl FloatModel {
    /// A model of `config` with zero weights and biases, unit scales and zero
    /// shifts.
    ///
    /// # Errors
    /// The configuration's [`ConfigError`].
    pub fn zeros(config: UNetConfig) -> Result<Self, ConfigError> {
        let shapes = config.shapes()?;
        let stages = shapes
            .stages()
            .iter()
            .map(|s| FloatStage {
                norm: s.norm.map(|n| FloatNorm {
                    gamma: std::vec![1.0; n.channels],
                    beta: std::vec![0.0; n.channels],
                }),
                weight: std::vec![0.0; s.weight_len()],
                bias: std::vec![0.0; s.out_channels],
            })
            .collect();
        Ok(Self {
            config,
            shapes,
            stages,
        })
    }

    /// The reference initialisation, seeded: weights `N(0, 0.02)`, biases 0,
    /// normalisation scales `N(1, 0.02)`, shifts 0. Values are drawn stage by
    /// stage in execution order, `gamma` before the weights.
    ///
    /// # Errors
    /// The configuration's [`ConfigError`].
    pub fn random(config: UNetConfig, seed: u64) -> Result<Self, ConfigError> {
        let mut model = Self::zeros(config)?;
        let mut rng = SplitMix64::new(seed);
        for stage in &mut model.stages {
            if let Some(n) = &mut stage.norm {
                for g in &mut n.gamma {
                    *g = rng.normal(1.0, INIT_STD) as f32;
                }
            }
            for w in &mut stage.weight {
                *w = rng.normal(0.0, INIT_STD) as f32;
            }
        }
        Ok(model)
    }

    /// The configuration.
    pub fn config(&self) -> UNetConfig {
        self.config
    }

    /// The stage shapes.
    pub fn shapes(&self) -> &Shapes {
        &self.shapes
    }

    /// The stages in execution order.
    pub fn stages(&self) -> &[FloatStage] {
        &self.stages
    }

    /// The stages, mutable (values only).
    pub fn stages_mut(&mut self) -> &mut [FloatStage] {
        &mut self.stages
    }

    /// Number of f32 values in the file (equals the parameter count).
    pub fn value_count(&self) -> usize {
        self.stages
            .iter()
            .flat_map(|s| s.tensors())
            .map(|t| t.len())
            .sum()
    }

    /// Encodes the `.catf` file.
    pub fn to_bytes(&self) -> Vec<u8> {
        let count = self.value_count();
        let total = HEADER_LEN + 4 * count + 4;
        let mut out = Vec::with_capacity(total);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(HEADER_LEN as u16).to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(count as u32).to_le_bytes());
        out.extend_from_slice(&encode_config(&self.config));
        for t in self.stages.iter().flat_map(|s| s.tensors()) {
            for v in t {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        let crc = crc32(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    /// Decodes a `.catf` file.
    ///
    /// # Errors
    /// A [`FormatError`]: truncation, magic, version, trailing bytes, CRC,
    /// an invalid configuration, a value count that does not match it, or a
    /// non-finite value.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, FormatError> {
        check_envelope(bytes, MAGIC, VERSION, HEADER_LEN)?;
        if crate::format::u16_at(bytes, 6) as usize != HEADER_LEN {
            return Err(FormatError::Inconsistent("header length"));
        }
        let mut block = [0u8; CONFIG_LEN];
        block.copy_from_slice(&bytes[16..16 + CONFIG_LEN]);
        let config = decode_config(&block)?;
        // Every size is checked against the bytes at hand before anything is allocated, so
        // a small file declaring a huge network is an error, not a huge allocation.
        let count = config.parameter_count()?;
        if u64::from(u32_at(bytes, 12)) != count {
            return Err(FormatError::Inconsistent(
                "value count does not match the configuration",
            ));
        }
        if (bytes.len() as u64) != HEADER_LEN as u64 + 4 * count + 4 {
            return Err(FormatError::Inconsistent(
                "length does not match the configuration",
            ));
        }
        let mut model = Self::zeros(config)?;
        debug_assert_eq!(model.value_count() as u64, count);
        let mut at = HEADER_LEN;
        for (s, stage) in model.stages.iter_mut().enumerate() {
            for t in stage.tensors_mut() {
                for v in t.iter_mut() {
                    *v = f32::from_bits(u32_at(bytes, at));
                    if !v.is_finite() {
                        return Err(FormatError::BadStage {
                            stage: s,
                            what: "non-finite parameter",
                        });
                    }
                    at += 4;
                }
            }
        }
        Ok(model)
    }

    /// Reads a `.catf` file.
    ///
    /// # Errors
    /// [`FileError`] naming the file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, FileError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| FileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes).map_err(|source| FileError::Format {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Writes a `.catf` file.
    ///
    /// # Errors
    /// [`FileError::Io`] naming the file.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), FileError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_bytes()).map_err(|source| FileError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Runs the network on `input` (f32 planar CHW in `[0, 1]`) and calls
    /// `observer(stage, conv_input, conv_output)` after each stage's
    /// convolution; the input of stage 0 is the normalised image, that of the
    /// other stages the normalised, activated tensor. Returns the pre-`tanh`
    /// output.
    ///
    /// # Errors
    /// [`RunError::InputLength`] when `input` has the wrong length.
    pub fn forward_observed(
        &self,
        input: &[f32],
        observer: &mut StageObserver<'_>,
    ) -> Result<Vec<f32>, RunError> {
        let config = self.config;
        if input.len() != config.input_len() {
            return Err(RunError::InputLength {
                expected: config.input_len(),
                found: input.len(),
            });
        }
        let levels = config.levels as usize;
        let x: Vec<f32> = input.iter().map(|&p| (p - 0.5) / 0.5).collect();
        let mut skips: Vec<Vec<f32>> = Vec::with_capacity(levels);
        let mut current = x;
        let mut up: Vec<f32> = Vec::new();
        for (s, (shape, stage)) in self.shapes.stages().iter().zip(&self.stages).enumerate() {
            let mut conv_in = match shape.kind {
                StageKind::Down => current.clone(),
                StageKind::Up if s == levels => skips.pop().unwrap_or_default(),
                StageKind::Up => {
                    let mut cat = skips.pop().unwrap_or_default();
                    cat.extend_from_slice(&up);
                    cat
                }
            };
            if let (Some(n), Some(norm)) = (shape.norm, &stage.norm) {
                instance_norm_act(
                    &mut conv_in,
                    n.pixels,
                    &norm.gamma,
                    &norm.beta,
                    n.activation,
                );
            }
            let out = match shape.kind {
                StageKind::Down => conv2d(shape, &conv_in, &stage.weight, &stage.bias),
                StageKind::Up => conv_transpose2d(shape, &conv_in, &stage.weight, &stage.bias),
            };
            observer(s, &conv_in, &out);
            match shape.kind {
                StageKind::Down => {
                    skips.push(out.clone());
                    current = out;
                }
                StageKind::Up => up = out,
            }
        }
        Ok(up)
    }

    /// Runs the network: f32 planar CHW in `[0, 1]` to the same, clamped.
    ///
    /// # Errors
    /// [`RunError::InputLength`] when `input` has the wrong length.
    pub fn forward(&self, input: &[f32]) -> Result<Vec<f32>, RunError> {
        let z = self.forward_observed(input, &mut |_, _, _| {})?;
        Ok(self.output(input, &z))
    }

    /// The output image from the network's `input` and its pre-`tanh` output
    /// `z` (as [`FloatModel::forward_observed`] returns it):
    /// [`output_from_pre_tanh`] of each value, or with a residual output
    /// [`residual_output`] of each input value and its correction.
    pub fn output(&self, input: &[f32], z: &[f32]) -> Vec<f32> {
        if self.config.residual {
            input
                .iter()
                .zip(z)
                .map(|(&x, &z)| residual_output(x, z))
                .collect()
        } else {
            z.iter().copied().map(output_from_pre_tanh).collect()
        }
    }

    /// [`FloatModel::forward`] on u8 pixels (`p / 255` in, `round(255 y)` out).
    ///
    /// # Errors
    /// [`RunError::InputLength`] when `input` has the wrong length.
    pub fn forward_u8(&self, input: &[u8]) -> Result<Vec<u8>, RunError> {
        Ok(output_to_u8(&self.forward(&input_from_u8(input))?))
    }
}

/// The network's output value for a pre-`tanh` value:
/// `clamp(tanh(z) * 0.5 + 0.5, 0, 1)`.
pub fn output_from_pre_tanh(z: f32) -> f32 {
    (libm::tanhf(z) * 0.5 + 0.5).clamp(0.0, 1.0)
}

/// The residual network's output value for an input value `x` and a
/// pre-`tanh` value `z`: `clamp(x + tanh(z), 0, 1)`.
pub fn residual_output(x: f32, z: f32) -> f32 {
    (x + libm::tanhf(z)).clamp(0.0, 1.0)
}

/// u8 pixels to f32 in `[0, 1]` (`p / 255`).
pub fn input_from_u8(pixels: &[u8]) -> Vec<f32> {
    pixels.iter().map(|&p| p as f32 / 255.0).collect()
}

/// f32 values in `[0, 1]` to u8 pixels (`round(255 y)`, clamped).
pub fn output_to_u8(values: &[f32]) -> Vec<u8> {
    values
        .iter()
        .map(|&y| libm::roundf(y.clamp(0.0, 1.0) * 255.0) as u8)
        .collect()
}
