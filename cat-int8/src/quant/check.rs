//! Per-stage accuracy of an int8 model against its float model on given
//! frames: where quantization loses the signal.
//!
//! Both networks run on the same frames (the int8 model on their u8 pixels,
//! the float model on the same pixels as `p / 255`). After each stage the
//! int8 convolution input and output are dequantized with the blob's scales
//! and compared with the float tensors: the signal-to-quantization-noise
//! ratio `SQNR = 10 log10(sum f^2 / sum (f - q)^2)` (dB), and the fraction of
//! float values outside the range the tensor's int8 quantization can
//! represent (the calibration did not cover them: they are clipped).
//! The errors accumulate along the network, as they do on the board.

use crate::config::StageKind;
use crate::float::{output_to_u8, FloatModel};
use crate::format::Model;
use crate::kernels::fast::Fast;
use crate::run::{run_observed, RunError};
use std::string::String;
use std::vec::Vec;

/// Squared-error sums of one tensor over frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TensorError {
    /// Sum of the float values squared.
    pub signal: f64,
    /// Sum of the squared differences, int8 (dequantized) minus float.
    pub noise: f64,
    /// Float values outside the int8 tensor's representable range.
    pub clipped: u64,
    /// Values compared.
    pub count: u64,
    /// Smallest and largest float value.
    pub observed: (f32, f32),
    /// The range the int8 tensor represents.
    pub range: (f32, f32),
}

impl Default for TensorError {
    fn default() -> Self {
        Self {
            signal: 0.0,
            noise: 0.0,
            clipped: 0,
            count: 0,
            observed: (f32::INFINITY, f32::NEG_INFINITY),
            range: (0.0, 0.0),
        }
    }
}

impl TensorError {
    fn add(&mut self, float: &[f32], q: &[u8], scale: f64, zero_point: f64) {
        let (lo, hi) = (scale * (-128.0 - zero_point), scale * (127.0 - zero_point));
        // Half a step of slack: values that round to the end codes are not clipped.
        let slack = 0.5 * scale;
        self.range = (lo as f32, hi as f32);
        for (&f, &b) in float.iter().zip(q) {
            self.observed = (self.observed.0.min(f), self.observed.1.max(f));
            let f = f as f64;
            let d = scale * (b as i8 as f64 - zero_point);
            self.signal += f * f;
            self.noise += (f - d) * (f - d);
            if f < lo - slack || f > hi + slack {
                self.clipped += 1;
            }
        }
        self.count += float.len() as u64;
    }

    /// `10 log10(signal / noise)` in dB (infinite without noise).
    pub fn sqnr_db(&self) -> f64 {
        if self.noise == 0.0 {
            f64::INFINITY
        } else {
            10.0 * (self.signal / self.noise).log10()
        }
    }

    /// Fraction of the values clipped, in percent.
    pub fn clipped_percent(&self) -> f64 {
        100.0 * self.clipped as f64 / self.count.max(1) as f64
    }
}

/// The comparison of one stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageCheck {
    /// Down or up.
    pub kind: StageKind,
    /// U-Net level.
    pub level: u8,
    /// The convolution's input: the normalised, activated tensor (absent for
    /// stage 0, whose input is the image).
    pub input: Option<TensorError>,
    /// The convolution's output.
    pub output: TensorError,
}

/// The peak signal-to-noise ratio of a mean squared error `mse` for values that span
/// `0..=peak`: `10 log10(peak^2 / mse)` dB, infinite when `mse` is 0 (identical signals).
/// The one PSNR of the workspace: 8-bit images use `peak` 255, values in `[0, 1]` use 1.
pub fn psnr_db(mse: f64, peak: f64) -> f64 {
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (peak * peak / mse).log10()
    }
}

/// Per-stage errors and the output's, over a set of frames.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    /// Frames compared.
    pub frames: usize,
    /// Per stage, execution order.
    pub stages: Vec<StageCheck>,
    /// Output pixels (u8) per absolute difference int8 - float, 0 to 8; the
    /// last bin holds 8 and more.
    pub histogram: [u64; 9],
    /// Sum of the squared output pixel differences.
    pub output_squared_error: f64,
}

impl CheckReport {
    /// PSNR of the int8 output against the float output over all pixels of all
    /// frames, 8-bit levels (`10 log10(255^2 / MSE)`, dB).
    pub fn psnr_db(&self) -> f64 {
        let n: u64 = self.histogram.iter().sum();
        psnr_db(self.output_squared_error / n.max(1) as f64, 255.0)
    }

    /// The worst stage by clipped fraction (of its input or output), with that
    /// percentage.
    pub fn worst_clipping(&self) -> Option<(usize, f64)> {
        self.stages
            .iter()
            .enumerate()
            .map(|(s, st)| {
                let input = st.input.map_or(0.0, |t| t.clipped_percent());
                (s, input.max(st.output.clipped_percent()))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }
}

impl core::fmt::Display for CheckReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        writeln!(
            f,
            "int8 vs float on {} frames: output PSNR {:.2} dB",
            self.frames,
            self.psnr_db()
        )?;
        writeln!(
            f,
            "stage        input SQNR (dB)  clipped (%)  observed / int8 range              output SQNR (dB)  clipped (%)  observed / int8 range"
        )?;
        for (s, st) in self.stages.iter().enumerate() {
            let name = match st.kind {
                StageKind::Down => "down",
                StageKind::Up => "up",
            };
            let (sqnr, clip, input_ranges) = match st.input {
                Some(t) => (
                    std::format!("{:.2}", t.sqnr_db()),
                    std::format!("{:.3}", t.clipped_percent()),
                    ranges(&t),
                ),
                None => (String::from("image"), String::from("-"), String::from("-")),
            };
            writeln!(
                f,
                "{s:>2} {name:<4} {:>2} {sqnr:>16} {clip:>12}  {input_ranges:<34} {:>16.2} {:>12.3}  {}",
                st.level,
                st.output.sqnr_db(),
                st.output.clipped_percent(),
                ranges(&st.output)
            )?;
        }
        let total: u64 = self.histogram.iter().sum::<u64>().max(1);
        write!(f, "output |int8 - float| in 8-bit levels:")?;
        for (d, &n) in self.histogram.iter().enumerate() {
            let plus = if d == 8 { "+" } else { "" };
            write!(f, " {d}{plus}: {:.2} %", 100.0 * n as f64 / total as f64)?;
        }
        writeln!(f)
    }
}

/// Compares `model` (quantized from `float`) with `float` on `frames` (u8
/// pixels, planar CHW, the model's input size).
///
/// # Errors
/// [`RunError::InputLength`] for a frame of the wrong length.
pub fn check(
    float: &FloatModel,
    model: &Model<'_>,
    frames: &[Vec<u8>],
) -> Result<CheckReport, RunError> {
    let shapes = *float.shapes();
    let mut stages: Vec<StageCheck> = shapes
        .stages()
        .iter()
        .map(|sh| StageCheck {
            kind: sh.kind,
            level: sh.level,
            input: sh.norm.map(|_| TensorError::default()),
            output: TensorError::default(),
        })
        .collect();
    let mut report = CheckReport {
        frames: frames.len(),
        stages: Vec::new(),
        histogram: [0; 9],
        output_squared_error: 0.0,
    };
    let config = model.config();
    let mut arena = std::vec![0u8; model.arena_bytes()];
    let mut out = std::vec![0u8; config.output_len()];
    for frame in frames {
        let x: Vec<f32> = frame.iter().map(|&p| p as f32 / 255.0).collect();
        let mut float_tensors: Vec<(Vec<f32>, Vec<f32>)> = Vec::with_capacity(shapes.len());
        let z = float.forward_observed(&x, &mut |_, input, output| {
            float_tensors.push((input.to_vec(), output.to_vec()));
        })?;
        run_observed(
            &Fast,
            model,
            frame,
            &mut out,
            &mut arena,
            |s, input, output| {
                let (fin, fout) = &float_tensors[s];
                if let (Some(t), Some((scale, zp))) =
                    (&mut stages[s].input, model.norm_output_quant(s))
                {
                    t.add(fin, input, scale as f64, zp as f64);
                }
                if let Some((scale, zp)) = model.conv_output_quant(s) {
                    stages[s].output.add(fout, output, scale as f64, zp as f64);
                }
            },
        )?;
        let reference = output_to_u8(&float.output(&x, &z));
        for (&a, &b) in out.iter().zip(&reference) {
            let d = a.abs_diff(b);
            report.histogram[(d as usize).min(8)] += 1;
            report.output_squared_error += (d as f64) * (d as f64);
        }
    }
    report.stages = stages;
    Ok(report)
}

fn ranges(t: &TensorError) -> String {
    std::format!(
        "[{:.2}, {:.2}] / [{:.2}, {:.2}]",
        t.observed.0,
        t.observed.1,
        t.range.0,
        t.range.1
    )
}
