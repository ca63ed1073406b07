//! The `--dataset` option of every tracking command, and loading any supported dataset into
//! the same in-memory sequence.
//!
//! # Forms
//! | text | dataset | reader |
//! |---|---|---|
//! | `tum:DIR` or a bare `DIR` | a TUM RGB-D layout folder (also what `host-sim synth` writes) | [`crate::data::tum`] |
//! | `ethl:ROOT/SEQ/COND` or `ethl:DIR` | ETHL (Park et al. 2017), e.g. `ethl:data/ethl/ethl1/global` | [`crate::data::ethl`] |
//! | `vkitti:ROOT/SEQ/COND` | Virtual KITTI 1.3.1 (`0001/clone`) or 2.0 (`Scene01/clone`) | [`crate::data::vkitti`] |
//! | `kitti:ROOT/SEQ[@COND]` | KITTI odometry stereo, e.g. `kitti:data/kitti/05@dark` | [`crate::data::kitti`] |
//!
//! A text whose part before the first `:` is not a word of lowercase letters (such as a path
//! with a colon further on) is a TUM folder; an unknown word such as `vkiti:` is a usage
//! error unless a file of that exact name exists.
//! The KITTI condition is the paper's affine change `I' = clamp(a I + b)`: `@clone`
//! (`a` 1, `b` 0), `@light` (1.5, 0.1), `@dark` (0.8, -0.2), or numbers `@a,b`.
//!
//! # What every reader yields
//! [`load_dataset`] gives a [`LoadedSequence`] whatever the dataset: frames preprocessed as
//! the paper does (undistorted when needed, resized to cover the working size and
//! centre-cropped, intrinsics adjusted exactly, see [`crate::data::preprocess`]), in time
//! order, with ground truth (camera to world) where the dataset has it. The frames' `depth`
//! holds metres for the RGB-D datasets and, for KITTI, the stereo disparity in pixels of
//! the working-size image ([`DepthKind`]); [`LoadedSequence::config`] picks the tracker
//! preset that matches.

use crate::convert::pinhole;
use crate::data::camera::Camera;
use crate::data::preprocess::Preprocess;
use crate::data::stereo::StereoParams;
use crate::data::tum::{Frame, Sequence, SequenceOptions};
use crate::data::{ethl, kitti, vkitti};
use crate::metrics::{ETHL_SEGMENTS_M, KITTI_SEGMENTS_M, VKITTI_SEGMENTS_M};
use crate::progress::Progress;
use crate::vo::LoadedSequence;
use crate::{Error, Result};
use rayon::prelude::*;
use std::fmt;
use std::path::{Path, PathBuf};
use tracker_core::Config;

/// A dataset sequence named on the command line (see the module docs for the forms).
#[derive(Clone, Debug, PartialEq)]
pub enum DatasetSpec {
    /// A TUM RGB-D layout folder.
    Tum(PathBuf),
    /// An ETHL condition folder, or `ROOT/SEQ/COND` resolved by [`ethl::resolve`].
    Ethl(PathBuf),
    /// A Virtual KITTI sequence in one condition.
    Vkitti {
        /// The dataset root (holding `vkitti_1.3.1_rgb/...` or `Scene01/...`).
        root: PathBuf,
        /// Sequence (`0001`, ... or `Scene01`, ...).
        seq: String,
        /// Condition (`clone`, `morning`, `overcast`, `sunset`, `fog`, `rain`, `15-deg-left`, ...).
        cond: String,
    },
    /// A KITTI odometry sequence, optionally under an affine brightness change.
    Kitti {
        /// The dataset root (holding `sequences/` and `poses/`).
        root: PathBuf,
        /// Sequence number as in the folder name (`00` ..= `21`).
        seq: String,
        /// `(a, b)` of `I' = clamp(a I + b, 0, 1)`, or `None` for the images as they are.
        affine: Option<(f32, f32)>,
    },
}

/// The family of a dataset: it sets the tracker preset and the segment lengths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DatasetKind {
    /// TUM RGB-D layout (indoor RGB-D; ETHL settings).
    Tum,
    /// ETHL (indoor RGB-D).
    Ethl,
    /// Virtual KITTI (synthetic driving, RGB-D).
    Vkitti,
    /// KITTI odometry (stereo).
    Kitti,
}

impl DatasetKind {
    /// The paper's segment lengths for this dataset (m): ETHL (and TUM) 0.25 ..= 3,
    /// Virtual KITTI 25 ..= 300, KITTI 100 ..= 800.
    pub fn segments(self) -> &'static [f64] {
        match self {
            DatasetKind::Tum | DatasetKind::Ethl => &ETHL_SEGMENTS_M,
            DatasetKind::Vkitti => &VKITTI_SEGMENTS_M,
            DatasetKind::Kitti => &KITTI_SEGMENTS_M,
        }
    }

    /// The tracker preset: [`Config::ethl`] for TUM and ETHL, [`Config::vkitti`], and
    /// [`Config::kitti`] with the sequence's `fx * baseline` when the depth is disparity.
    pub fn config(self, depth: DepthKind) -> Config {
        match (self, depth) {
            (_, DepthKind::Disparity { fx_baseline }) => Config::kitti(fx_baseline),
            (DatasetKind::Vkitti, DepthKind::Metric) => Config::vkitti(),
            _ => Config::ethl(),
        }
    }

    /// Lowercase name, as in the `--dataset` prefix.
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Tum => "tum",
            DatasetKind::Ethl => "ethl",
            DatasetKind::Vkitti => "vkitti",
            DatasetKind::Kitti => "kitti",
        }
    }
}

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

fn usage_forms() -> &'static str {
    "expected tum:DIR, ethl:ROOT/SEQ/COND, vkitti:ROOT/SEQ/COND, kitti:ROOT/SEQ[@light|@dark|@clone|@a,b] \
     or a TUM folder"
}

fn nonempty<'a>(text: &str, rest: &'a str) -> Result<&'a str> {
    if rest.is_empty() {
        return Err(Error::Usage(format!(
            "--dataset {text:?}: no path; {}",
            usage_forms()
        )));
    }
    Ok(rest)
}

/// Splits `ROOT/SEQ` into the root (`.` when absent) and the last component.
fn split_last(text: &str, path: &Path, what: &str) -> Result<(PathBuf, String)> {
    let name = path
        .file_name()
        .and_then(|s| s.to_str())
        .filter(|s| !s.is_empty())
        .ok_or_else(|| {
            Error::Usage(format!(
                "--dataset {text:?}: {} has no {what} name; {}",
                path.display(),
                usage_forms()
            ))
        })?;
    let root = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((root, name.to_string()))
}

impl DatasetSpec {
    /// Parses the `--dataset` text (see the module docs).
    ///
    /// # Errors
    /// [`Error::Usage`] naming the text: an empty path, a missing sequence or condition, an
    /// unknown KITTI condition, an unknown dataset prefix.
    pub fn parse(text: &str) -> Result<DatasetSpec> {
        if text.is_empty() {
            return Err(Error::Usage(format!(
                "--dataset is empty; {}",
                usage_forms()
            )));
        }
        let prefixed = text
            .split_once(':')
            .filter(|(k, _)| k.len() >= 2 && k.bytes().all(|b| b.is_ascii_lowercase()));
        let Some((kind, rest)) = prefixed else {
            return Ok(DatasetSpec::Tum(PathBuf::from(text)));
        };
        match kind {
            "tum" => Ok(DatasetSpec::Tum(PathBuf::from(nonempty(text, rest)?))),
            "ethl" => Ok(DatasetSpec::Ethl(PathBuf::from(nonempty(text, rest)?))),
            "vkitti" => {
                let path = Path::new(nonempty(text, rest)?);
                let (rest, cond) = split_last(text, path, "condition")?;
                if rest == Path::new(".") && path.parent().is_none_or(|p| p.as_os_str().is_empty())
                {
                    return Err(Error::Usage(format!(
                        "--dataset {text:?}: expected vkitti:ROOT/SEQ/COND, e.g. vkitti:data/vkitti/0001/clone"
                    )));
                }
                let (root, seq) = split_last(text, &rest, "sequence")?;
                Ok(DatasetSpec::Vkitti { root, seq, cond })
            }
            "kitti" => {
                let rest = nonempty(text, rest)?;
                let (path, affine) = match rest.rsplit_once('@') {
                    Some((p, c)) => (p, Some(parse_affine(text, c)?)),
                    None => (rest, None),
                };
                let (root, seq) = split_last(text, Path::new(nonempty(text, path)?), "sequence")?;
                Ok(DatasetSpec::Kitti { root, seq, affine })
            }
            other => {
                if Path::new(text).exists() {
                    Ok(DatasetSpec::Tum(PathBuf::from(text)))
                } else {
                    Err(Error::Usage(format!(
                        "--dataset {text:?}: unknown dataset kind {other:?}; {}",
                        usage_forms()
                    )))
                }
            }
        }
    }

    /// The dataset family.
    pub fn kind(&self) -> DatasetKind {
        match self {
            DatasetSpec::Tum(_) => DatasetKind::Tum,
            DatasetSpec::Ethl(_) => DatasetKind::Ethl,
            DatasetSpec::Vkitti { .. } => DatasetKind::Vkitti,
            DatasetSpec::Kitti { .. } => DatasetKind::Kitti,
        }
    }
}

fn parse_affine(text: &str, cond: &str) -> Result<(f32, f32)> {
    if let Some(ab) = kitti::affine_condition(cond) {
        return Ok(ab);
    }
    let bad = || {
        Error::Usage(format!(
            "--dataset {text:?}: unknown KITTI condition {cond:?}; expected clone, light, dark or a,b (I' = a I + b)"
        ))
    };
    let (a, b) = cond.split_once(',').ok_or_else(bad)?;
    let (a, b): (f32, f32) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a.is_finite() && b.is_finite() && a > 0.0) {
        return Err(bad());
    }
    Ok((a, b))
}

impl fmt::Display for DatasetSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DatasetSpec::Tum(p) => write!(f, "tum:{}", p.display()),
            DatasetSpec::Ethl(p) => write!(f, "ethl:{}", p.display()),
            DatasetSpec::Vkitti { root, seq, cond } => {
                write!(f, "vkitti:{}", root.join(seq).join(cond).display())
            }
            DatasetSpec::Kitti { root, seq, affine } => {
                write!(f, "kitti:{}", root.join(seq).display())?;
                match affine {
                    Some((a, b)) => write!(f, "@{a},{b}"),
                    None => Ok(()),
                }
            }
        }
    }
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
    /// The paper's working size, all frames, the dataset's own camera, OpenCV's matcher.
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

fn load_tum_layout(
    seq: Sequence,
    kind: DatasetKind,
    spec: &DatasetSpec,
    opts: &LoadOptions,
) -> Result<LoadedSequence> {
    let plan = seq.plan(&Preprocess {
        size: Some(opts.size),
    })?;
    let n = opts.max_frames.unwrap_or(usize::MAX).min(seq.len());
    let frames = load_frames(&spec.to_string(), n, opts.quiet, |i| {
        seq.load_with(i, &plan)
    })?;
    let (width, height) = plan.output_size();
    Ok(LoadedSequence {
        root: seq.root.clone(),
        camera: pinhole(plan.camera())?,
        width,
        height,
        frames,
        kind,
        depth_kind: DepthKind::Metric,
    })
}

/// Opens and loads any supported dataset at the working size (frames decoded in parallel).
///
/// # Errors
/// Everything the readers report, each naming the file (and line): missing folders or
/// conditions (listing the ones that exist), missing frames, malformed lists, poses or
/// calibration, images of the wrong size or type; `--camera` with KITTI.
pub fn load_dataset(spec: &DatasetSpec, opts: &LoadOptions) -> Result<LoadedSequence> {
    let prep = Preprocess {
        size: Some(opts.size),
    };
    match spec {
        DatasetSpec::Tum(dir) => {
            let seq = Sequence::open(
                dir,
                &SequenceOptions {
                    camera: opts.camera,
                    ..SequenceOptions::default()
                },
            )?;
            load_tum_layout(seq, DatasetKind::Tum, spec, opts)
        }
        DatasetSpec::Ethl(path) => {
            let seq = ethl::open(path, opts.camera)?;
            load_tum_layout(seq, DatasetKind::Ethl, spec, opts)
        }
        DatasetSpec::Vkitti { root, seq, cond } => {
            let s = vkitti::VkittiSequence::open(root, seq, cond, opts.camera)?;
            let plan = s.plan(&prep)?;
            let n = opts.max_frames.unwrap_or(usize::MAX).min(s.frames.len());
            let frames = load_frames(&spec.to_string(), n, opts.quiet, |i| s.load_with(i, &plan))?;
            let (width, height) = plan.output_size();
            Ok(LoadedSequence {
                root: s.dir.clone(),
                camera: pinhole(plan.camera())?,
                width,
                height,
                frames,
                kind: DatasetKind::Vkitti,
                depth_kind: DepthKind::Metric,
            })
        }
        DatasetSpec::Kitti { root, seq, affine } => {
            if opts.camera.is_some() {
                return Err(Error::Usage(
                    "--camera does not apply to KITTI: intrinsics and baseline come from the sequence's calib.txt"
                        .into(),
                ));
            }
            opts.stereo.validate()?;
            let s = kitti::KittiSequence::open(root, seq, *affine)?;
            let plan = s.plan(&prep)?;
            let n = opts.max_frames.unwrap_or(usize::MAX).min(s.frames.len());
            let frames = load_frames(&spec.to_string(), n, opts.quiet, |i| {
                s.load_with(i, &plan, &opts.stereo)
            })?;
            let (width, height) = plan.output_size();
            let camera = pinhole(plan.camera())?;
            Ok(LoadedSequence {
                root: s.dir.clone(),
                camera,
                width,
                height,
                frames,
                kind: DatasetKind::Kitti,
                depth_kind: DepthKind::Disparity {
                    fx_baseline: (plan.camera().fx * s.baseline) as f32,
                },
            })
        }
    }
}

/// The frames of one sequence in one condition, by an identifier that is the same for the
/// same frame in every condition of the sequence: the frame number (Virtual KITTI, KITTI)
/// or the colour timestamp in microseconds (TUM layout, ETHL).
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionFrames {
    /// The condition's name (the spec as given).
    pub condition: String,
    /// The folder the frames were listed from.
    pub source: PathBuf,
    /// Frame identifiers, increasing.
    pub ids: Vec<u64>,
}

impl ConditionFrames {
    /// Lists the frames of `spec` without loading any image beyond what opening checks.
    ///
    /// # Errors
    /// As the reader's `open`.
    pub fn of(spec: &DatasetSpec, camera: Option<Camera>) -> Result<ConditionFrames> {
        let micros = |seq: &Sequence| -> Vec<u64> {
            seq.frames
                .iter()
                .map(|f| (f.t * 1e6).round().max(0.0) as u64)
                .collect()
        };
        let (source, ids) = match spec {
            DatasetSpec::Tum(dir) => {
                let seq = Sequence::open(
                    dir,
                    &SequenceOptions {
                        camera,
                        ..SequenceOptions::default()
                    },
                )?;
                (seq.root.clone(), micros(&seq))
            }
            DatasetSpec::Ethl(path) => {
                let seq = ethl::open(path, camera)?;
                (seq.root.clone(), micros(&seq))
            }
            DatasetSpec::Vkitti { root, seq, cond } => {
                let s = vkitti::VkittiSequence::open(root, seq, cond, camera)?;
                let ids = s.frames.iter().map(|f| u64::from(f.id)).collect();
                (s.dir, ids)
            }
            DatasetSpec::Kitti { root, seq, affine } => {
                let s = kitti::KittiSequence::open(root, seq, *affine)?;
                let ids = (0..s.frames.len() as u64).collect();
                (s.dir, ids)
            }
        };
        Ok(ConditionFrames {
            condition: spec.to_string(),
            source,
            ids,
        })
    }

    /// Position of frame `id` in this condition.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        self.ids.binary_search(&id).ok()
    }
}

/// The frames shared by several conditions of one sequence (training pairs, teach and repeat).
#[derive(Clone, Debug, PartialEq)]
pub struct Pairing {
    /// Identifiers present in every condition, increasing.
    pub ids: Vec<u64>,
    /// Per condition, the identifiers it lacks (they are left out of `ids`); only
    /// conditions that lack some are listed.
    pub skipped: Vec<(String, Vec<u64>)>,
}

/// Pairs the same frames across conditions.
///
/// Conditions of one sequence show the same trajectory, so they must span the same frames:
/// when their first or last identifiers differ (a truncated or different sequence), that is
/// an error naming both. Frames missing inside the common span of some condition are left
/// out of every condition and reported in [`Pairing::skipped`].
///
/// # Errors
/// [`Error::Invalid`] for no conditions, a condition without frames, or mismatched spans.
pub fn pair_conditions(sets: &[ConditionFrames]) -> Result<Pairing> {
    let first = sets
        .first()
        .ok_or_else(|| Error::Invalid("pairing conditions: none given".into()))?;
    for s in sets {
        if s.ids.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: condition {} has no frames",
                s.source.display(),
                s.condition
            )));
        }
    }
    let span = |s: &ConditionFrames| (s.ids[0], s.ids[s.ids.len() - 1]);
    for s in &sets[1..] {
        if span(s) != span(first) {
            return Err(Error::Invalid(format!(
                "mismatched frame counts between conditions: {} ({}) has {} frames ({} ..= {}), \
                 {} ({}) has {} frames ({} ..= {})",
                first.condition,
                first.source.display(),
                first.ids.len(),
                span(first).0,
                span(first).1,
                s.condition,
                s.source.display(),
                s.ids.len(),
                span(s).0,
                span(s).1
            )));
        }
    }
    let mut all: Vec<u64> = sets.iter().flat_map(|s| s.ids.iter().copied()).collect();
    all.sort_unstable();
    all.dedup();
    let mut skipped = Vec::new();
    for s in sets {
        let missing: Vec<u64> = all
            .iter()
            .copied()
            .filter(|&id| s.index_of(id).is_none())
            .collect();
        if !missing.is_empty() {
            skipped.push((s.condition.clone(), missing));
        }
    }
    let ids = all
        .into_iter()
        .filter(|&id| sets.iter().all(|s| s.index_of(id).is_some()))
        .collect();
    Ok(Pairing { ids, skipped })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_form() {
        assert_eq!(
            DatasetSpec::parse("data/seq").unwrap(),
            DatasetSpec::Tum("data/seq".into())
        );
        assert_eq!(
            DatasetSpec::parse("tum:/a/b").unwrap(),
            DatasetSpec::Tum("/a/b".into())
        );
        assert_eq!(
            DatasetSpec::parse("ethl:r/ethl1/global").unwrap(),
            DatasetSpec::Ethl("r/ethl1/global".into())
        );
        assert_eq!(
            DatasetSpec::parse("vkitti:/d/vk/0001/clone/").unwrap(),
            DatasetSpec::Vkitti {
                root: "/d/vk".into(),
                seq: "0001".into(),
                cond: "clone".into()
            }
        );
        assert_eq!(
            DatasetSpec::parse("vkitti:0001/sunset").unwrap(),
            DatasetSpec::Vkitti {
                root: ".".into(),
                seq: "0001".into(),
                cond: "sunset".into()
            }
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/05@dark").unwrap(),
            DatasetSpec::Kitti {
                root: "/k".into(),
                seq: "05".into(),
                affine: Some((0.8, -0.2))
            }
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/05@1.2,-0.05").unwrap(),
            DatasetSpec::Kitti {
                root: "/k".into(),
                seq: "05".into(),
                affine: Some((1.2, -0.05))
            }
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/00").unwrap().to_string(),
            "kitti:/k/00"
        );
        // A path with a colon that is not a dataset prefix.
        assert_eq!(
            DatasetSpec::parse("/x/a:b").unwrap(),
            DatasetSpec::Tum("/x/a:b".into())
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/05").unwrap().kind(),
            DatasetKind::Kitti
        );
    }

    #[test]
    fn bad_specs_are_usage_errors() {
        for (text, want) in [
            ("", "empty"),
            ("ethl:", "no path"),
            ("vkitti:clone", "vkitti:ROOT/SEQ/COND"),
            ("kitti:/k/05@dim", "unknown KITTI condition"),
            ("kitti:/k/05@-1,0", "unknown KITTI condition"),
            ("kitti:@light", "no path"),
            ("vkiti:/nowhere/0001/clone", "unknown dataset kind"),
        ] {
            let e = DatasetSpec::parse(text).unwrap_err();
            assert!(matches!(e, Error::Usage(_)), "{text}: {e}");
            assert!(e.to_string().contains(want), "{text}: {e}");
        }
    }

    #[test]
    fn presets_and_segments_follow_the_kind() {
        assert_eq!(DatasetKind::Ethl.config(DepthKind::Metric), Config::ethl());
        assert_eq!(
            DatasetKind::Vkitti.config(DepthKind::Metric),
            Config::vkitti()
        );
        let k = DatasetKind::Kitti.config(DepthKind::Disparity { fx_baseline: 190.0 });
        assert_eq!(k, Config::kitti(190.0));
        assert_eq!(DatasetKind::Kitti.segments(), &KITTI_SEGMENTS_M);
        assert_eq!(DatasetKind::Vkitti.segments()[0], 25.0);
        assert_eq!(DatasetKind::Tum.segments(), &ETHL_SEGMENTS_M);
    }

    fn frames(cond: &str, ids: &[u64]) -> ConditionFrames {
        ConditionFrames {
            condition: cond.into(),
            source: PathBuf::from(format!("/d/{cond}")),
            ids: ids.to_vec(),
        }
    }

    #[test]
    fn pairing_skips_holes_and_rejects_other_spans() {
        let p = pair_conditions(&[
            frames("clone", &[0, 1, 2, 3, 4]),
            frames("sunset", &[0, 1, 3, 4]),
            frames("fog", &[0, 1, 2, 3, 4]),
        ])
        .unwrap();
        assert_eq!(p.ids, vec![0, 1, 3, 4]);
        assert_eq!(p.skipped, vec![("sunset".to_string(), vec![2])]);
        let e = pair_conditions(&[frames("clone", &[0, 1, 2, 3]), frames("rain", &[0, 1, 2])])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mismatched frame counts")
                && e.contains("/d/rain")
                && e.contains("3 frames"),
            "{e}"
        );
        assert!(pair_conditions(&[]).is_err());
        assert!(pair_conditions(&[frames("a", &[])]).is_err());
    }
}
