//! `host-sim quantize`: post-training quantization of a float CAT model
//! (`.catf`) into the int8 blob (`.cat8`) that `cat-int8` runs, from
//! calibration frames.
//!
//! # Calibration frames
//!
//! `--calib` is one of:
//! * a sequence folder in the TUM RGB-D layout (its `rgb.txt` lists the
//!   colour frames, associated with `depth.txt` as for tracking; a
//!   `camera.txt` there undistorts them as at test time);
//! * a dataset root holding such sequences one or two levels down, e.g. the
//!   output of `host-sim synth` (`scene_00/static/`, `scene_00/global/`, ...):
//!   every sequence, in path order;
//! * a folder of PNG images (every `*.png`, in name order, any sizes).
//!
//! Each frame is brought to the model's input exactly as at run time: resized
//! to cover and centre-cropped to the model's `width x height` with the area
//! filter of [`crate::data::preprocess`], converted to gray (BT.601 luma,
//! [`RgbImage::to_gray`]) for a one-channel model or kept RGB for a
//! three-channel one, then scaled to `[0, 1]` (`p / 255`), planar CHW.
//! `--frames N` takes N frames evenly spread over all of them (all when
//! there are fewer); for a dataset root whose sequences have equally many
//! frames that is the same number from each.
//!
//! # A calibration set
//!
//! The activation ranges must cover what the network sees at run time, so the
//! calibration frames should hold every kind of content and lighting of the
//! training set: render training scenes (all conditions) and calibrate on
//! that root, e.g. as the shipped micro CAT's blob was, on its training scenes
//! 0 to 2 (its model card, `models/micro/README.md`):
//!
//! ```text
//! host-sim synth --out data/calib --scenes 3 --frames 600 --seed 1
//! host-sim quantize --cat models/micro/model.catf --calib data/calib --frames 210 --method percentile --out models/micro/model.cat8
//! ```
//!
//! `--check DIR` (same layouts) runs the blob and the float model on
//! held-out frames and prints, per stage, the SQNR of the int8 tensors and
//! the share of float values outside their int8 range
//! ([`cat_int8::quant::check`]), with the output PSNR and the histogram of
//! pixel differences.
//!
//! # Output
//!
//! The blob is written to a temporary file beside `--out` and renamed over
//! it, so a reader never sees a partial blob. The report printed lists, per
//! stage, the calibration range, the chosen range, scale and zero point of
//! every activation tensor and the weight scales, and the flash and RAM the
//! model needs.

use crate::data::camera::{Camera, CALIBRATION_FILE};
use crate::data::image::{png_files, read_rgb, RgbImage};
use crate::data::preprocess::Preprocess;
use crate::data::subfolder_paths;
use crate::data::tum::{Sequence, SequenceOptions, RGB_LIST};
use crate::pipeline::cat::planar_input;
use crate::runs::write_atomically;
use crate::{Error, Result};
use cat_int8::float::{input_from_u8, output_to_u8, FileError, FloatModel};
use cat_int8::quant::{
    self, CheckReport, QuantOptions, Quantized, RangeMethod, WeightGranularity, DEFAULT_HEADROOM,
};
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

/// Bits of the quantized weights.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightBits {
    /// int8 weights.
    #[value(name = "8")]
    Eight,
    /// 6-bit weights (stored as int8).
    #[value(name = "6")]
    Six,
    /// 4-bit weights (stored as int8).
    #[value(name = "4")]
    Four,
}

impl WeightBits {
    /// The number of bits.
    pub fn bits(self) -> u8 {
        match self {
            WeightBits::Eight => 8,
            WeightBits::Six => 6,
            WeightBits::Four => 4,
        }
    }
}

/// Options of `host-sim quantize`.
#[derive(clap::Args, Debug, Clone)]
pub struct QuantizeArgs {
    /// Float CAT model file (.catf).
    #[arg(long)]
    pub cat: PathBuf,
    /// Calibration frames: a TUM-layout sequence folder, a dataset root of such
    /// sequences (e.g. `host-sim synth` output), or a folder of PNG images.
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
    /// Weight bits (always stored as int8).
    #[arg(long, value_enum, default_value_t = WeightBits::Eight)]
    pub weight_bits: WeightBits,
    /// Correct each bias for the mean output error of weight rounding.
    #[arg(long)]
    pub bias_correction: bool,
    /// Widen every activation range by this factor (at least 1).
    #[arg(long, default_value_t = DEFAULT_HEADROOM)]
    pub headroom: f64,
    /// Use N calibration frames, evenly spread over the folder.
    #[arg(long, default_value_t = DEFAULT_FRAMES)]
    pub frames: usize,
    /// Held-out frames (same layouts as `--calib`) to compare the blob with the
    /// float model on, per stage.
    #[arg(long)]
    pub check: Option<PathBuf>,
    /// Use N of the `--check` frames, evenly spread.
    #[arg(long, default_value_t = DEFAULT_FRAMES)]
    pub check_frames: usize,
    /// Replacing a file that is not an int8 blob.
    #[command(flatten)]
    pub force: crate::runs::output::ForceArg,
}

impl QuantizeArgs {
    /// The quantizer options these arguments select.
    ///
    /// # Errors
    /// [`Error::Usage`] for a percentile outside `(50, 100]`, a headroom below 1, or
    /// zero frames.
    pub fn options(&self) -> Result<QuantOptions> {
        if self.frames == 0 || self.check_frames == 0 {
            return Err(Error::Usage(
                "--frames and --check-frames must be at least 1".into(),
            ));
        }
        if !(self.headroom.is_finite() && self.headroom >= 1.0) {
            return Err(Error::Usage(format!(
                "--headroom must be a number of at least 1, not {}",
                self.headroom
            )));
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
        o.weight_bits = self.weight_bits.bits();
        o.bias_correction = self.bias_correction;
        o.headroom = self.headroom;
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
    /// The comparison with the float model on the `--check` frames.
    pub check: Option<CheckReport>,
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

/// The images of `dir` with the camera to preprocess each with: a TUM
/// sequence's colour frames (with its `camera.txt`, if any), the sequences of
/// a dataset root (one or two folder levels down, in path order), or the
/// folder's PNG files in name order.
///
/// # Errors
/// An unreadable folder, a broken sequence, or a folder with no images.
pub fn calibration_images(dir: &Path) -> Result<Vec<(PathBuf, Camera)>> {
    if dir.join(RGB_LIST).is_file() {
        return sequence_images(dir);
    }
    let mut sequences = Vec::new();
    for sub in subfolder_paths(dir)? {
        if sub.join(RGB_LIST).is_file() {
            sequences.push(sub);
        } else {
            sequences.extend(
                subfolder_paths(&sub)?
                    .into_iter()
                    .filter(|s| s.join(RGB_LIST).is_file()),
            );
        }
    }
    if !sequences.is_empty() {
        let mut images = Vec::new();
        for seq in sequences {
            images.extend(sequence_images(&seq)?);
        }
        return Ok(images);
    }
    let paths = png_files(dir)?;
    if paths.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no calibration images: neither a TUM sequence ({RGB_LIST}), nor a folder of \
             sequences, nor any .png file",
            dir.display()
        )));
    }
    Ok(paths
        .into_iter()
        .map(|p| (p, Camera::uncalibrated()))
        .collect())
}

/// The colour frames of the TUM sequence `dir` with its camera.
fn sequence_images(dir: &Path) -> Result<Vec<(PathBuf, Camera)>> {
    let opts = SequenceOptions {
        camera: (!dir.join(CALIBRATION_FILE).is_file()).then_some(Camera::uncalibrated()),
        ..SequenceOptions::default()
    };
    let seq = Sequence::open(dir, &opts)?;
    Ok(seq
        .frames
        .iter()
        .map(|f| (f.rgb.clone(), seq.camera))
        .collect())
}

/// Up to `count` images of `dir` ([`calibration_images`]), evenly spread,
/// as model inputs ([`model_input`]), and their paths.
///
/// # Errors
/// As [`calibration_images`]; an unreadable image, naming it.
pub fn load_frames(
    dir: &Path,
    count: usize,
    config: &UNetConfig,
) -> Result<(Vec<PathBuf>, Vec<Vec<f32>>)> {
    let chosen = spread(&calibration_images(dir)?, count);
    let loaded: Vec<Result<Vec<f32>>> = chosen
        .par_iter()
        .map(|(path, camera)| {
            let img = read_rgb(path)?;
            model_input(&img, camera, config).map_err(|e| match e {
                Error::Invalid(msg) => Error::format(path, None, msg),
                other => other,
            })
        })
        .collect();
    // The first failure in folder order, whatever the threads did.
    let inputs = loaded.into_iter().collect::<Result<Vec<_>>>()?;
    Ok((chosen.into_iter().map(|(p, _)| p).collect(), inputs))
}

/// The model input for an image: undistorted with `camera`, resized and cropped to the
/// model's size, gray or RGB as the model takes ([`planar_input`]), `p / 255`, planar CHW.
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
    let mut input = Vec::new();
    planar_input(&plan.rgb(img)?, config, &mut input)?;
    Ok(input_from_u8(&input))
}

/// Reads the float model and the calibration frames, quantizes, checks the
/// blob and writes it.
///
/// # Errors
/// Bad options ([`Error::Usage`]); an unreadable or invalid model, folder or
/// image, or an unwritable output, each naming the file; a quantizer failure.
pub fn quantize(args: &QuantizeArgs) -> Result<QuantizeOutcome> {
    let opts = args.options()?;
    let float = FloatModel::read(&args.cat).map_err(|e| match e {
        FileError::Io { path, source } => Error::io(path, source),
        FileError::Format { path, source } => Error::format(path, None, source.to_string()),
        other => Error::Invalid(other.to_string()),
    })?;
    let config = float.config();
    if ![1, 3].contains(&config.in_channels) {
        return Err(Error::format(
            &args.cat,
            None,
            format!(
                "the model takes {}-channel images; calibration frames can be gray (1) or RGB (3)",
                config.in_channels
            ),
        ));
    }
    let (frames, inputs) = load_frames(&args.calib, args.frames, &config)?;
    let quantized = quant::quantize(&float, &inputs, &opts)
        .map_err(|e| Error::Invalid(format!("{}: quantization failed: {e}", args.cat.display())))?;
    // The quantizer checks its blob; parse it once more as a reader will.
    Model::parse(&quantized.blob).map_err(|e| {
        Error::Invalid(format!(
            "{}: quantized blob rejected: {e}",
            args.cat.display()
        ))
    })?;
    let mut output = crate::runs::output::Output::new("quantize", args.force.force)
        .reading(&args.cat)
        .reading(&args.calib);
    if let Some(check) = &args.check {
        output = output.reading(check);
    }
    output.claim_file(&args.out, |head| head.starts_with(&cat_int8::format::MAGIC))?;
    write_atomically(&args.out, &quantized.blob)?;
    let check = match &args.check {
        Some(dir) => {
            let (_, held) = load_frames(dir, args.check_frames, &config)?;
            let pixels: Vec<Vec<u8>> = held.iter().map(|f| output_to_u8(f)).collect();
            let model = Model::parse(&quantized.blob)
                .map_err(|e| Error::Invalid(format!("quantized blob rejected: {e}")))?;
            Some(
                quant::check(&float, &model, &pixels)
                    .map_err(|e| Error::Invalid(format!("{}: {e}", dir.display())))?,
            )
        }
        None => None,
    };
    Ok(QuantizeOutcome {
        frames,
        quantized,
        check,
    })
}

/// `host-sim quantize`: quantizes and prints the report.
///
/// # Errors
/// As [`quantize`].
pub fn run(args: &QuantizeArgs) -> Result<()> {
    let outcome = quantize(args)?;
    println!(
        "{} -> {} ({} bytes) from {} calibration frames in {}",
        args.cat.display(),
        args.out.display(),
        outcome.quantized.blob.len(),
        outcome.frames.len(),
        args.calib.display()
    );
    print!("{}", outcome.quantized.report);
    if let (Some(dir), Some(check)) = (&args.check, &outcome.check) {
        println!("\nheld-out frames in {}:", dir.display());
        print!("{check}");
    }
    Ok(())
}
