//! `host-sim relight`: reads a TUM-layout RGB-D sequence, relights its frames with the
//! model of [`super`] and writes the scenes `host-sim train` reads.
//!
//! # Output
//! ```text
//! OUT/.host-sim-relight            # marks the folder as this command's
//! OUT/SCENE-sSEED/CONDITION/       # one TUM-layout sequence per condition: rgb.txt,
//!                                  # depth.txt, groundtruth.txt, camera.txt, rgb/, depth/
//! OUT/SCENE-sSEED/relight.json     # what was done: the rig, the parameters, the frames
//! OUT/panels/SCENE-sSEED-FRAME.png # example panels
//! ```
//! `SCENE` is `--scene` (default: the dataset folder's name); each of `--seeds N` seeds
//! `S, S + 1, ...` gives one scene. Frames keep their file names and timestamps in every
//! condition; the depth and the `static` images are written once and hard-linked
//! (copied where links fail). Without `--size` the frames keep their size and camera
//! (distortion included); with it they are undistorted, resized to cover and
//! centre-cropped as the paper's preprocessing ([`crate::data::preprocess`]) and
//! `camera.txt` holds the new intrinsics. Frames without a ground-truth pose are left
//! out (and listed in `relight.json`): the lights are placed in the scene's frame.
//!
//! # Where it writes
//! `--out` must not be, contain or lie inside the dataset folder. A folder that exists
//! and holds anything must hold the marker (an earlier run of this command), else the
//! run is refused unless `--force` ([`super::output`]). Nothing is ever deleted but
//! files this command is about to write again.

use super::output::{absolute, claim_output};
use super::{BoundsBuilder, Condition, Frame, Params, Rays, Rig, DEFAULT_CONDITIONS};
use crate::data::camera::{Camera, CALIBRATION_FILE};
use crate::data::image::{read_depth, read_rgb, write_depth, write_rgb, DepthImage, RgbImage};
use crate::data::preprocess::{Plan, Preprocess};
use crate::data::spec::DatasetSpec;
use crate::data::trajectory::{write_tum, Stamped};
use crate::data::tum::{Sequence, SequenceOptions, DEPTH_LIST, GROUNDTRUTH_FILE, RGB_LIST};
use crate::progress::Progress;
use crate::synth::{link_or_copy, remove_if_present};
use crate::{Error, Pose, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Frames the scene is measured on (spread over the sequence).
const BOUNDS_FRAMES: usize = 8;

/// Options of `host-sim relight`.
#[derive(clap::Args, Debug, Clone)]
pub struct RelightArgs {
    /// The teach run: a TUM-layout RGB-D sequence with ground truth (`DIR` or `tum:DIR`).
    #[arg(long)]
    pub dataset: String,
    /// Intrinsics when the sequence has no camera.txt: tum-fr1, tum-fr2, tum-fr3,
    /// ethl-syn, ethl-real, fx,fy,cx,cy or fx,fy,cx,cy,k1,k2,p1,p2,k3.
    #[arg(long)]
    pub camera: Option<String>,
    /// Output root (see the module documentation for the rule on existing folders).
    #[arg(long)]
    pub out: PathBuf,
    /// Scene name (folder `SCENE-sSEED`); default: the dataset folder's name.
    #[arg(long)]
    pub scene: Option<String>,
    /// Comma-separated conditions, `static` among them: a lighting (static, local, global,
    /// local_global, flashlight), then optionally modifiers (gain, white_balance, noise,
    /// response, gamma) and light or dark, joined by `-` (e.g. local-noise, gamma).
    #[arg(long, default_value = DEFAULT_CONDITIONS)]
    pub conditions: String,
    /// Seed of the lights, curves and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of seeds (`--seed`, `--seed` + 1, ...), one scene each.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Output size WxH (undistort, resize to cover, centre-crop); default: as stored.
    #[arg(long)]
    pub size: Option<String>,
    /// First frame (index into the associated frames).
    #[arg(long, default_value_t = 0)]
    pub first_frame: usize,
    /// Number of frames (default: all from the first).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Keep every n-th frame.
    #[arg(long, default_value_t = 1)]
    pub frame_stride: usize,
    /// Example panels per scene.
    #[arg(long, default_value_t = 2)]
    pub panels: usize,
    /// Write into a non-empty folder that this command did not write.
    #[arg(long)]
    pub force: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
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

/// `--scene`, or the dataset folder's name; one plain folder name.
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

/// Loads frame `i`: as stored (`plan` `None`) or preprocessed. Depth in metres.
fn load(seq: &Sequence, i: usize, plan: Option<&Plan>) -> Result<(RgbImage, Vec<f32>)> {
    if let Some(plan) = plan {
        let f = seq.load_with(i, plan)?;
        return Ok((f.rgb, f.depth));
    }
    let e = &seq.frames[i];
    let rgb = read_rgb(&e.rgb)?;
    check_size(seq, &e.rgb, (rgb.width, rgb.height))?;
    let depth = read_depth(&e.depth)?;
    check_size(seq, &e.depth, (depth.width, depth.height))?;
    let scale = seq.camera.depth_scale;
    let metres = depth.data.iter().map(|&v| (f64::from(v) / scale) as f32);
    Ok((rgb, metres.collect()))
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

/// Runs the relighting of `args`.
///
/// # Errors
/// Bad options; a sequence without depth, ground truth, calibration, or with frames of
/// other sizes than the first (naming the file), or a frame without any depth
/// measurement; an output folder the rule refuses; I/O errors naming the file.
pub fn relight(args: &RelightArgs) -> Result<RelightSummary> {
    let start = Instant::now();
    let dir = match DatasetSpec::parse(&args.dataset)? {
        DatasetSpec::Tum(d) => d,
        _ => {
            return Err(Error::Usage(format!(
                "--dataset {}: relight reads TUM-layout sequences (DIR or tum:DIR)",
                args.dataset
            )))
        }
    };
    let conditions = Condition::parse_list(&args.conditions)?;
    let scene = scene_name(args.scene.as_deref(), &dir)?;
    let size = args
        .size
        .as_deref()
        .map(crate::convert::parse_size)
        .transpose()?;
    if args.frame_stride == 0 || args.seeds == 0 {
        return Err(Error::Usage(
            "--frame-stride and --seeds must be at least 1".into(),
        ));
    }
    let camera = args
        .camera
        .as_deref()
        .map(Camera::parse_option)
        .transpose()?;
    let seq = open(&dir, camera)?;
    let (plan, out_camera) = match size {
        Some(s) => {
            let prep = Preprocess { size: Some(s) };
            (Some(seq.plan(&prep)?), seq.working_camera(&prep)?)
        }
        None => (None, seq.camera),
    };
    let (w, h) = out_camera
        .size
        .map_or(seq.size, |(w, h)| (w as usize, h as usize));

    // Frames: the selection, those with a pose, every size checked before writing.
    let end = args.frames.map_or(seq.len(), |n| {
        args.first_frame.saturating_add(n).min(seq.len())
    });
    let picked: Vec<usize> = (args.first_frame..end).step_by(args.frame_stride).collect();
    if picked.is_empty() {
        return Err(Error::Usage(format!(
            "no frame selected: --first-frame {} with --frames {} of the {} frames of {}",
            args.first_frame,
            args.frames.map_or("all".into(), |n| n.to_string()),
            seq.len(),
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
                seq.len()
            ),
        ));
    }
    for &i in &posed {
        let e = &seq.frames[i];
        for p in [&e.rgb, &e.depth] {
            check_size(&seq, p, png_size(p)?)?;
        }
    }
    claim_output(&args.out, &dir, args.force)?;

    let rays = Rays::new(&out_camera, w, h);
    let params = Params::for_width(w);
    let prepare = |i: usize| -> Result<(Frame, Vec<f32>)> {
        let (rgb, depth) = load(&seq, i, plan.as_ref())?;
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
    let all_posed: Vec<usize> = (0..seq.len())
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
    let panels_dir = args.out.join("panels");
    let panel_at: Vec<usize> = match args.panels.min(posed.len()) {
        0 => Vec::new(),
        1 => vec![0],
        n => (0..n).map(|k| k * (posed.len() - 1) / (n - 1)).collect(),
    };
    if !panel_at.is_empty() {
        std::fs::create_dir_all(&panels_dir).map_err(|e| Error::io(&panels_dir, e))?;
    }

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
                let relit = frame.relight(&rays, rig, &lights, i as u64, &conditions, &params);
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
                if panel_at.contains(&k) {
                    let name = format!(
                        "{}-{}.png",
                        sd.file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                        stem(&e.rgb)
                    );
                    super::panel::panel(&frame, &relit, &conditions)
                        .save(&panels_dir.join(name))?;
                }
            }
            progress.inc(1);
            Ok(())
        })?;
    progress.finish();
    Ok(RelightSummary {
        scenes: scene_dirs,
        frames: posed.len(),
        skipped: skipped.len(),
        images: posed.len() * conditions.len() * rigs.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The ground-truth pose of frame `i` (which the caller checked).
fn pose(seq: &Sequence, i: usize) -> Pose {
    seq.frames[i].gt.unwrap_or_else(Pose::identity)
}

/// Runs `host-sim relight` and prints what it wrote.
///
/// # Errors
/// As [`relight`].
pub fn run(args: &RelightArgs) -> Result<()> {
    let s = relight(args)?;
    for d in &s.scenes {
        println!("relight: wrote {}", d.display());
    }
    if s.skipped > 0 {
        println!(
            "relight: {} selected frames have no ground-truth pose and were left out",
            s.skipped
        );
    }
    println!(
        "relight: {} frames x {} scene(s), {} images in {:.2} s ({:.1} frames/s)",
        s.frames,
        s.scenes.len(),
        s.images,
        s.seconds,
        (s.frames * s.scenes.len()) as f64 / s.seconds.max(1e-9)
    );
    Ok(())
}
