//! Training pairs from the scenes of `host-sim synth` (rendered) or `host-sim relight`
//! (a real teach run relit from its depth).
//!
//! # Layout
//! ```text
//! DATA/scene_00/static/      # one TUM-layout sequence per condition (rgb.txt, rgb/*.png, ...)
//! DATA/scene_00/global/
//! ...
//! DATA/scene_01/...
//! ```
//! A scene is a folder of `DATA` holding condition folders; a condition folder is one
//! holding an `rgb.txt`. All conditions of a scene render the same frames under the
//! same file names. A pair is one frame of one scene: the input in any condition (the
//! canonical one included: identity pairs), the target the same frame in the canonical
//! condition.
//!
//! # Images
//! Frames are resized to cover a target size and centre-cropped to it
//! ([`crate::data::preprocess`]), then turned to the network's channels (gray: BT.601
//! luma; RGB as is). Training scenes are loaded at `aug_scale` times the network size
//! (the paper: 320 x 240 for a 256 x 192 network, 1.25) and every pair is cut by one
//! random network-sized crop shared by input and target; validation and test scenes
//! are loaded at the network size. Values are normalised to `[-1, 1]`:
//! `x = (v / 255 - 0.5) / 0.5`.

use crate::data::camera::Camera;
use crate::data::image::read_rgb;
use crate::data::preprocess::resize_to;
use crate::data::subfolder_paths;
use crate::data::tum::{Sequence, SequenceOptions, RGB_LIST};
use crate::rng::Rng;
use crate::{Error, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// An image of `channels` interleaved 8-bit planes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Channels (1 gray, 3 RGB).
    pub channels: usize,
    /// Row-major samples, channels interleaved.
    pub data: Vec<u8>,
}

/// One scene, loaded: every condition's frames (as network input) and the canonical
/// frames (as network target).
#[derive(Clone, Debug)]
pub struct Scene {
    /// Folder name of the scene.
    pub name: String,
    /// Condition names, sorted.
    pub conditions: Vec<String>,
    /// Index of the canonical condition in `conditions`.
    pub canonical: usize,
    /// Frame file names (from the canonical condition's `rgb.txt`).
    pub frame_names: Vec<String>,
    /// `inputs[c][f]`: frame `f` in condition `c`, with the network's input channels.
    pub inputs: Vec<Vec<Frame>>,
    /// `targets[f]`: frame `f` in the canonical condition, with the output channels.
    pub targets: Vec<Frame>,
}

/// The scene folders of `data` (subfolders holding at least one condition folder), sorted.
///
/// # Errors
/// An unreadable folder, or none holding a scene.
pub fn scene_dirs(data: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = subfolder_paths(data)?
        .into_iter()
        .filter(|d| {
            subfolder_paths(d)
                .map(|c| c.iter().any(|c| c.join(RGB_LIST).is_file()))
                .unwrap_or(false)
        })
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(Error::format(
            data,
            None,
            "no scene folders (scene/condition/rgb.txt) found",
        ));
    }
    Ok(out)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Converts an RGB image to `channels` (1: luma, 3: as is).
fn to_channels(img: crate::data::image::RgbImage, channels: usize) -> Frame {
    let (width, height) = (img.width, img.height);
    let data = if channels == 1 {
        img.to_gray().data
    } else {
        img.data
    };
    Frame {
        width,
        height,
        channels,
        data,
    }
}

/// Reads an RGB PNG and turns it into a `size` (width, height) frame of `channels`
/// (resize to cover, centre crop).
///
/// # Errors
/// An unreadable or malformed PNG, naming the file.
pub fn load_frame(path: &Path, size: (usize, usize), channels: usize) -> Result<Frame> {
    Ok(to_channels(resize_to(&read_rgb(path)?, size)?, channels))
}

/// Loads scene `dir` at `size` (width, height): every condition's frames with
/// `in_channels`, the canonical ones also with `out_channels`. Only every `stride`-th
/// frame is kept (1: all).
///
/// # Errors
/// No `canonical` condition; a condition lacking one of the canonical frames (naming its
/// `rgb.txt`); frames of different sizes; any read error.
pub fn load_scene(
    dir: &Path,
    canonical: &str,
    size: (usize, usize),
    in_channels: usize,
    out_channels: usize,
    stride: usize,
) -> Result<Scene> {
    let cond_dirs: Vec<PathBuf> = subfolder_paths(dir)?
        .into_iter()
        .filter(|c| c.join(RGB_LIST).is_file())
        .collect();
    let conditions: Vec<String> = cond_dirs.iter().map(|d| file_name(d)).collect();
    let canonical_idx = conditions
        .iter()
        .position(|c| c == canonical)
        .ok_or_else(|| {
            Error::format(
                dir,
                None,
                format!(
                    "no canonical condition folder {canonical:?} (conditions: {})",
                    conditions.join(", ")
                ),
            )
        })?;
    let opts = SequenceOptions {
        camera: Some(Camera::uncalibrated()),
        ..SequenceOptions::default()
    };
    let seqs: Vec<Sequence> = cond_dirs
        .iter()
        .map(|d| Sequence::open(d, &opts))
        .collect::<Result<_>>()?;
    let canon = &seqs[canonical_idx];
    let names: Vec<String> = canon
        .frames
        .iter()
        .step_by(stride.max(1))
        .map(|f| file_name(&f.rgb))
        .collect();
    let size_of = |s: &Sequence| s.size;
    // Paths of every kept frame in every condition, matched by file name.
    let mut paths: Vec<Vec<PathBuf>> = Vec::with_capacity(seqs.len());
    for (c, s) in seqs.iter().enumerate() {
        if size_of(s) != size_of(canon) {
            return Err(Error::format(
                &cond_dirs[c],
                None,
                format!(
                    "frames are {}x{}, the canonical condition's {}x{}",
                    s.size.0, s.size.1, canon.size.0, canon.size.1
                ),
            ));
        }
        let mut by_name: Vec<(String, &PathBuf)> = s
            .frames
            .iter()
            .map(|f| (file_name(&f.rgb), &f.rgb))
            .collect();
        by_name.sort();
        let mut v = Vec::with_capacity(names.len());
        for n in &names {
            let i = by_name
                .binary_search_by(|(k, _)| k.as_str().cmp(n))
                .map_err(|_| {
                    Error::format(
                        cond_dirs[c].join(RGB_LIST),
                        None,
                        format!("frame {n} of the canonical condition is not listed"),
                    )
                })?;
            v.push(by_name[i].1.clone());
        }
        paths.push(v);
    }
    let inputs: Vec<Vec<Frame>> = paths
        .iter()
        .map(|ps| {
            ps.par_iter()
                .map(|p| load_frame(p, size, in_channels))
                .collect::<Result<Vec<_>>>()
        })
        .collect::<Result<_>>()?;
    let targets = if out_channels == in_channels {
        inputs[canonical_idx].clone()
    } else {
        paths[canonical_idx]
            .par_iter()
            .map(|p| load_frame(p, size, out_channels))
            .collect::<Result<Vec<_>>>()?
    };
    Ok(Scene {
        name: file_name(dir),
        conditions,
        canonical: canonical_idx,
        frame_names: names,
        inputs,
        targets,
    })
}

/// One training or validation pair: `(scene, condition, frame)`; the target is the
/// same scene and frame in the canonical condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pair {
    /// Index of the scene.
    pub scene: usize,
    /// Index of the input condition.
    pub condition: usize,
    /// Index of the frame.
    pub frame: usize,
}

/// Every pair of `scenes`, in scene, condition, frame order.
pub fn pairs(scenes: &[Scene]) -> Vec<Pair> {
    let mut v = Vec::new();
    for (s, sc) in scenes.iter().enumerate() {
        for c in 0..sc.conditions.len() {
            for f in 0..sc.targets.len() {
                v.push(Pair {
                    scene: s,
                    condition: c,
                    frame: f,
                });
            }
        }
    }
    v
}

/// Normalises an 8-bit sample to `[-1, 1]`.
pub fn normalise(v: u8) -> f32 {
    (f32::from(v) / 255.0 - 0.5) / 0.5
}

/// Maps a network output in `[-1, 1]` back to `[0, 1]`, clamped.
pub fn denormalise(x: f32) -> f32 {
    (x * 0.5 + 0.5).clamp(0.0, 1.0)
}

/// Appends the `w x h` window at `(x0, y0)` of `f`, normalised, channel-planar (CHW).
pub fn push_chw(out: &mut Vec<f32>, f: &Frame, x0: usize, y0: usize, w: usize, h: usize) {
    for c in 0..f.channels {
        for y in y0..y0 + h {
            let row = &f.data[(y * f.width + x0) * f.channels..(y * f.width + x0 + w) * f.channels];
            out.extend(
                row.iter()
                    .skip(c)
                    .step_by(f.channels)
                    .map(|&v| normalise(v)),
            );
        }
    }
}

/// A batch: flat normalised `N x C x H x W` inputs and targets.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Inputs.
    pub x: Vec<f32>,
    /// Targets.
    pub y: Vec<f32>,
    /// Pairs in the batch (`N`).
    pub n: usize,
}

/// A batch of pairs at `(w, h)`. With `rng`, each pair is cut by a random `(w, h)` crop
/// shared by input and target; without, frames must already be `(w, h)`.
pub fn batch(
    scenes: &[Scene],
    pairs: &[Pair],
    (w, h): (usize, usize),
    mut rng: Option<&mut Rng>,
) -> Batch {
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for p in pairs {
        let sc = &scenes[p.scene];
        let inp = &sc.inputs[p.condition][p.frame];
        let tgt = &sc.targets[p.frame];
        let (x0, y0) = match rng.as_deref_mut() {
            Some(r) => (r.below(inp.width - w + 1), r.below(inp.height - h + 1)),
            None => (0, 0),
        };
        push_chw(&mut x, inp, x0, y0, w, h);
        push_chw(&mut y, tgt, x0, y0, w, h);
    }
    Batch {
        x,
        y,
        n: pairs.len(),
    }
}
