//! The canonical appearance transformation (CAT) on the host: the float model (`.catf`,
//! run by `cat-int8`'s float reference) and the int8 model (`.cat8`, run by the same int8
//! engine as the firmware, with its fast host kernels), behind one type ([`Cat`]).
//!
//! A [`Cat`] is the loaded, checked model. Running it goes through a [`CatEngine`], made
//! once per run (or per worker thread, see [`Cat::apply_all`]): the int8 blob is parsed and
//! its activation arena allocated there, not per frame.
//!
//! `--cat MODEL` names a model everywhere: a folder holding `model.catf` and/or
//! `model.cat8` (the shipped one is [`shipped::DIR`]), or one `.catf` or `.cat8` file.
//! Commands that evaluate every variant take both models of a folder ([`load_cats`]);
//! commands that make one run take one ([`load_cat`]: of a folder, the int8 model the board
//! runs, else the float one).

use crate::data::image::{luma, GrayImage, RgbImage};
use crate::data::tum::Frame;
use crate::{Error, Result};
use cat_int8::float::FloatModel;
use cat_int8::{Model, UNetConfig};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// File name of the float model inside a model folder.
pub const FLOAT_FILE: &str = "model.catf";
/// File name of the int8 model inside a model folder.
pub const INT8_FILE: &str = "model.cat8";

/// Facts about the shipped model (`models/micro`), as its model card
/// (`models/micro/README.md`) and its training state (`models/micro/state.json`) record
/// them; the help texts that mention the model are made from these, and a test checks them
/// against both files.
pub mod shipped {
    /// The shipped model folder, relative to the repository root.
    pub const DIR: &str = "models/micro";
    /// Seed of the `host-sim synth` dataset it was trained on.
    pub const SEED: u64 = 1;
    /// The scenes it was trained on.
    pub const TRAIN_SCENES: [usize; 9] = [0, 1, 2, 4, 6, 7, 8, 9, 10];
    /// The scene that chose its best epoch (validation loss).
    pub const VALIDATION_SCENE: usize = 3;
    /// The scene it never saw, in training or model selection: the demo's.
    pub const HELD_OUT_SCENE: usize = 5;
    /// The training scenes its int8 blob was calibrated on (every condition).
    pub const CALIB_SCENES: [usize; 3] = [0, 1, 2];
    /// The demo's scenes of [`SEED`]: the held-out scene and the first two after the
    /// rendered training set (scenes 0 to 10), none of which training, model selection or
    /// calibration saw.
    pub const DEMO_SCENES: [usize; 3] = [HELD_OUT_SCENE, 11, 12];

    /// Whether scene `scene` of seed `seed` is one the model never saw: another seed, or a
    /// scene of [`SEED`] outside training, validation and calibration.
    pub fn held_out(seed: u64, scene: usize) -> bool {
        seed != SEED
            || !(TRAIN_SCENES.contains(&scene)
                || scene == VALIDATION_SCENE
                || CALIB_SCENES.contains(&scene))
    }

    /// `0-2, 4, 6-10`: a list of scene numbers with runs shortened.
    pub fn scene_list(scenes: &[usize]) -> String {
        let mut parts: Vec<String> = Vec::new();
        let mut i = 0;
        while i < scenes.len() {
            let mut j = i;
            while j + 1 < scenes.len() && scenes[j + 1] == scenes[j] + 1 {
                j += 1;
            }
            parts.push(if j > i {
                format!("{}-{}", scenes[i], scenes[j])
            } else {
                scenes[i].to_string()
            });
            i = j + 1;
        }
        parts.join(", ")
    }

    /// What a help text says about which scenes the shipped model saw.
    pub fn scenes_help() -> String {
        format!(
            "the shipped model ({DIR}) was trained on scenes {} of seed {SEED}, validated on \
             scene {VALIDATION_SCENE}, and never saw scene {HELD_OUT_SCENE}",
            scene_list(&TRAIN_SCENES)
        )
    }
}

/// Which implementation of the CAT.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// The f32 reference (`.catf`).
    Float,
    /// int8, as on the board (`.cat8`).
    Int8,
}

impl Precision {
    /// The model file of this precision in a model folder.
    pub fn file(self) -> &'static str {
        match self {
            Precision::Float => FLOAT_FILE,
            Precision::Int8 => INT8_FILE,
        }
    }

    /// The precision a model file's extension names, if any.
    pub fn of_file(path: &Path) -> Option<Precision> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("catf") => Some(Precision::Float),
            Some("cat8") => Some(Precision::Int8),
            _ => None,
        }
    }
}

enum Net {
    Float(Box<FloatModel>),
    /// The blob, checked by [`Model::parse`] at load.
    Int8(Vec<u8>),
}

/// Largest input width or height (px) of a CAT model this program runs (the paper's
/// network takes 256 x 192).
pub const MAX_INPUT_SIDE: usize = 1024;
/// Largest activation arena (bytes) of an int8 CAT model this program allocates.
pub const MAX_ARENA_BYTES: usize = 256 << 20;

/// Checks a model's declared input size, and the arena its plan needs, against
/// [`MAX_INPUT_SIDE`] and [`MAX_ARENA_BYTES`] before anything is allocated for it.
fn check_limits(config: &UNetConfig) -> std::result::Result<(), String> {
    let (w, h) = (usize::from(config.width), usize::from(config.height));
    if w > MAX_INPUT_SIDE || h > MAX_INPUT_SIDE {
        return Err(format!(
            "the model declares a {w}x{h} input, beyond the {MAX_INPUT_SIDE} px per side this \
             program runs"
        ));
    }
    let arena = cat_int8::plan::arena_bytes(config).map_err(|e| e.to_string())?;
    if arena > MAX_ARENA_BYTES {
        return Err(format!(
            "the model's activations need {arena} bytes, beyond the {MAX_ARENA_BYTES} this \
             program allocates"
        ));
    }
    Ok(())
}

/// A loaded, checked CAT model in one precision.
pub struct Cat {
    net: Net,
    config: UNetConfig,
    source: PathBuf,
}

impl std::fmt::Debug for Cat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cat")
            .field("precision", &self.precision())
            .field("config", &self.config)
            .field("source", &self.source)
            .finish()
    }
}

impl Cat {
    /// Loads `dir/model.catf` or `dir/model.cat8`.
    ///
    /// # Errors
    /// A missing, truncated or corrupt file, naming it.
    pub fn load(dir: &Path, precision: Precision) -> Result<Cat> {
        Cat::load_file(&dir.join(precision.file()), precision)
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
                check_limits(&m.config()).map_err(|e| Error::format(path, None, e))?;
                Ok(Cat {
                    config: m.config(),
                    net: Net::Float(Box::new(m)),
                    source: path.to_path_buf(),
                })
            }
            Precision::Int8 => {
                let blob = std::fs::read(path).map_err(|e| Error::io(path, e))?;
                Cat::int8(blob, path).map_err(|e| Error::format(path, None, e))
            }
        }
    }

    /// An int8 model from blob bytes (checked); `name` names it in messages.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the blob is rejected.
    pub fn from_blob(blob: Vec<u8>, name: &str) -> Result<Cat> {
        Cat::int8(blob, Path::new(name)).map_err(|e| Error::Invalid(format!("{name}: {e}")))
    }

    fn int8(blob: Vec<u8>, source: &Path) -> std::result::Result<Cat, String> {
        let config = Model::parse(&blob).map_err(|e| e.to_string())?.config();
        check_limits(&config)?;
        Ok(Cat {
            net: Net::Int8(blob),
            config,
            source: source.to_path_buf(),
        })
    }

    /// Float or int8.
    pub fn precision(&self) -> Precision {
        match self.net {
            Net::Float(_) => Precision::Float,
            Net::Int8(_) => Precision::Int8,
        }
    }

    /// The network configuration.
    pub fn config(&self) -> UNetConfig {
        self.config
    }

    /// Input `(width, height)` of the network.
    pub fn size(&self) -> (usize, usize) {
        (self.config.width as usize, self.config.height as usize)
    }

    /// The file it was loaded from (or the name it was given).
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// An engine to run the model with: the int8 blob parsed and the arena allocated once.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the configuration has no arena plan (never for a loaded
    /// model).
    pub fn engine(&self) -> Result<CatEngine<'_>> {
        let bad = |e: &dyn std::fmt::Display| {
            Error::Invalid(format!("{}: CAT: {e}", self.source.display()))
        };
        let (net, arena) = match &self.net {
            Net::Float(m) => (Engine::Float(m), Vec::new()),
            Net::Int8(blob) => {
                let model = Model::parse(blob).map_err(|e| bad(&e))?;
                let len = cat_int8::plan::arena_bytes(&self.config).map_err(|e| bad(&e))?;
                (Engine::Int8(Box::new(model)), vec![0u8; len])
            }
        };
        Ok(CatEngine {
            cat: self,
            net,
            arena,
            input: Vec::with_capacity(self.config.input_len()),
            output: vec![0u8; self.config.output_len()],
        })
    }

    /// The canonical gray appearance of every frame (colour images of the network's size),
    /// in order. Frames are split over the worker threads, each with one engine.
    ///
    /// # Errors
    /// As [`CatEngine::apply`].
    pub fn apply_all(&self, frames: &[Frame]) -> Result<Vec<GrayImage>> {
        let chunk = frames.len().div_ceil(rayon::current_num_threads()).max(1);
        let parts: Vec<Vec<GrayImage>> = frames
            .par_chunks(chunk)
            .map(|part| {
                let mut engine = self.engine()?;
                part.iter().map(|f| engine.apply(&f.rgb)).collect()
            })
            .collect::<Result<_>>()?;
        Ok(parts.into_iter().flatten().collect())
    }
}

enum Engine<'a> {
    Float(&'a FloatModel),
    Int8(Box<Model<'a>>),
}

/// A [`Cat`] ready to run frame after frame: its parsed model, arena and buffers.
pub struct CatEngine<'a> {
    cat: &'a Cat,
    net: Engine<'a>,
    arena: Vec<u8>,
    input: Vec<u8>,
    output: Vec<u8>,
}

impl CatEngine<'_> {
    /// Runs the network on one planar 8-bit input ([`planar_input`]); returns its planar
    /// 8-bit output (`out_channels` planes).
    ///
    /// # Errors
    /// [`Error::Invalid`] for an input of the wrong length.
    pub fn run(&mut self, input: &[u8]) -> Result<&[u8]> {
        let source = &self.cat.source;
        let bad = |e: cat_int8::RunError| Error::Invalid(format!("{}: CAT: {e}", source.display()));
        match &self.net {
            Engine::Float(m) => self.output = m.forward_u8(input).map_err(bad)?,
            Engine::Int8(model) => {
                cat_int8::run_with(
                    &cat_int8::kernels::fast::Fast,
                    model,
                    input,
                    &mut self.output,
                    &mut self.arena,
                )
                .map_err(bad)?;
            }
        }
        Ok(&self.output)
    }

    /// Transforms one frame (its colour image, of the network's size or a whole multiple
    /// of it) into the canonical gray appearance the tracker takes, of the frame's size: a
    /// gray model's output as it is, an RGB model's (the paper's, 3 to 3 channels) turned
    /// to gray as frames are ([`luma`]). A larger frame is averaged down to the network's
    /// size and the output carried up to the frame's by a guided filter
    /// ([`super::guided`]).
    ///
    /// # Errors
    /// [`Error::Invalid`] when the image size or channels do not fit the network, or the
    /// network outputs neither gray nor RGB.
    pub fn apply(&mut self, rgb: &RgbImage) -> Result<GrayImage> {
        let c = self.cat.config;
        let (w, h) = self.cat.size();
        if let Some(k) = super::guided::scale((rgb.width, rgb.height), (w, h)).filter(|&k| k > 1) {
            let small = super::guided::downsample(rgb, k);
            let out = self.apply(&small)?;
            return Ok(super::guided::upsample(
                &rgb.to_gray(),
                &small.to_gray(),
                &out,
            ));
        }
        if (rgb.width, rgb.height) != (w, h) {
            return Err(Error::Invalid(format!(
                "{}: CAT input is {}x{}, the model takes {}x{} or a whole multiple of it",
                self.cat.source.display(),
                rgb.width,
                rgb.height,
                w,
                h
            )));
        }
        if !matches!(c.out_channels, 1 | 3) {
            return Err(Error::Invalid(format!(
                "{}: the tracker takes a gray or RGB CAT (the model has {} output channels)",
                self.cat.source.display(),
                c.out_channels
            )));
        }
        let mut input = std::mem::take(&mut self.input);
        planar_input(rgb, &c, &mut input)?;
        let out = self.run(&input)?;
        let data = if c.out_channels == 3 {
            let (r, rest) = out.split_at(w * h);
            let (g, b) = rest.split_at(w * h);
            r.iter()
                .zip(g)
                .zip(b)
                .map(|((&r, &g), &b)| luma(r, g, b))
                .collect()
        } else {
            out.to_vec()
        };
        self.input = input;
        Ok(GrayImage {
            width: w,
            height: h,
            data,
        })
    }
}

/// The network input (8-bit, planar) for a colour image of the network's size, written to
/// `out`: gray (BT.601 luma) for a 1-channel model, planar RGB for a 3-channel one.
///
/// # Errors
/// [`Error::Invalid`] for other channel counts.
pub fn planar_input(rgb: &RgbImage, c: &UNetConfig, out: &mut Vec<u8>) -> Result<()> {
    out.clear();
    match c.in_channels {
        1 => out.extend(rgb.to_gray().data),
        3 => {
            for ch in 0..3 {
                out.extend(rgb.data.iter().skip(ch).step_by(3));
            }
        }
        n => {
            return Err(Error::Invalid(format!(
                "the model takes {n}-channel images; frames can be gray (1) or RGB (3)"
            )))
        }
    }
    Ok(())
}

/// The CAT models of `--cat MODEL` for commands that evaluate every variant: a folder
/// gives the float model (`model.catf`) and the int8 model (`model.cat8`), each that fails
/// to load being left out with a note (at least one must load); a `.catf` or `.cat8` file
/// gives that one.
///
/// # Errors
/// A model file (named directly) that cannot be read; a folder with no loadable model;
/// models of different input sizes; any other file name.
pub fn load_cats(model: &Path) -> Result<(Vec<Cat>, Vec<String>)> {
    let mut cats = Vec::new();
    let mut notes = Vec::new();
    match Precision::of_file(model) {
        Some(p) => cats.push(Cat::load_file(model, p)?),
        None if model.is_file() => return Err(not_a_model(model)),
        None => {
            for p in [Precision::Float, Precision::Int8] {
                match Cat::load(model, p) {
                    Ok(c) => cats.push(c),
                    Err(e) => notes.push(format!("{} skipped: {e}", p.file())),
                }
            }
        }
    }
    if cats.is_empty() {
        return Err(Error::Usage(format!(
            "--cat {}: no model loaded: {}",
            model.display(),
            notes.join("; ")
        )));
    }
    if let [a, b] = &cats[..] {
        if a.size() != b.size() {
            return Err(Error::Invalid(format!(
                "{}: the float model takes {}x{}, the int8 model {}x{}",
                model.display(),
                a.size().0,
                a.size().1,
                b.size().0,
                b.size().1
            )));
        }
    }
    Ok((cats, notes))
}

/// The one CAT model of `--cat MODEL` for a command that makes one run: a `.catf` or
/// `.cat8` file, or of a folder its int8 model (`model.cat8`, what the board runs) when it
/// has one, else its float model.
///
/// # Errors
/// A model that cannot be read, naming the file; a folder with neither model; any other
/// file name.
pub fn load_cat(model: &Path) -> Result<Cat> {
    match Precision::of_file(model) {
        Some(p) => Cat::load_file(model, p),
        None if model.is_file() => Err(not_a_model(model)),
        None if model.join(INT8_FILE).is_file() => Cat::load(model, Precision::Int8),
        None if model.join(FLOAT_FILE).is_file() => Cat::load(model, Precision::Float),
        None => Err(Error::Usage(format!(
            "--cat {}: neither {INT8_FILE} nor {FLOAT_FILE} there",
            model.display()
        ))),
    }
}

fn not_a_model(model: &Path) -> Error {
    Error::Usage(format!(
        "{}: a CAT model is a folder (with {FLOAT_FILE} and/or {INT8_FILE}), a .catf or a .cat8 file",
        model.display()
    ))
}

#[cfg(test)]
mod tests {
    use super::shipped::scene_list;

    #[test]
    fn scene_lists_shorten_runs() {
        assert_eq!(scene_list(&[0, 1, 2, 4, 6, 7, 8, 9, 10]), "0-2, 4, 6-10");
        assert_eq!(scene_list(&[3]), "3");
        assert_eq!(scene_list(&[]), "");
    }
}
