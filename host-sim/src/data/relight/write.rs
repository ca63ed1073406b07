//! Relighting a whole sequence to disk (what `host-sim relight` runs): reads a TUM-layout
//! RGB-D sequence, relights its frames with the model of [`super`] and writes the scenes
//! `host-sim train` reads.
//!
//! # Output
//! ```text
//! OUT/.host-sim-relight            # marks the folder as this command's
//! OUT/SCENE-sSEED/CONDITION/       # one TUM-layout sequence per condition: rgb.txt,
//!                                  # depth.txt, groundtruth.txt, camera.txt, rgb/, depth/
//! OUT/SCENE-sSEED/relight.json     # what was done: the rig, the parameters, the frames
//! OUT/panels/SCENE-sSEED-FRAME.png # example panels
//! ```
//! `SCENE` is [`RelightConfig::scene`] (default: the dataset folder's name); each of the
//! `seeds` seeds `S, S + 1, ...` gives one scene. Frames keep their file names and timestamps in every
//! condition; the depth and the `static` images are written once and hard-linked
//! (copied where links fail). Without a size the frames keep their size and camera
//! (distortion included); with one they are undistorted, resized to cover and
//! centre-cropped as the paper's preprocessing ([`crate::data::preprocess`]) and
//! `camera.txt` holds the new intrinsics. Frames without a ground-truth pose are left
//! out (and listed in `relight.json`): the lights are placed in the scene's frame.
//!
//! # Where it writes
//! The output must not be, contain or lie inside the dataset folder. A folder that exists
//! and holds anything must hold the marker (an earlier run of this command), else the
//! run is refused unless forced ([`super::output`]). Nothing is ever deleted but
//! files this command is about to write again.

use super::output::{absolute, claim_output};
use super::{BoundsBuilder, Condition, Frame, Params, Rays, Relit, Rig};
use crate::data::camera::{Camera, CALIBRATION_FILE};
use crate::data::image::{write_depth, write_rgb, DepthImage, RgbImage};
use crate::data::preprocess::{Plan, Preprocess};
use crate::data::synth::{link_or_copy, remove_if_present};
use crate::data::trajectory::{write_tum, Stamped};
use crate::data::tum::{Sequence, SequenceOptions, DEPTH_LIST, GROUNDTRUTH_FILE, RGB_LIST};
use crate::data::SequenceReader;
use crate::progress::Progress;
use crate::{Error, Pose, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Frames the scene is measured on (spread over the sequence).
const BOUNDS_FRAMES: usize = 8;

/// What to relight and where (the options of `host-sim relight`).
#[derive(Clone, Debug, PartialEq)]
pub struct RelightConfig {
    /// The teach run: a TUM-layout RGB-D sequence with ground truth.
    pub dataset: PathBuf,
    /// Intrinsics that win over the sequence's `camera.txt`.
    pub camera: Option<Camera>,
    /// Output root (see the module documentation for the rule on existing folders).
    pub out: PathBuf,
    /// Scene name (folder `SCENE-sSEED`); `None`: the dataset folder's name.
    pub scene: Option<String>,
    /// The conditions, in order (one of them the identity `static`, else the first is
    /// taken as the canonical one).
    pub conditions: Vec<Condition>,
    /// Seed of the lights, curves and noise of the first scene.
    pub seed: u64,
    /// Number of seeds (`seed`, `seed + 1`, ...), one scene each.
    pub seeds: u64,
    /// Output size (undistort, resize to cover, centre-crop); `None`: as stored.
    pub size: Option<(usize, usize)>,
    /// First frame (index into the associated frames).
    pub first_frame: usize,
    /// Number of frames (`None`: all from the first).
    pub frames: Option<usize>,
    /// Keep every n-th frame.
    pub frame_stride: usize,
    /// Frames per scene whose relit images the summary keeps (for example panels), spread
    /// over the selection.
    pub examples: usize,
    /// Write into a non-empty folder that this command did not write.
    pub force: bool,
    /// No progress bar.
    pub quiet: bool,
}

/// One frame of one scene as it was relit (the summary's examples).
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    /// File name (without extension) of the panel: `SCENE-sSEED-FRAME`.
    pub name: String,
    /// The frame prepared for relighting.
    pub frame: Frame,
    /// Its relit images.
    pub relit: Relit,
}

/// What a run wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct RelightSummary {
    /// The scene folders.
    pub scenes: Vec<PathBuf>,
    /// Frames relit (per seed).
    pub frames: usize,
    /// Frames left out for want of a ground-truth pose.
    pub skipped: usize,
    /// Images written (frames x conditions x seeds).
    pub images: usize,
    /// The conditions, in the order of the relit images.
    pub conditions: Vec<Condition>,
    /// The examples asked for, by scene then frame.
    pub examples: Vec<Example>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// `relight.json`: how a scene was made.
#[derive(serde::Serialize)]
struct Record<'a> {
    dataset: String,
    seed: u64,
    conditions: Vec<String>,
    size: (usize, usize),
    frames: usize,
    skipped_without_pose: &'a [f64],
    params: &'a Params,
    rig: &'a Rig,
}

/// The scene's name given, or the dataset folder's name; one plain folder name.
fn scene_name(given: Option<&str>, dataset: &Path) -> Result<String> {
    let name = match given {
        Some(s) => s.to_string(),
        None => absolute(dataset)?
            .file_name()
            .map_or_else(|| "scene".into(), |n| n.to_string_lossy().into_owned()),
    };
    if name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']) {
        return Err(Error::Usage(format!(
            "--scene {name:?}: expected a plain folder name"
        )));
    }
    Ok(name)
}

/// `(width, height)` from a PNG's header.
fn png_size(path: &Path) -> Result<(usize, usize)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| Error::format(path, None, format!("not a readable PNG: {e}")))?;
    let info = reader.info();
    Ok((info.width as usize, info.height as usize))
}

/// The sequence, checked for what relighting needs before anything is written.
fn open(dir: &Path, camera: Option<Camera>) -> Result<Sequence> {
    for (file, why) in [
        (
            DEPTH_LIST,
            "relighting needs a depth image for every frame (depth.txt listing depth/*.png)",
        ),
        (
            GROUNDTRUTH_FILE,
            "relighting needs the camera poses, so that its lights stay in place in the scene",
        ),
    ] {
        let p = dir.join(file);
        if !p.is_file() {
            return Err(Error::format(&p, None, format!("no such file: {why}")));
        }
    }
    Sequence::open(
        dir,
        &SequenceOptions {
            camera,
            ..SequenceOptions::default()
        },
    )
}

/// An error unless the image `path` of `size` has the sequence's size.
fn check_size(seq: &Sequence, path: &Path, size: (usize, usize)) -> Result<()> {
    if size == seq.size {
        return Ok(());
    }
    Err(Error::format(
        path,
        None,
        format!(
            "image is {}x{}, but the sequence's frames are {}x{} (as {}): frames of mixed sizes",
            size.0,
            size.1,
            seq.size.0,
            seq.size.1,
            seq.frames[0].rgb.display()
        ),
    ))
}

/// Loads frame `i` with `plan`: its colour image and depth in metres.
fn load(seq: &Sequence, i: usize, plan: &Plan) -> Result<(RgbImage, Vec<f32>)> {
    let f = seq.load_with(i, plan)?;
    Ok((f.rgb, f.depth))
}

fn depth_png(depth: &[f32], w: usize, h: usize, scale: f64) -> DepthImage {
    DepthImage {
        width: w,
        height: h,
        data: depth
            .iter()
            .map(|&z| {
                let v = (f64::from(z) * scale).round();
                if z > 0.0 && v <= f64::from(u16::MAX) {
                    v as u16
                } else {
                    0
                }
            })
            .collect(),
    }
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Relights the sequence of `cfg` and writes its scenes.
///
/// # Errors
/// Bad options; a sequence without depth, ground truth, calibration, or with frames of
/// other sizes than the first (naming the file), or a frame without any depth
/// measurement; an output folder the rule refuses; I/O errors naming the file.
pub fn relight(cfg: &RelightConfig) -> Result<RelightSummary> {
    let args = cfg;
    let start = Instant::now();
    let dir = &cfg.dataset;
    let conditions = &cfg.conditions;
    if conditions.is_empty() {
        return Err(Error::Usage("relight: no condition given".into()));
    }
    let scene = scene_name(cfg.scene.as_deref(), dir)?;
    if args.frame_stride == 0 || args.seeds == 0 {
        return Err(Error::Usage(
            "--frame-stride and --seeds must be at least 1".into(),
        ));
    }
    let seq = open(dir, cfg.camera)?;
    // Without a size the frames stay as stored, distortion included: the plan of the
    // same camera without its distortion model changes nothing.
    let (plan, out_camera) = match cfg.size {
        Some(s) => {
            let prep = Preprocess { size: Some(s) };
            (seq.plan(&prep)?, seq.working_camera(&prep)?)
        }
        None => {
            let plain = Camera {
                distortion: None,
                ..seq.camera
            };
            let plan = Preprocess::default().plan(&plain, seq.size.0, seq.size.1)?;
            (plan, seq.camera)
        }
    };
    let (w, h) = out_camera
        .size
        .map_or(seq.size, |(w, h)| (w as usize, h as usize));

    // Frames: the selection, those with a pose, every size checked before writing.
    let end = args.frames.map_or(seq.frames.len(), |n| {
        args.first_frame.saturating_add(n).min(seq.frames.len())
    });
    let picked: Vec<usize> = (args.first_frame..end).step_by(args.frame_stride).collect();
    if picked.is_empty() {
        return Err(Error::Usage(format!(
            "no frame selected: --first-frame {} with --frames {} of the {} frames of {}",
            args.first_frame,
            args.frames.map_or("all".into(), |n| n.to_string()),
            seq.frames.len(),
            dir.display()
        )));
    }
    let (posed, unposed): (Vec<usize>, Vec<usize>) =
        picked.iter().partition(|&&i| seq.frames[i].gt.is_some());
    let skipped: Vec<f64> = unposed.iter().map(|&i| seq.frames[i].t).collect();
    if posed.is_empty() {
        return Err(Error::format(
            seq.root.join(GROUNDTRUTH_FILE),
            None,
            format!(
                "none of the {} selected frames (of {}) has a ground-truth pose",
                picked.len(),
                seq.frames.len()
            ),
        ));
    }
    for &i in &posed {
        let e = &seq.frames[i];
        for p in [&e.rgb, &e.depth] {
            check_size(&seq, p, png_size(p)?)?;
        }
    }
    claim_output(&args.out, dir, args.force)?;

    let rays = Rays::new(&out_camera, w, h);
    let params = Params::for_width(w);
    let prepare = |i: usize| -> Result<(Frame, Vec<f32>)> {
        let (rgb, depth) = load(&seq, i, &plan)?;
        let frame = Frame::new(&rays, rgb, &depth, &params).ok_or_else(|| {
            Error::format(
                &seq.frames[i].depth,
                None,
                "no pixel has a depth measurement",
            )
        })?;
        Ok((frame, depth))
    };

    // The scene, measured on frames spread over the whole sequence (so that a part of
    // it relit alone gets the same lights).
    let all_posed: Vec<usize> = (0..seq.frames.len())
        .filter(|&i| seq.frames[i].gt.is_some())
        .collect();
    let mut bounds = BoundsBuilder::default();
    let n_b = BOUNDS_FRAMES.min(all_posed.len());
    for k in 0..n_b {
        let i = all_posed[k * (all_posed.len() - 1) / (n_b - 1).max(1)];
        let (f, _) = prepare(i)?;
        bounds.add(&rays, &f.geometry, &f.linear, &pose(&seq, i));
    }
    let bounds = bounds.finish().ok_or_else(|| {
        Error::format(
            seq.root.join(DEPTH_LIST),
            None,
            "no depth measurement in any frame",
        )
    })?;
    let rigs: Vec<Rig> = (0..args.seeds)
        .map(|k| Rig::generate(args.seed.wrapping_add(k), bounds))
        .collect();

    // Folders and text files.
    let names: Vec<String> = conditions.iter().map(Condition::name).collect();
    let scene_dirs: Vec<PathBuf> = rigs
        .iter()
        .map(|r| args.out.join(format!("{scene}-s{}", r.seed)))
        .collect();
    let gt: Vec<Stamped> = posed
        .iter()
        .map(|&i| Stamped {
            t: seq.frames[i].t,
            pose: pose(&seq, i),
        })
        .collect();
    let mut cam_file = out_camera;
    cam_file.size = Some((w as u32, h as u32));
    for (sd, rig) in scene_dirs.iter().zip(&rigs) {
        for name in &names {
            let d = sd.join(name);
            for sub in ["rgb", "depth"] {
                std::fs::create_dir_all(d.join(sub)).map_err(|e| Error::io(d.join(sub), e))?;
            }
            cam_file.write(&d.join(CALIBRATION_FILE))?;
            write_tum(&d.join(GROUNDTRUTH_FILE), &gt)?;
            for (file, kind, what, stamp) in [
                (RGB_LIST, "rgb", "color images", true),
                (DEPTH_LIST, "depth", "depth maps", false),
            ] {
                let mut s = format!(
                    "# {what}\n# file: host-sim relight of {} (seed {}, condition {name})\n# timestamp filename\n",
                    dir.display(),
                    rig.seed
                );
                for &i in &posed {
                    let e = &seq.frames[i];
                    let (t, p) = if stamp {
                        (e.t, &e.rgb)
                    } else {
                        (e.t_depth, &e.depth)
                    };
                    s += &format!("{t:.6} {kind}/{}.png\n", stem(p));
                }
                let path = d.join(file);
                std::fs::write(&path, s).map_err(|e| Error::io(&path, e))?;
            }
        }
        let record = Record {
            dataset: dir.display().to_string(),
            seed: rig.seed,
            conditions: names.clone(),
            size: (w, h),
            frames: posed.len(),
            skipped_without_pose: &skipped,
            params: &params,
            rig,
        };
        let path = sd.join("relight.json");
        let text = serde_json::to_string_pretty(&record)
            .map_err(|e| Error::Invalid(format!("relight.json: {e}")))?;
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
    }
    let example_at: Vec<usize> = match args.examples.min(posed.len()) {
        0 => Vec::new(),
        1 => vec![0],
        n => (0..n).map(|k| k * (posed.len() - 1) / (n - 1)).collect(),
    };
    let examples = std::sync::Mutex::new(Vec::new());

    // The frames.
    let t0 = seq.frames[0].t;
    let canon = conditions
        .iter()
        .position(Condition::is_identity)
        .unwrap_or(0);
    let progress = Progress::new("relight", posed.len() as u64, args.quiet);
    posed
        .par_iter()
        .enumerate()
        .try_for_each(|(k, &i)| -> Result<()> {
            let e = &seq.frames[i];
            let (frame, depth) = prepare(i)?;
            let (rgb_name, depth_name) = (
                format!("{}.png", stem(&e.rgb)),
                format!("{}.png", stem(&e.depth)),
            );
            let depth_file = scene_dirs[0]
                .join(&names[canon])
                .join("depth")
                .join(&depth_name);
            // Removed first: an earlier run may have linked them into other scenes.
            remove_if_present(&depth_file)?;
            write_depth(
                &depth_file,
                &depth_png(&depth, w, h, out_camera.depth_scale),
            )?;
            let canon_file = scene_dirs[0]
                .join(&names[canon])
                .join("rgb")
                .join(&rgb_name);
            remove_if_present(&canon_file)?;
            write_rgb(&canon_file, &frame.rgb)?;
            for (sd, rig) in scene_dirs.iter().zip(&rigs) {
                let lights = rig.at(e.t - t0, &pose(&seq, i));
                let relit = frame.relight(&rays, rig, &lights, i as u64, conditions, &params);
                for (c, (name, img)) in names.iter().zip(&relit.images).enumerate() {
                    let d = sd.join(name);
                    if c == canon {
                        if sd != &scene_dirs[0] {
                            link_or_copy(&canon_file, &d.join("rgb").join(&rgb_name))?;
                        }
                    } else {
                        let file = d.join("rgb").join(&rgb_name);
                        remove_if_present(&file)?;
                        write_rgb(&file, img)?;
                    }
                    if !(c == canon && sd == &scene_dirs[0]) {
                        link_or_copy(&depth_file, &d.join("depth").join(&depth_name))?;
                    }
                }
                if example_at.contains(&k) {
                    let name = format!(
                        "{}-{}",
                        sd.file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                        stem(&e.rgb)
                    );
                    let example = Example {
                        name,
                        frame: frame.clone(),
                        relit,
                    };
                    let mut v = examples.lock().unwrap_or_else(|p| p.into_inner());
                    v.push((rig.seed, k, example));
                }
            }
            progress.inc(1);
            Ok(())
        })?;
    progress.finish();
    let mut examples = examples.into_inner().unwrap_or_else(|p| p.into_inner());
    examples.sort_by_key(|(seed, k, _)| (*seed, *k));
    Ok(RelightSummary {
        scenes: scene_dirs,
        frames: posed.len(),
        skipped: skipped.len(),
        images: posed.len() * conditions.len() * rigs.len(),
        conditions: conditions.clone(),
        examples: examples.into_iter().map(|(_, _, e)| e).collect(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The ground-truth pose of frame `i` (which the caller checked).
fn pose(seq: &Sequence, i: usize) -> Pose {
    seq.frames[i].gt.unwrap_or_else(Pose::identity)
}
