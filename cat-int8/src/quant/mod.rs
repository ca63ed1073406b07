//! Post-training quantization: a [`FloatModel`] and calibration frames in, an
//! int8 blob and a report out (host only).
//!
//! # What is quantized how
//!
//! * The image: fixed, `q = p - 128` with scale `1 / 127.5` (see
//!   [`mod@crate::run`]). The half-step offset `(q + 0.5) / 127.5` is folded into
//!   the first stage's bias as `0.5 * sum(w)`; it is exact inside the image
//!   and off by half a step of the missing taps at its border.
//! * Every other activation tensor (each convolution output, each
//!   normalisation output) gets one scale and zero point, from its values over
//!   the calibration frames run through the float reference, by the chosen
//!   [`RangeMethod`], then widened by [`QuantOptions::headroom`] (see
//!   below). The range always contains 0. The pre-`tanh` output's range is
//!   clipped to `[-3.2, 3.2]`: beyond `|z| = 3.12` the u8 output no longer
//!   changes (for a residual output `[-3.5, 3.5]`: the correction
//!   `255 tanh(z)` stops changing beyond `|z| = 3.46`).
//! * Weights: symmetric, per output channel (or per tensor), with `2^(b-1) - 1`
//!   levels each side for `b` = 8, 6 or 4 bits (always stored as int8).
//! * Biases: `round(b / (input_scale * weight_scale))`, after optional bias
//!   correction (the mean over the calibration frames of the output error each
//!   stage's weight rounding causes, measured on float inputs, is subtracted).
//! * Requantization: `input_scale * weight_scale / output_scale` as a Q0.31
//!   multiplier and shift ([`crate::fixed::quantize_multiplier`]).
//! * Normalisation: `gamma / output_scale` as mantissa and exponent,
//!   `beta / output_scale` with 16 fraction bits, and per input part
//!   `E = N^2 eps / input_scale^2`.
//! * The `tanh` table maps each pre-`tanh` int8 value to its u8 output pixel;
//!   for a residual output the correction table maps it to the correction
//!   `round(255 tanh(z))` that the runner adds to the input pixel.
//!
//! # Headroom: why ranges are wider than the calibration needs
//!
//! Every convolution output but the last is consumed only by an instance
//! normalisation (the next stage's, and the skip's), and the up path's
//! normalised tensors are heavy-tailed: a channel's variance, which scales
//! every one of its pixels, is dominated by a few large values. Frames with
//! content the calibration set lacks (for the micro CAT calibrated on two
//! scenes: the high-contrast stripes and checkers of other scenes) drive
//! those tails past the calibrated range, up to 3 to 5 times it. A clipped
//! tail is not a local error: it shrinks the channel's variance, so the next
//! normalisation rescales *all* its pixels, and the error spreads over the
//! whole image. The remedy is a calibration set that covers the content
//! (every training scene and condition, see `host-sim quantize`); as a
//! margin for what it still misses, [`QuantOptions::headroom`] widens every
//! chosen range by a factor ([`DEFAULT_HEADROOM`], 1.25: it costs
//! `20 log10 1.25 = 1.9` dB of SQNR per tensor and keeps values up to 1.25
//! times the calibration's reach). [`check()`] measures, per stage, how much
//! of a frame set a model clips and what SQNR it keeps.

mod check;
mod range;

pub use check::{check, psnr_db, CheckReport, StageCheck, TensorError};
pub use range::{affine, Histogram, MinMax, BINS};

use crate::config::{NormShape, StageKind, StageShape};
use crate::fixed::{quantize_multiplier, split_q31, Epsilon, NORM_FRACTION_BITS};
use crate::float::{conv2d, conv_transpose2d, FloatModel, FloatNorm, EPS};
use crate::format::{
    FormatError, Model, OutputMap, QuantConv, QuantNorm, QuantStage, QuantizedModel, MAX_BIAS,
    MAX_CORRECTION, MAX_GAMMA_EXPONENT, TANH_LEN,
};
use crate::plan::MemoryReport;
use crate::run::RunError;
use std::string::String;
use std::vec::Vec;

/// Scale of the int8 image: `real = (q + 0.5) * INPUT_SCALE` for `q = p - 128`.
pub const INPUT_SCALE: f64 = 1.0 / 127.5;
/// The pre-`tanh` range is clipped to `[-TANH_CLIP, TANH_CLIP]`.
pub const TANH_CLIP: f64 = 3.2;
/// The pre-`tanh` range of a residual output is clipped to
/// `[-RESIDUAL_CLIP, RESIDUAL_CLIP]`.
pub const RESIDUAL_CLIP: f64 = 3.5;

/// How an activation tensor's range is chosen from its calibration values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RangeMethod {
    /// The smallest and largest values seen.
    MinMax,
    /// The given percentile (e.g. `99.99`) of each tail.
    Percentile(f64),
    /// The range minimising the expected squared quantization error of the
    /// calibration histogram (clipping plus rounding), searched over
    /// `alpha * [min, max]`.
    Mse,
}

/// Granularity of the weight scales.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightGranularity {
    /// One scale per output channel.
    PerChannel,
    /// One scale per stage.
    PerTensor,
}

/// Quantizer settings.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct QuantOptions {
    /// Activation range method.
    pub activation_range: RangeMethod,
    /// Weight scale granularity.
    pub weight_granularity: WeightGranularity,
    /// Weight bits: 8, 6 or 4.
    pub weight_bits: u8,
    /// Subtract the mean output error of weight rounding from the biases.
    pub bias_correction: bool,
    /// Every activation range chosen by `activation_range` is multiplied by
    /// this factor, at least 1 (see the module documentation).
    pub headroom: f64,
}

/// Default [`QuantOptions::headroom`].
pub const DEFAULT_HEADROOM: f64 = 1.25;

impl Default for QuantOptions {
    /// MSE-optimal ranges with [`DEFAULT_HEADROOM`], per-channel 8-bit
    /// weights, no bias correction.
    fn default() -> Self {
        Self {
            activation_range: RangeMethod::Mse,
            weight_granularity: WeightGranularity::PerChannel,
            weight_bits: 8,
            bias_correction: false,
            headroom: DEFAULT_HEADROOM,
        }
    }
}

/// Why quantization failed.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum QuantError {
    /// No calibration frames were given.
    NoCalibration,
    /// A calibration frame has the wrong number of values.
    FrameLength {
        /// Frame index.
        index: usize,
        /// Values expected (`in_channels * height * width`).
        expected: usize,
        /// Values found.
        found: usize,
    },
    /// A calibration frame holds a NaN or infinity.
    NonFiniteFrame {
        /// Frame index.
        index: usize,
    },
    /// A model parameter is NaN or infinite.
    NonFiniteModel {
        /// Stage.
        stage: usize,
    },
    /// `weight_bits` is not 8, 6 or 4.
    WeightBits(u8),
    /// The percentile is not in `(50, 100]`.
    Percentile(f64),
    /// The headroom is below 1 or not finite.
    Headroom(f64),
    /// The produced blob did not pass [`Model::parse`] (a quantizer bug).
    Format(FormatError),
}

impl core::fmt::Display for QuantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            QuantError::NoCalibration => write!(f, "no calibration frames"),
            QuantError::FrameLength {
                index,
                expected,
                found,
            } => write!(
                f,
                "calibration frame {index} has {found} values, the model takes {expected}"
            ),
            QuantError::NonFiniteFrame { index } => {
                write!(f, "calibration frame {index} holds a non-finite value")
            }
            QuantError::NonFiniteModel { stage } => {
                write!(
                    f,
                    "stage {stage} of the float model holds a non-finite value"
                )
            }
            QuantError::WeightBits(b) => write!(f, "weight bits must be 8, 6 or 4, not {b}"),
            QuantError::Percentile(p) => write!(f, "percentile must be in (50, 100], not {p}"),
            QuantError::Headroom(h) => {
                write!(f, "headroom must be a number of at least 1, not {h}")
            }
            QuantError::Format(e) => write!(f, "quantized blob rejected: {e}"),
        }
    }
}

impl std::error::Error for QuantError {}

/// Quantization of one activation tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorReport {
    /// Smallest and largest calibration values.
    pub observed: (f32, f32),
    /// The chosen range.
    pub range: (f32, f32),
    /// Scale (`real = scale * (q - zero_point)`).
    pub scale: f32,
    /// Zero point.
    pub zero_point: i8,
}

/// Quantization of one stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageReport {
    /// Down or up.
    pub kind: StageKind,
    /// U-Net level.
    pub level: u8,
    /// The normalisation output (the convolution's input), if any.
    pub norm_output: Option<TensorReport>,
    /// The convolution output.
    pub conv_output: TensorReport,
    /// Smallest and largest weight scale.
    pub weight_scale: (f32, f32),
    /// Largest bias change by bias correction, in float units.
    pub bias_correction: f32,
}

/// What the quantizer did.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantReport {
    /// Options used.
    pub options: QuantOptions,
    /// Calibration frames used.
    pub frames: usize,
    /// Per stage, execution order.
    pub stages: Vec<StageReport>,
    /// Flash and RAM of the configuration.
    pub memory: MemoryReport,
}

impl core::fmt::Display for QuantReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        writeln!(
            f,
            "quantized with {:?} ranges x {} headroom, {:?} {}-bit weights, bias correction {}, {} calibration frames",
            self.options.activation_range,
            self.options.headroom,
            self.options.weight_granularity,
            self.options.weight_bits,
            if self.options.bias_correction {
                "on"
            } else {
                "off"
            },
            self.frames
        )?;
        writeln!(f, "{}", self.memory)?;
        writeln!(
            f,
            "stage       norm range (scale, zp)             conv range (scale, zp)             weight scales        bias corr"
        )?;
        for (s, st) in self.stages.iter().enumerate() {
            let name = match st.kind {
                StageKind::Down => "down",
                StageKind::Up => "up",
            };
            let norm = st
                .norm_output
                .map_or_else(|| String::from("-"), |t| tensor(&t));
            writeln!(
                f,
                "{s:>2} {name:<4} {:>2} {norm:<34} {:<34} {:.2e}..{:.2e} {:.2e}",
                st.level,
                tensor(&st.conv_output),
                st.weight_scale.0,
                st.weight_scale.1,
                st.bias_correction
            )?;
        }
        Ok(())
    }
}

fn tensor(t: &TensorReport) -> String {
    std::format!(
        "[{:.3}, {:.3}] ({:.2e}, {})",
        t.range.0,
        t.range.1,
        t.scale,
        t.zero_point
    )
}

/// The quantizer's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Quantized {
    /// The `.cat8` blob.
    pub blob: Vec<u8>,
    /// The same model, owned.
    pub model: QuantizedModel,
    /// Ranges and scales chosen.
    pub report: QuantReport,
}

/// Weights of one stage quantized, in the float model's layout and in the
/// blob's `[out][in][rows][cols]` layout.
struct StageWeights {
    /// int8 values, `[out][in][rows][cols]`.
    q: Vec<i8>,
    /// Scale of each output channel.
    scale: Vec<f64>,
    /// Dequantized minus float weights, float layout (for bias correction).
    error: Vec<f32>,
}

/// Index of weight `(o, i, k)` in the float layout (`k` = row * cols + col).
fn float_index(shape: &StageShape, o: usize, i: usize, k: usize) -> usize {
    let taps = shape.kernel.0 * shape.kernel.1;
    match shape.kind {
        StageKind::Down => (o * shape.in_channels + i) * taps + k,
        StageKind::Up => (i * shape.out_channels + o) * taps + k,
    }
}

fn quantize_weights(shape: &StageShape, w: &[f32], opts: &QuantOptions) -> StageWeights {
    let taps = shape.kernel.0 * shape.kernel.1;
    let per_out = shape.in_channels * taps;
    let qmax = ((1i32 << (opts.weight_bits - 1)) - 1) as f64;
    let abs_max = |o: usize| {
        (0..per_out)
            .map(|j| w[float_index(shape, o, j / taps, j % taps)].abs() as f64)
            .fold(0.0, f64::max)
    };
    let tensor_max = (0..shape.out_channels).map(abs_max).fold(0.0, f64::max);
    let mut q = std::vec![0i8; shape.weight_len()];
    let mut scale = std::vec![1.0; shape.out_channels];
    let mut error = std::vec![0f32; shape.weight_len()];
    for o in 0..shape.out_channels {
        let m = match opts.weight_granularity {
            WeightGranularity::PerChannel => abs_max(o),
            WeightGranularity::PerTensor => tensor_max,
        };
        let s = if m > 0.0 { m / qmax } else { 1.0 };
        scale[o] = s;
        for j in 0..per_out {
            let fi = float_index(shape, o, j / taps, j % taps);
            let v = libm::round(w[fi] as f64 / s).clamp(-qmax, qmax);
            q[o * per_out + j] = v as i8;
            error[fi] = (v * s) as f32 - w[fi];
        }
    }
    StageWeights { q, scale, error }
}

/// Per-tensor statistics of one pass.
#[derive(Clone, Default)]
struct Stats {
    /// Stage `s`'s convolution input (`s >= 1`) and output.
    input: Vec<MinMax>,
    output: Vec<MinMax>,
    /// Sum over frames of the per-channel mean output error of weight rounding.
    bias_error: Vec<Vec<f64>>,
}

/// The quantizer's error for a frame the float model refused.
fn frame_error(index: usize, e: RunError) -> QuantError {
    match e {
        RunError::InputLength { expected, found } | RunError::OutputLength { expected, found } => {
            QuantError::FrameLength {
                index,
                expected,
                found,
            }
        }
        RunError::ArenaTooSmall { needed, found } => QuantError::FrameLength {
            index,
            expected: needed,
            found,
        },
    }
}

/// Checks the options, the calibration frames and the float model's values.
fn check_inputs(
    float: &FloatModel,
    calib: &[Vec<f32>],
    opts: &QuantOptions,
) -> Result<(), QuantError> {
    let config = float.config();
    if ![8, 6, 4].contains(&opts.weight_bits) {
        return Err(QuantError::WeightBits(opts.weight_bits));
    }
    if let RangeMethod::Percentile(p) = opts.activation_range {
        if !(p > 50.0 && p <= 100.0) {
            return Err(QuantError::Percentile(p));
        }
    }
    if !(opts.headroom.is_finite() && opts.headroom >= 1.0) {
        return Err(QuantError::Headroom(opts.headroom));
    }
    if calib.is_empty() {
        return Err(QuantError::NoCalibration);
    }
    for (index, frame) in calib.iter().enumerate() {
        if frame.len() != config.input_len() {
            return Err(QuantError::FrameLength {
                index,
                expected: config.input_len(),
                found: frame.len(),
            });
        }
        if frame.iter().any(|v| !v.is_finite()) {
            return Err(QuantError::NonFiniteFrame { index });
        }
    }
    for (stage, st) in float.stages().iter().enumerate() {
        let norm = st.norm().map_or(&[][..], |n| n.gamma()).iter();
        let beta = st.norm().map_or(&[][..], |n| n.beta()).iter();
        if norm
            .chain(beta)
            .chain(st.weight())
            .chain(st.bias())
            .any(|v| !v.is_finite())
        {
            return Err(QuantError::NonFiniteModel { stage });
        }
    }
    Ok(())
}

/// What the calibration frames show of every activation tensor: the values' extent (and
/// the bias correction error) and the ranges chosen from them.
struct Observed {
    stats: Stats,
    /// Chosen range of each stage's convolution input, widened by the headroom.
    input: Vec<(f64, f64)>,
    /// Chosen range of each stage's convolution output, widened by the headroom.
    output: Vec<(f64, f64)>,
}

/// Runs the calibration frames through the float model: a first pass for the extent of
/// every tensor (and, with bias correction, the output error of the rounded `weights`), a
/// second one for the histograms of the histogram methods; then chooses each range.
fn observe(
    float: &FloatModel,
    calib: &[Vec<f32>],
    opts: &QuantOptions,
    weights: &[StageWeights],
) -> Result<Observed, QuantError> {
    let shapes = float.shapes();
    let count = shapes.len();
    let mut stats = Stats {
        input: std::vec![MinMax::default(); count],
        output: std::vec![MinMax::default(); count],
        bias_error: shapes
            .stages()
            .iter()
            .map(|s| std::vec![0.0; s.out_channels])
            .collect(),
    };
    for (index, frame) in calib.iter().enumerate() {
        let run = float.forward_observed(frame, &mut |s, input, output| {
            stats.input[s].add(input);
            stats.output[s].add(output);
            if opts.bias_correction {
                let sh = &shapes.stages()[s];
                let zero = std::vec![0f32; sh.out_channels];
                let e = match sh.kind {
                    StageKind::Down => conv2d(sh, input, &weights[s].error, &zero),
                    StageKind::Up => conv_transpose2d(sh, input, &weights[s].error, &zero),
                };
                let plane = sh.out_height * sh.out_width;
                for (o, chunk) in e.chunks(plane).enumerate() {
                    stats.bias_error[s][o] +=
                        chunk.iter().map(|&v| v as f64).sum::<f64>() / plane as f64;
                }
            }
        });
        run.map_err(|e| frame_error(index, e))?;
    }
    let ranges_of = |mm: &[MinMax], hists: Option<&[Histogram]>| -> Vec<(f64, f64)> {
        mm.iter()
            .enumerate()
            .map(|(i, m)| {
                let (lo, hi) = m.with_zero();
                let (lo, hi) = match (opts.activation_range, hists) {
                    (RangeMethod::Percentile(p), Some(h)) => {
                        let q = p / 100.0;
                        (h[i].quantile(1.0 - q).min(0.0), h[i].quantile(q).max(0.0))
                    }
                    (RangeMethod::Mse, Some(h)) => h[i].mse_range(),
                    _ => (lo, hi),
                };
                (lo * opts.headroom, hi * opts.headroom)
            })
            .collect()
    };
    if opts.activation_range == RangeMethod::MinMax {
        let (input, output) = (
            ranges_of(&stats.input, None),
            ranges_of(&stats.output, None),
        );
        return Ok(Observed {
            stats,
            input,
            output,
        });
    }
    let new = |mm: &Vec<MinMax>| -> Vec<Histogram> {
        mm.iter()
            .map(|m| {
                let (lo, hi) = m.with_zero();
                Histogram::new(lo, hi)
            })
            .collect()
    };
    let mut hin = new(&stats.input);
    let mut hout = new(&stats.output);
    for (index, frame) in calib.iter().enumerate() {
        let run = float.forward_observed(frame, &mut |s, input, output| {
            hin[s].add(input);
            hout[s].add(output);
        });
        run.map_err(|e| frame_error(index, e))?;
    }
    let (input, output) = (
        ranges_of(&stats.input, Some(&hin)),
        ranges_of(&stats.output, Some(&hout)),
    );
    Ok(Observed {
        stats,
        input,
        output,
    })
}

/// A stage's normalisation quantized to its output range `(lo, hi)` (the convolution's
/// input), for inputs whose parts have the scales `part_scales`; with the scale it sets.
fn quantize_norm(
    shape: &NormShape,
    fnorm: &FloatNorm,
    (lo, hi): (f64, f64),
    observed: &MinMax,
    part_scales: [f64; 2],
) -> (f64, QuantNorm, TensorReport) {
    let (scale, zp) = affine(lo, hi);
    let n = shape.pixels as f64;
    let mut eps = [Epsilon::default(); 2];
    for (part, e) in eps.iter_mut().enumerate().take(shape.parts()) {
        *e = Epsilon::from_f64(n * n * EPS / (part_scales[part] * part_scales[part]));
    }
    let mut gamma_multiplier = Vec::with_capacity(shape.channels);
    let mut gamma_exponent = Vec::with_capacity(shape.channels);
    for &g in fnorm.gamma() {
        let (m, e) = split_q31(g as f64 / scale);
        let (m, e) = if e < -MAX_GAMMA_EXPONENT {
            (0, 0)
        } else if e > MAX_GAMMA_EXPONENT {
            (m.signum() * i32::MAX, MAX_GAMMA_EXPONENT)
        } else {
            (m, e)
        };
        gamma_multiplier.push(m);
        gamma_exponent.push(e as i8);
    }
    let beta = fnorm
        .beta()
        .iter()
        .map(|&b| {
            let v = b as f64 / scale * (1u64 << NORM_FRACTION_BITS) as f64;
            libm::round(v).clamp(-MAX_BIAS as f64, MAX_BIAS as f64) as i32
        })
        .collect();
    let report = TensorReport {
        observed: (observed.min as f32, observed.max as f32),
        range: (lo as f32, hi as f32),
        scale: scale as f32,
        zero_point: zp as i8,
    };
    let norm = QuantNorm {
        output_scale: scale as f32,
        output_zero_point: zp as i8,
        eps,
        gamma_multiplier,
        gamma_exponent,
        beta,
    };
    (scale, norm, report)
}

/// Stage `s`'s convolution quantized: its biases (bias-corrected by the mean errors
/// `bias_error` when asked) and requantization from `in_scale` to `(out_scale, out_zp)`;
/// with the largest bias correction made (float units).
#[allow(clippy::too_many_arguments)]
fn quantize_conv(
    s: usize,
    sh: &StageShape,
    bias: &[f32],
    w: &StageWeights,
    in_scale: f64,
    (out_scale, out_zp): (f64, i32),
    bias_error: Option<&[f64]>,
) -> (QuantConv, f64) {
    let per_out = sh.in_channels * sh.kernel.0 * sh.kernel.1;
    let mut biases = Vec::with_capacity(sh.out_channels);
    let mut multiplier = Vec::with_capacity(sh.out_channels);
    let mut shift = Vec::with_capacity(sh.out_channels);
    let mut max_correction = 0f64;
    for o in 0..sh.out_channels {
        let correction = bias_error.map_or(0.0, |e| e[o]);
        max_correction = max_correction.max(correction.abs());
        let acc_scale = in_scale * w.scale[o];
        let mut b = (bias[o] as f64 - correction) / acc_scale;
        if s == 0 {
            // The image is (q + 0.5) * INPUT_SCALE: add the half step.
            let sum: i64 = w.q[o * per_out..(o + 1) * per_out]
                .iter()
                .map(|&v| v as i64)
                .sum();
            b += 0.5 * sum as f64;
        }
        biases.push(libm::round(b).clamp(-MAX_BIAS as f64, MAX_BIAS as f64) as i32);
        let (m, sh_) = quantize_multiplier(acc_scale / out_scale);
        multiplier.push(m);
        shift.push(sh_ as u8);
    }
    let conv = QuantConv {
        output_scale: out_scale as f32,
        output_zero_point: out_zp as i8,
        bias: biases,
        multiplier,
        shift,
        weights: w.q.clone(),
    };
    (conv, max_correction)
}

/// The `tanh` table of a pre-`tanh` tensor of scale `t_scale` and zero point `t_zp`: each
/// int8 value's u8 output pixel.
fn tanh_table(t_scale: f64, t_zp: i32) -> [u8; TANH_LEN] {
    let mut table = [0u8; TANH_LEN];
    for (b, entry) in table.iter_mut().enumerate() {
        let x = t_scale * ((b as u8 as i8) as f64 - t_zp as f64);
        let y = (libm::tanh(x) * 0.5 + 0.5).clamp(0.0, 1.0);
        *entry = libm::round(255.0 * y) as u8;
    }
    table
}

/// The correction table of a residual output whose pre-`tanh` tensor has scale `t_scale`
/// and zero point `t_zp`: each int8 value's correction `round(255 tanh(z))` of the input
/// pixel.
fn correction_table(t_scale: f64, t_zp: i32) -> [i16; 256] {
    core::array::from_fn(|b| {
        let x = t_scale * ((b as u8 as i8) as f64 - t_zp as f64);
        let c = libm::round(255.0 * libm::tanh(x)) as i16;
        c.clamp(-MAX_CORRECTION, MAX_CORRECTION)
    })
}

/// Quantizes `float` using `calib` (input frames, f32 planar CHW in `[0, 1]`): checks
/// the inputs, rounds the weights, observes every activation tensor over the frames
/// (`observe`), then quantizes stage by stage in execution order (each stage's
/// normalisation needs the output scales of the stages that produced its input) and
/// builds the `tanh` table (or a residual model's correction table) from the last stage's
/// output scale.
///
/// # Errors
/// [`QuantError`] for bad options, frames or model values.
pub fn quantize(
    float: &FloatModel,
    calib: &[Vec<f32>],
    opts: &QuantOptions,
) -> Result<Quantized, QuantError> {
    check_inputs(float, calib, opts)?;
    let config = float.config();
    let shapes = *float.shapes();
    let count = shapes.len();
    let weights: Vec<StageWeights> = shapes
        .stages()
        .iter()
        .zip(float.stages())
        .map(|(sh, st)| quantize_weights(sh, st.weight(), opts))
        .collect();
    let observed = observe(float, calib, opts, &weights)?;
    let stats = &observed.stats;
    let levels = config.levels as usize;
    let frames = calib.len() as f64;
    let mut out_quant: Vec<(f64, i32)> = Vec::with_capacity(count);
    let mut stages = Vec::with_capacity(count);
    let mut reports = Vec::with_capacity(count);
    for (s, (sh, st)) in shapes.stages().iter().zip(float.stages()).enumerate() {
        // Output range; the last stage's is clipped where tanh saturates.
        let (mut lo, mut hi) = observed.output[s];
        if s + 1 == count {
            let clip = if config.residual {
                RESIDUAL_CLIP
            } else {
                TANH_CLIP
            };
            lo = lo.max(-clip);
            hi = hi.min(clip);
        }
        let (out_scale, out_zp) = affine(lo, hi);
        let conv_report = TensorReport {
            observed: (stats.output[s].min as f32, stats.output[s].max as f32),
            range: (lo as f32, hi as f32),
            scale: out_scale as f32,
            zero_point: out_zp as i8,
        };
        // Input of the convolution: the image or the normalisation output, whose input
        // parts come from these stages.
        let (in_scale, norm, norm_report) = match (sh.norm, st.norm()) {
            (Some(ns), Some(fnorm)) => {
                let part_scales = match sh.kind {
                    StageKind::Down => [out_quant[s - 1].0, 0.0],
                    StageKind::Up if s == levels => [out_quant[s - 1].0, 0.0],
                    StageKind::Up => [out_quant[2 * levels - 1 - s].0, out_quant[s - 1].0],
                };
                let (scale, norm, report) =
                    quantize_norm(&ns, fnorm, observed.input[s], &stats.input[s], part_scales);
                (scale, Some(norm), Some(report))
            }
            _ => (INPUT_SCALE, None, None),
        };
        let w = &weights[s];
        let bias_error: Option<Vec<f64>> = opts
            .bias_correction
            .then(|| stats.bias_error[s].iter().map(|e| e / frames).collect());
        let (conv, max_correction) = quantize_conv(
            s,
            sh,
            st.bias(),
            w,
            in_scale,
            (out_scale, out_zp),
            bias_error.as_deref(),
        );
        let (wmin, wmax) = w
            .scale
            .iter()
            .fold((f64::INFINITY, 0f64), |(a, b), &s| (a.min(s), b.max(s)));
        reports.push(StageReport {
            kind: sh.kind,
            level: sh.level,
            norm_output: norm_report,
            conv_output: conv_report,
            weight_scale: (wmin as f32, wmax as f32),
            bias_correction: max_correction as f32,
        });
        stages.push(QuantStage { norm, conv });
        out_quant.push((out_scale, out_zp));
    }
    let (t_scale, t_zp) = out_quant[count - 1];
    let output = if config.residual {
        OutputMap::Residual(correction_table(t_scale, t_zp))
    } else {
        OutputMap::Tanh(tanh_table(t_scale, t_zp))
    };
    let model = QuantizedModel {
        config,
        stages,
        output,
    };
    let blob = model.to_bytes().map_err(QuantError::Format)?;
    Model::parse(&blob).map_err(QuantError::Format)?;
    let memory = MemoryReport::new(&config).map_err(|e| QuantError::Format(e.into()))?;
    Ok(Quantized {
        blob,
        model,
        report: QuantReport {
            options: *opts,
            frames: calib.len(),
            stages: reports,
            memory,
        },
    })
}
