//! What every dataset reader gives: an opened sequence behind one trait
//! ([`SequenceReader`]), and the same loaded sequence whatever the dataset
//! ([`LoadedSequence`], by [`load_dataset`]).
//!
//! Opening a sequence (`DatasetSpec::open`) reads its lists, calibration and ground truth
//! and checks the first frame; nothing else is decoded. Loading preprocesses every frame as
//! the paper does (undistorted when needed, resized to cover the working size and
//! centre-cropped, intrinsics adjusted exactly, see [`crate::data::preprocess`]), decoded in
//! parallel and kept in time order, with ground truth (camera to world) where the dataset
//! has it. The frames' `depth` holds metres for the RGB-D datasets and, for KITTI, the
//! stereo disparity in pixels of the working-size image ([`DepthKind`]);
//! [`LoadedSequence::preset`] picks the tracker preset that matches.

use crate::convert::pinhole;
use crate::data::camera::Camera;
use crate::data::kind::DatasetKind;
use crate::data::preprocess::{Plan, Preprocess};
use crate::data::spec::DatasetSpec;
use crate::data::stereo::StereoParams;
use crate::data::trajectory::Stamped;
use crate::data::tum::Frame;
use crate::progress::Progress;
use crate::{Error, Pose, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use tracker_core::{Config, PinholeCamera};

/// What the per-pixel `depth` values of the loaded frames mean.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DepthKind {
    /// Depth along the optical axis in metres (`0` = no measurement).
    Metric,
    /// Stereo disparity in pixels of the working-size (pyramid level 0) image (`0` =
    /// invalid); depth is `fx_baseline / disparity`.
    Disparity {
        /// Working-size focal length times the stereo baseline (pixels x metres).
        fx_baseline: f32,
    },
}

/// What every opened sequence has: its folder, the stored images' camera and size, and
/// the number of frames.
#[derive(Clone, Copy, Debug)]
pub struct Opened<'a> {
    /// The folder the frames come from (named in messages).
    pub dir: &'a Path,
    /// Intrinsics of the stored images (`size` set).
    pub camera: &'a Camera,
    /// Stored image `(width, height)`, the same for every frame.
    pub size: (usize, usize),
    /// Number of frames.
    pub frames: usize,
}

impl<'a> Opened<'a> {
    /// The header of a reader with these fields.
    pub fn new(dir: &'a Path, camera: &'a Camera, size: (usize, usize), frames: usize) -> Self {
        Opened {
            dir,
            camera,
            size,
            frames,
        }
    }
}

/// An opened sequence of one dataset in one condition: its frames listed and checked,
/// nothing decoded beyond the first frame.
pub trait SequenceReader: Sync {
    /// Folder, camera, size and frame count.
    fn opened(&self) -> Opened<'_>;

    /// An identifier per frame, in order, that is the same for the same frame in every
    /// condition of the sequence: the frame number (Virtual KITTI, KITTI) or the colour
    /// timestamp in microseconds (TUM layout, ETHL).
    fn frame_ids(&self) -> Vec<u64>;

    /// Loads frame `i` with a plan from [`SequenceReader::plan`].
    ///
    /// # Errors
    /// An index out of range; unreadable images or images of another size, naming the
    /// file; a plan made for another size.
    fn load_with(&self, i: usize, plan: &Plan) -> Result<Frame>;

    /// What the loaded frames' depth values are, for frames loaded with `plan`.
    fn depth_kind(&self, _plan: &Plan) -> DepthKind {
        DepthKind::Metric
    }

    /// The preprocessing plan for this sequence's images, to load many frames with
    /// [`SequenceReader::load_with`] without rebuilding the undistortion map each time.
    ///
    /// # Errors
    /// An empty target size.
    fn plan(&self, prep: &Preprocess) -> Result<Plan> {
        let o = self.opened();
        prep.plan(o.camera, o.size.0, o.size.1)
    }
}

/// Entry `i` of a reader's frame list, or an error naming the folder.
///
/// # Errors
/// [`Error::Invalid`] for an index out of range.
pub(crate) fn frame_entry<'a, T>(frames: &'a [T], i: usize, dir: &Path) -> Result<&'a T> {
    frames.get(i).ok_or_else(|| {
        Error::Invalid(format!(
            "{}: frame {i} requested, the sequence has {}",
            dir.display(),
            frames.len()
        ))
    })
}

/// An error for an image of `found` size in a sequence of `size` frames, naming the file.
pub(crate) fn size_error(path: &Path, found: (usize, usize), size: (usize, usize)) -> Error {
    Error::format(
        path,
        None,
        format!(
            "image is {}x{}, the sequence's frames are {}x{}",
            found.0, found.1, size.0, size.1
        ),
    )
}

/// How to load a dataset.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Working size `(width, height)`.
    pub size: (usize, usize),
    /// Use only the first N frames.
    pub max_frames: Option<usize>,
    /// Intrinsics of the stored images given by the user (`--camera`); not for KITTI,
    /// whose intrinsics and baseline come from `calib.txt`.
    pub camera: Option<Camera>,
    /// No progress bar.
    pub quiet: bool,
    /// Block matching of the KITTI stereo pairs.
    pub stereo: StereoParams,
}

impl LoadOptions {
    /// Working size `size`, all frames, the dataset's own camera, OpenCV's matcher.
    pub fn new(size: (usize, usize)) -> Self {
        LoadOptions {
            size,
            max_frames: None,
            camera: None,
            quiet: true,
            stereo: StereoParams::default(),
        }
    }
}

/// A sequence loaded at the working size, ready to track (whatever the dataset).
#[derive(Debug)]
pub struct LoadedSequence {
    /// The folder it came from.
    pub root: PathBuf,
    /// Working-size intrinsics.
    pub camera: PinholeCamera,
    /// Working width.
    pub width: usize,
    /// Working height.
    pub height: usize,
    /// The frames, in time order. Their `depth` is in metres, or for
    /// [`DepthKind::Disparity`] the stereo disparity in working-size pixels.
    pub frames: Vec<Frame>,
    /// The dataset family (tracker preset, segment lengths).
    pub kind: DatasetKind,
    /// What the frames' `depth` values are.
    pub depth_kind: DepthKind,
}

impl LoadedSequence {
    /// The tracker preset for this sequence: ETHL settings for TUM and ETHL, Virtual KITTI's,
    /// or KITTI's stereo settings with this sequence's working-size `fx * baseline`.
    pub fn preset(&self) -> Config {
        self.kind.preset(self.depth_kind)
    }

    /// Ground truth at the frame times (frames without ground truth are left out).
    pub fn groundtruth(&self) -> Vec<Stamped> {
        self.frames
            .iter()
            .filter_map(|f| f.gt.map(|pose| Stamped { t: f.t, pose }))
            .collect()
    }

    /// The pose the tracker starts from: ground truth of frame 0 (identity if unknown).
    pub fn initial_pose(&self) -> Pose {
        self.frames
            .first()
            .and_then(|f| f.gt)
            .unwrap_or_else(Pose::identity)
    }
}

/// Loads frames `0..n` in parallel (the result keeps frame order).
fn load_frames(
    label: &str,
    n: usize,
    quiet: bool,
    load: impl Fn(usize) -> Result<Frame> + Sync,
) -> Result<Vec<Frame>> {
    let bar = Progress::new(format!("loading {label}"), n as u64, quiet);
    let frames: Result<Vec<Frame>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let f = load(i);
            bar.inc(1);
            f
        })
        .collect();
    bar.finish();
    frames
}

/// Opens and loads any supported dataset at the working size (frames decoded in parallel).
///
/// # Errors
/// Everything the readers report, each naming the file (and line): missing folders or
/// conditions (listing the ones that exist), missing frames, malformed lists, poses or
/// calibration, images of the wrong size or type; `--camera` with KITTI.
pub fn load_dataset(spec: &DatasetSpec, opts: &LoadOptions) -> Result<LoadedSequence> {
    let reader = spec.open(opts.camera, &opts.stereo)?;
    let plan = reader.plan(&Preprocess {
        size: Some(opts.size),
    })?;
    let opened = reader.opened();
    let n = opts.max_frames.unwrap_or(usize::MAX).min(opened.frames);
    let frames = load_frames(&spec.to_string(), n, opts.quiet, |i| {
        reader.load_with(i, &plan)
    })?;
    let (width, height) = plan.output_size();
    Ok(LoadedSequence {
        root: opened.dir.to_path_buf(),
        camera: pinhole(plan.camera())?,
        width,
        height,
        frames,
        kind: spec.kind(),
        depth_kind: reader.depth_kind(&plan),
    })
}

/// Loads one condition for evaluation: the frames at positions `keep` (in the reader's
/// order) or all, each with ground truth.
///
/// # Errors
/// As [`load_dataset`]; [`Error::Invalid`] when no frame is left or there is no ground
/// truth to evaluate against, naming the folder (for KITTI the poses file, checked before
/// any stereo matching).
pub fn load_for_evaluation(
    spec: &DatasetSpec,
    keep: Option<&[usize]>,
    size: (usize, usize),
    quiet: bool,
) -> Result<LoadedSequence> {
    if let DatasetSpec::Kitti { root, seq, .. } = spec {
        // KITTI has ground truth for all frames or none: do not match stereo for nothing.
        let poses = crate::data::kitti::poses_file(root, seq);
        if !poses.is_file() {
            return Err(Error::Invalid(format!(
                "{}: no ground truth to evaluate against",
                poses.display()
            )));
        }
    }
    let mut opts = LoadOptions::new(size);
    opts.quiet = quiet;
    opts.max_frames = keep.map(|k| k.iter().max().map_or(0, |&m| m + 1));
    let mut seq = load_dataset(spec, &opts)?;
    if let Some(keep) = keep {
        let mut all: Vec<Option<Frame>> = seq.frames.into_iter().map(Some).collect();
        seq.frames = keep
            .iter()
            .filter_map(|&i| all.get_mut(i).and_then(Option::take))
            .collect();
    }
    if seq.frames.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no frames to track",
            seq.root.display()
        )));
    }
    if seq.groundtruth().is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no ground truth to evaluate against",
            seq.root.display()
        )));
    }
    Ok(seq)
}
