//! Applying the canonical appearance transformation (CAT) on the host: the float model
//! (`.catf`, run by `cat-int8`'s float reference) and the int8 model (`.cat8`, run by the
//! same int8 engine as the firmware).

use crate::data::image::{GrayImage, RgbImage};
use crate::{Error, Result};
use cat_int8::float::{input_from_u8, output_to_u8, FloatModel};
use cat_int8::{Model, UNetConfig};
use std::path::{Path, PathBuf};

/// File name of the float model inside a model folder.
pub const FLOAT_FILE: &str = "model.catf";
/// File name of the int8 model inside a model folder.
pub const INT8_FILE: &str = "model.cat8";

/// Which implementation of the CAT to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// f32 reference.
    Float,
    /// int8, as on the board.
    Int8,
}

/// A loaded CAT model in one precision.
pub enum Cat {
    /// The float model.
    Float(Box<FloatModel>),
    /// The int8 blob (checked by [`Model::parse`] at load) and its configuration.
    Int8 {
        /// The blob bytes.
        blob: Vec<u8>,
        /// Its configuration.
        config: UNetConfig,
    },
}

impl Cat {
    /// Loads `dir/model.catf` or `dir/model.cat8`.
    ///
    /// # Errors
    /// A missing, truncated or corrupt file, naming it.
    pub fn load(dir: &Path, precision: Precision) -> Result<Cat> {
        let file = match precision {
            Precision::Float => FLOAT_FILE,
            Precision::Int8 => INT8_FILE,
        };
        Cat::load_file(&dir.join(file), precision)
    }

    /// Loads a float (`.catf`) or int8 (`.cat8`) model file.
    ///
    /// # Errors
    /// A missing, truncated or corrupt file, naming it.
    pub fn load_file(path: &Path, precision: Precision) -> Result<Cat> {
        match precision {
            Precision::Float => {
                let m =
                    FloatModel::read(path).map_err(|e| Error::format(path, None, e.to_string()))?;
                Ok(Cat::Float(Box::new(m)))
            }
            Precision::Int8 => {
                let blob = std::fs::read(path).map_err(|e| Error::io(path, e))?;
                let config = Model::parse(&blob)
                    .map_err(|e| Error::format(path, None, e.to_string()))?
                    .config();
                Ok(Cat::Int8 { blob, config })
            }
        }
    }

    /// An int8 model from blob bytes (checked).
    ///
    /// # Errors
    /// [`Error::Invalid`] when the blob is rejected.
    pub fn from_blob(blob: Vec<u8>) -> Result<Cat> {
        let config = Model::parse(&blob)
            .map_err(|e| Error::Invalid(format!("CAT blob: {e}")))?
            .config();
        Ok(Cat::Int8 { blob, config })
    }

    /// The network configuration.
    pub fn config(&self) -> UNetConfig {
        match self {
            Cat::Float(m) => m.config(),
            Cat::Int8 { config, .. } => *config,
        }
    }

    /// Input `(width, height)` of the network.
    pub fn size(&self) -> (usize, usize) {
        let c = self.config();
        (c.width as usize, c.height as usize)
    }

    /// Transforms one frame (its colour image, of the network's size) into the canonical
    /// gray appearance.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the image size or channels do not fit the network.
    pub fn apply(&self, rgb: &RgbImage) -> Result<GrayImage> {
        let c = self.config();
        let (w, h) = self.size();
        if (rgb.width, rgb.height) != (w, h) {
            return Err(Error::Invalid(format!(
                "CAT input is {}x{}, the model takes {}x{}",
                rgb.width, rgb.height, w, h
            )));
        }
        if c.out_channels != 1 {
            return Err(Error::Invalid(format!(
                "the tracker needs a gray CAT (model has {} output channels)",
                c.out_channels
            )));
        }
        let input: Vec<u8> = match c.in_channels {
            1 => rgb.to_gray().data,
            3 => (0..3)
                .flat_map(|ch| rgb.data.iter().skip(ch).step_by(3).copied())
                .collect(),
            n => {
                return Err(Error::Invalid(format!(
                    "unsupported CAT input channels: {n}"
                )))
            }
        };
        let data = match self {
            Cat::Float(m) => output_to_u8(
                &m.forward(&input_from_u8(&input))
                    .map_err(|e| Error::Invalid(format!("CAT: {e}")))?,
            ),
            Cat::Int8 { blob, config } => {
                let model =
                    Model::parse(blob).map_err(|e| Error::Invalid(format!("CAT blob: {e}")))?;
                let arena_len = cat_int8::plan::arena_bytes(config)
                    .map_err(|e| Error::Invalid(format!("CAT: {e}")))?;
                let mut arena = vec![0u8; arena_len];
                let mut out = vec![0u8; config.output_len()];
                cat_int8::run_with(
                    &cat_int8::kernels::fast::Fast,
                    &model,
                    &input,
                    &mut out,
                    &mut arena,
                )
                .map_err(|e| Error::Invalid(format!("CAT: {e}")))?;
                out
            }
        };
        Ok(GrayImage {
            width: w,
            height: h,
            data,
        })
    }
}

/// The network input (8-bit, planar) for a colour image of the network's size: gray for
/// a 1-channel model, planar RGB for a 3-channel one.
///
/// # Errors
/// [`Error::Invalid`] for other channel counts.
pub fn model_input(rgb: &RgbImage, c: &UNetConfig) -> Result<Vec<u8>> {
    match c.in_channels {
        1 => Ok(rgb.to_gray().data),
        3 => Ok((0..3)
            .flat_map(|ch| rgb.data.iter().skip(ch).step_by(3).copied())
            .collect()),
        n => Err(Error::Invalid(format!(
            "unsupported CAT input channels: {n}"
        ))),
    }
}

/// The default model folder (the shipped micro model).
pub fn default_model_dir() -> PathBuf {
    PathBuf::from("models/micro")
}
