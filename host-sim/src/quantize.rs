//! `host-sim quantize`: post-training quantization of a float CAT model
//! (`.catf`) into the int8 blob (`.cat8`) that `cat-int8` runs, from
//! calibration frames.
//!
//! # Calibration frames
//!
//! `--calib` is either a sequence folder in the TUM RGB-D layout (its
//! `rgb.txt` lists the colour frames, associated with `depth.txt` as for
//! tracking; a `camera.txt` there undistorts them as at test time) or a
//! folder of PNG images (every `*.png`, in name order, any sizes). Each frame
//! is brought to the model's input exactly as at run time: resized to cover
//! and centre-cropped to the model's `width x height` with the area filter of
//! [`crate::data::preprocess`], converted to gray (BT.601 luma,
//! [`RgbImage::to_gray`]) for a one-channel model or kept RGB for a
//! three-channel one, then scaled to `[0, 1]` (`p / 255`), planar CHW.
//! `--frames N` takes N frames evenly spread over the folder (all when the
//! folder has fewer).
//!
//! # Output
//!
//! The blob is written to a temporary file beside `--out` and renamed over
//! it, so a reader never sees a partial blob. The report printed lists, per
//! stage, the calibration range, the chosen range, scale and zero point of
//! every activation tensor and the weight scales, and the flash and RAM the
//! model needs.

use crate::data::camera::{Camera, CALIBRATION_FILE};
use crate::data::image::{read_rgb, RgbImage};
use crate::data::preprocess::Preprocess;
use crate::data::tum::{Sequence, SequenceOptions, RGB_LIST};
use crate::{Error, Result};
use cat_int8::float::{FileError, FloatModel};
use cat_int8::quant::{self, QuantOptions, Quantized, RangeMethod, WeightGranularity};
use cat_int8::{Model, UNetConfig};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Default number of calibration frames.
pub const DEFAULT_FRAMES: usize = 64;

/// How activation ranges are chosen (see `cat_int8::quant::RangeMethod`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Minimise the expected squared quantization error (clipping + rounding).
    Mse,
    /// The smallest and largest calibration values.
    Minmax,
    /// The `--percentile` of each tail.
    Percentile,
}

/// Options of `host-sim quantize`.
#[derive(clap::Args, Debug, Clone)]
pub struct QuantizeArgs {
    /// Float model file (.catf).
    #[arg(long)]
    pub model: PathBuf,
    /// Calibration frames: a TUM-layout sequence folder or a folder of PNG images.
    #[arg(long)]
    pub calib: PathBuf,
    /// Output int8 blob (.cat8), written atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// Activation range method.
    #[arg(long, value_enum, default_value_t = Method::Mse)]
    pub method: Method,
    /// Percentile of each tail for `--method percentile` (above 50, at most 100).
    #[arg(long, default_value_t = 99.99)]
    pub percentile: f64,
    /// One weight scale per layer instead of one per output channel.
    #[arg(long)]
    pub per_tensor: bool,
    /// Weight bits: 8, 6 or 4 (always stored as int8).
    #[arg(long, default_value_t = 8)]
    pub weight_bits: u8,
    /// Correct each bias for the mean output error of weight rounding.
    #[arg(long)]
    pub bias_correction: bool,
    /// Use N calibration frames, evenly spread over the folder.
    #[arg(long, default_value_t = DEFAULT_FRAMES)]
    pub frames: usize,
}

impl QuantizeArgs {
    /// The quantizer options these arguments select.
    ///
    /// # Errors
    /// [`Error::Usage`] for weight bits other than 8, 6 or 4, a percentile
    /// outside `(50, 100]`, or zero frames.
    pub fn options(&self) -> Result<QuantOptions> {
        if ![8, 6, 4].contains(&self.weight_bits) {
            return Err(Error::Usage(format!(
                "--weight-bits must be 8, 6 or 4, not {}",
                self.weight_bits
            )));
        }
        if self.frames == 0 {
            return Err(Error::Usage("--frames must be at least 1".into()));
        }
        let mut o = QuantOptions::default();
        o.activation_range = match self.method {
            Method::Mse => RangeMethod::Mse,
            Method::Minmax => RangeMethod::MinMax,
            Method::Percentile => {
                if !(self.percentile > 50.0 && self.percentile <= 100.0) {
                    return Err(Error::Usage(format!(
                        "--percentile must be above 50 and at most 100, not {}",
                        self.percentile
                    )));
                }
                RangeMethod::Percentile(self.percentile)
            }
        };
        o.weight_granularity = if self.per_tensor {
            WeightGranularity::PerTensor
        } else {
            WeightGranularity::PerChannel
        };
        o.weight_bits = self.weight_bits;
        o.bias_correction = self.bias_correction;
        Ok(o)
    }
}

/// What `host-sim quantize` did.
#[derive(Debug)]
pub struct QuantizeOutcome {
    /// The calibration images used, in order.
    pub frames: Vec<PathBuf>,
    /// The blob, model and report.
    pub quantized: Quantized,
}

/// Up to `count` items evenly spread over `items` (all of them if fewer).
fn spread<T: Clone>(items: &[T], count: usize) -> Vec<T> {
    if items.len() <= count {
        return items.to_vec();
    }
    (0..count)
        .map(|i| items[i * items.len() / count].clone())
        .collect()
}

/// The calibration images of `dir` and the camera to preprocess them with:
/// a TUM sequence's colour frames (with its `camera.txt`, if any), or the
/// folder's PNG files in name order.
///
/// # Errors
/// An unreadable folder, a broken sequence, or a folder with no images.
pub fn calibration_images(dir: &Path) -> Result<(Vec<PathBuf>, Camera)> {
    // Without calibration the frames are only resized: any pinhole camera
    // without distortion gives the same pixels.
    let plain = Camera::pinhole(1.0, 1.0, 0.0, 0.0);
    if dir.join(RGB_LIST).is_file() {
        let opts = SequenceOptions {
            camera: (!dir.join(CALIBRATION_FILE).is_file()).then_some(plain),
            ..SequenceOptions::default()
        };
        let seq = Sequence::open(dir, &opts)?;
        let paths = seq.frames.iter().map(|f| f.rgb.clone()).collect();
        return Ok((paths, seq.camera));
    }
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut paths = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let png = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if png && path.is_file() {
            paths.push(path);
        }
    }
    paths.sort();
    if paths.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no calibration images: neither a TUM sequence ({RGB_LIST}) nor any .png file",
            dir.display()
        )));
    }
    Ok((paths, plain))
}

/// The model input for an image: resized and cropped to the model's size,
/// gray or RGB as the model takes, `p / 255`, planar CHW.
///
/// # Errors
/// [`Error::Invalid`] for a model that takes neither 1 nor 3 channels.
pub fn model_input(img: &RgbImage, camera: &Camera, config: &UNetConfig) -> Result<Vec<f32>> {
    let (w, h) = (config.width as usize, config.height as usize);
    let camera = Camera {
        size: None,
        ..*camera
    };
    let plan = Preprocess { size: Some((w, h)) }.plan(&camera, img.width, img.height)?;
    let rgb = plan.rgb(img)?;
    let scale = |p: u8| p as f32 / 255.0;
    match config.in_channels {
        1 => Ok(rgb.to_gray().data.into_iter().map(scale).collect()),
        3 => {
            let mut out = vec![0f32; 3 * w * h];
            for (i, p) in rgb.data.chunks_exact(3).enumerate() {
                for (c, &v) in p.iter().enumerate() {
                    out[c * w * h + i] = scale(v);
                }
            }
            Ok(out)
        }
        n => Err(Error::Invalid(format!(
            "the model takes {n}-channel images; calibration frames can be gray (1) or RGB (3)"
        ))),
    }
}

/// Reads the float model and the calibration frames, quantizes, checks the
/// blob and writes it.
///
/// # Errors
/// Bad options ([`Error::Usage`]); an unreadable or invalid model, folder or
/// image, or an unwritable output, each naming the file; a quantizer failure.
pub fn quantize(args: &QuantizeArgs) -> Result<QuantizeOutcome> {
    let opts = args.options()?;
    let float = FloatModel::read(&args.model).map_err(|e| match e {
        FileError::Io { path, source } => Error::io(path, source),
        FileError::Format { path, source } => Error::format(path, None, source.to_string()),
        other => Error::Invalid(other.to_string()),
    })?;
    let config = float.config();
    if ![1, 3].contains(&config.in_channels) {
        return Err(Error::format(
            &args.model,
            None,
            format!(
                "the model takes {}-channel images; calibration frames can be gray (1) or RGB (3)",
                config.in_channels
            ),
        ));
    }
    let (all, camera) = calibration_images(&args.calib)?;
    let frames = spread(&all, args.frames);
    let loaded: Vec<Result<Vec<f32>>> = frames
        .par_iter()
        .map(|path| {
            let img = read_rgb(path)?;
            model_input(&img, &camera, &config).map_err(|e| match e {
                Error::Invalid(msg) => Error::format(path, None, msg),
                other => other,
            })
        })
        .collect();
    // The first failure in folder order, whatever the threads did.
    let inputs = loaded.into_iter().collect::<Result<Vec<_>>>()?;
    let quantized = quant::quantize(&float, &inputs, &opts).map_err(|e| {
        Error::Invalid(format!(
            "{}: quantization failed: {e}",
            args.model.display()
        ))
    })?;
    // The quantizer checks its blob; parse it once more as a reader will.
    Model::parse(&quantized.blob).map_err(|e| {
        Error::Invalid(format!(
            "{}: quantized blob rejected: {e}",
            args.model.display()
        ))
    })?;
    crate::reloc::write_atomically(&args.out, &quantized.blob)?;
    Ok(QuantizeOutcome { frames, quantized })
}

/// `host-sim quantize`: quantizes and prints the report.
///
/// # Errors
/// As [`quantize`].
pub fn run(args: &QuantizeArgs) -> Result<()> {
    let outcome = quantize(args)?;
    println!(
        "{} -> {} ({} bytes) from {} calibration frames in {}",
        args.model.display(),
        args.out.display(),
        outcome.quantized.blob.len(),
        outcome.frames.len(),
        args.calib.display()
    );
    print!("{}", outcome.quantized.report);
    Ok(())
}
