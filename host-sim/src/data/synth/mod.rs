//! The synthetic illumination-change RGB-D renderer (`host-sim synth`).
//!
//! Renders ETHL-like sequences (Park et al. 2017) in the TUM RGB-D layout: the same camera
//! path through a procedurally generated, furnished room, rendered under several lighting
//! conditions, frame for frame at identical poses.
//!
//! ```text
//! host-sim synth --out data/synth --scenes 6 --frames 600 --size 320x240 --seed 1
//! ```
//!
//! # Output layout
//! `OUT/scene_KK/CONDITION/` for each scene `KK` and condition, each holding `rgb/*.png`
//! (8-bit RGB), `depth/*.png` (16-bit, value / 5000 = metres along the optical axis, 0 = no
//! measurement, also used beyond the 13.1 m the format can hold), `rgb.txt` and `depth.txt`
//! (`#` header lines, then `timestamp rgb/<timestamp>.png`), `groundtruth.txt`
//! (camera-to-world `timestamp tx ty tz qx qy qz qw`) and `camera.txt` (see
//! [`crate::data::camera`]). Frame `i` is at `t = i / 30` s and its files are named by `t`
//! with six decimals (`0.033333.png`). The depth images of a scene are written once and
//! hard-linked (copied where links fail) into the other condition folders.
//!
//! With `--layout vkitti` or `--layout kitti` the same renders are written in the Virtual
//! KITTI 2.0 or KITTI odometry (stereo) layout instead, see [`layout`].
//!
//! Scene `k` uses seed [`scene_seed`]`(seed, k)`; `--first-scene K` renders scenes
//! `K..K+N`, so held-out scenes can be produced separately with the same content.
//!
//! # Camera
//! Positive pinhole with the ICL-NUIM field of view: `fx = fy = 0.751875 W` (481.2 at
//! 640), `cx = (W - 1) / 2`, `cy = (H - 1) / 2`; optical frame x right, y down, z forward.
//!
//! # Scene model
//! World frame `z` up, metres. A room of 6-9 x 5-7.5 x 2.6-3.2 m (walls, floor, ceiling)
//! holds 8-14 pieces of furniture built from boxes rotated about the vertical: cabinets,
//! open shelves with boards and books, tables with legs and objects on them, stacks of
//! crates, wall boards. Every surface has a material: two colours mixed by a pattern
//! (noise blotches, stripes, checks, bricks or tiles with mortar, wooden planks with grain,
//! veined marble), times `exp(a n)` with `n` a 10-octave fractal value noise (coarsest
//! octave 0.4-1.2 m, down to about a millimetre, standard deviation ~0.5) and `a` 0.55-0.9,
//! so there is texture with gradients at every scale wherever the camera looks. Walls carry 1-3 posters: framed rectangles of discs,
//! rectangles, rings and "text" blocks. Textures are band-limited by the pixel footprint
//! (`z / fx`, stretched on slanted surfaces): noise octaves with a lattice spacing under
//! ~2 pixels fade out (gone at 1 pixel) and pattern edges are smoothed over one footprint,
//! so a surface point looks the same from nearby poses. Silhouettes and the moving lights'
//! shadow edges are anti-aliased too: pixels whose ray sees another surface (or another
//! set of moving lights) than a neighbour's are the mean of four samples (the centre and
//! three more within 0.35 px).
//!
//! # Camera path
//! A smooth, periodic sum of sinusoids in position and yaw / pitch / roll (see the `path`
//! submodule): a closed loop of about 7-13 m (25-45 s) walked at 0.27-0.33 m/s
//! (ETHL/syn1: 9 m in 880 frames), so 600 frames cover 5-7 m; the camera looks roughly
//! along `+x` (yaw within about +-45 degrees, 25-40 degrees of rotation over 600 frames,
//! under half a degree per frame), 5-25 degrees down, with millimetre / sub-degree hand
//! shake at 1-2.5 Hz. Frame `i` is the pose at `t = i / 30` s.
//! Furniture is only kept where, sampled over the whole loop on a 9 x 9 ray grid covering
//! the field of view, nothing comes closer than 0.7 m in depth and nothing within 0.5 m of
//! the camera centre.
//!
//! # Lighting
//! Lambertian surfaces; point lights fall off as `1 / (r^2 + 0.3^2)` and cast shadows, so a
//! condition change is not one affine map of the image. The moving lights trace a shadow
//! ray through the furniture per light and sample; the fixed lights, like the geometry,
//! never move, so their shadow rays are traced once per scene on a grid over every surface
//! (spacing: one pixel's footprint at 2 m, so it depends on the image width) and read back
//! bilinearly (the `lightmap` submodule), which also softens their shadow edges. Radiance is displayed with gamma 2
//! (`255 sqrt(L)`, clamped).
//! - `static` (canonical): ambient `0.2 (0.85 + 0.15 n_z)` plus 2-3 fixed soft lights
//!   0.3-0.6 m below the ceiling, unchanging.
//! - `local`: ambient at 50 %, each fixed light's intensity varying smoothly (factor
//!   0.05-1.05, periods 3-8 s), plus two strong point lights moving through the room on
//!   Lissajous curves (1.3 m up to just below the ceiling, kept 0.15 m from furniture over
//!   the first 200 s) with flickering intensity (factor 0.2-1.4).
//! - `global`: static lighting times a scene-wide factor `g(t)` that swings smoothly but fast
//!   (periods 1.5-7 s) over 0.3-1.6 in displayed intensity (`g^2` on radiance).
//! - `local_global`: `local` times `g(t)`.
//! - `flashlight`: a spot light at the camera centre along the optical axis (full inside 12
//!   degrees, smooth falloff to 12 % spill at 38 degrees, inverse-square distance) plus dim
//!   ambient (0.035). Being at the centre of projection, it casts no visible shadows.
//! - Affine maps (the paper's): `light` `I' = 1.5 I + 0.1`, `dark` `I' = 0.8 I - 0.2` on
//!   8-bit intensity in [0, 1], `round(255 clamp(a v / 255 + b, 0, 1))`; alone they apply
//!   to `static`, and `<lighting>-light` / `<lighting>-dark` apply to any lighting.
//!
//! # Depth noise (`--depth-noise`, off by default)
//! Axial Kinect noise after Nguyen, Izadi & Lovell (2012): `z' = z + sigma_z(z) N(0, 1)`
//! with `sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2` m, then the usual quantisation to
//! 1/5000 m. Samples come from a generator seeded by (scene seed, frame index) and drawn in
//! pixel order, so they are reproducible. The noise is the same for all conditions of a
//! frame (one depth file per frame). Lateral noise and missing data are not modelled.
//!
//! # Determinism and speed
//! Every random choice comes from the scene seed; elementary functions come from `libm`
//! (the same bits on every platform); each frame is rendered by one thread from read-only
//! scene data (the light maps are built once, deterministically, before first use), so the
//! output bytes do not depend on thread count or scheduling. Frames run in
//! parallel with rayon. Per pixel one camera ray gives depth, normal and albedo, then all
//! requested lightings are shaded from that shared geometry.

pub mod geometry;
pub mod hash;
pub mod layout;
pub mod lighting;
pub mod lightmap;
pub mod path;
pub mod render;
pub mod scene;
pub mod texture;

pub use layout::Layout;
pub use lighting::{Affine, Condition, Lighting};
pub use render::{render_conditions, render_conditions_shifted, render_frame, RenderedFrame};
pub use scene::{Scene, FPS};

use crate::data::camera::CALIBRATION_FILE;
use crate::data::trajectory::write_tum;
use crate::progress::Progress;
use crate::{Error, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Default `--conditions` of `host-sim synth`.
pub const DEFAULT_CONDITIONS: &str = "static,local,global,local_global,flashlight,light,dark";

/// The conditions of the demo's rendered scenes (the canonical one first).
pub const DEMO_CONDITIONS: [&str; 5] = ["static", "local", "global", "local_global", "flashlight"];

/// What [`synthesize`] renders.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Output root.
    pub out: PathBuf,
    /// Number of scenes.
    pub scenes: usize,
    /// Index of the first scene.
    pub first_scene: usize,
    /// Frames per scene.
    pub frames: usize,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Base seed.
    pub seed: u64,
    /// Conditions, one folder each.
    pub conditions: Vec<Condition>,
    /// Kinect-like depth noise.
    pub depth_noise: bool,
    /// No progress bar.
    pub quiet: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            out: PathBuf::from("data/synth"),
            scenes: 6,
            first_scene: 0,
            frames: 600,
            width: 320,
            height: 240,
            seed: 1,
            conditions: Condition::defaults(),
            depth_noise: false,
            quiet: false,
        }
    }
}

/// What [`synthesize`] wrote and how fast.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthSummary {
    /// The sequence folders, scene by scene, in condition order.
    pub folders: Vec<PathBuf>,
    /// Frames rendered (all scenes; each frame in every condition).
    pub frames: usize,
    /// Images rendered: frames times conditions.
    pub condition_frames: usize,
    /// Wall time in seconds.
    pub seconds: f64,
    /// Frames per second.
    pub frames_per_second: f64,
    /// Condition-frames per second.
    pub condition_frames_per_second: f64,
}

/// The seed of scene `k`: splitmix64 mixing of the base seed and `k`.
pub fn scene_seed(seed: u64, k: usize) -> u64 {
    crate::rng::mix(seed, k as u64)
}

/// File name of frame `i` (`<timestamp with 6 decimals>.png`).
pub fn frame_file_name(i: usize) -> String {
    format!("{:.6}.png", Scene::timestamp(i))
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))
}

/// Removes `path` if it exists (so a file hard-linked by an earlier run is not rewritten
/// through its other names; also used by `relight`).
pub(crate) fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// Hard-links `src` to `dst` (replacing `dst`), copying when linking is not possible
/// (also used by `relight`).
pub(crate) fn link_or_copy(src: &Path, dst: &Path) -> Result<()> {
    remove_if_present(dst)?;
    if std::fs::hard_link(src, dst).is_err() {
        std::fs::copy(src, dst).map_err(|e| Error::io(dst, e))?;
    }
    Ok(())
}

/// Writes the text files of one sequence folder and creates `rgb/` and `depth/`.
fn write_sequence_files(dir: &Path, scene: &Scene, frames: usize, label: &str) -> Result<()> {
    create_dir(&dir.join("rgb"))?;
    create_dir(&dir.join("depth"))?;
    scene.camera().write(&dir.join(CALIBRATION_FILE))?;
    write_tum(&dir.join("groundtruth.txt"), &scene.ground_truth(frames))?;
    for (file, kind, what) in [
        ("rgb.txt", "rgb", "color images"),
        ("depth.txt", "depth", "depth maps"),
    ] {
        let mut s = format!(
            "# {what}\n# file: '{label}' (host-sim synth, scene seed {})\n# timestamp filename\n",
            scene.seed()
        );
        for i in 0..frames {
            s += &format!("{:.6} {kind}/{}\n", Scene::timestamp(i), frame_file_name(i));
        }
        write_text(&dir.join(file), &s)?;
    }
    Ok(())
}

impl SynthConfig {
    /// Checks the options before anything is written; returns the end of the scene range.
    ///
    /// # Errors
    /// [`Error::Usage`] for no scene, frame or condition, a condition listed twice, or
    /// counts past `usize`.
    pub fn validate(&self) -> Result<usize> {
        if self.scenes == 0 || self.frames == 0 {
            return Err(Error::Usage(
                "--scenes and --frames must be at least 1".into(),
            ));
        }
        if self.conditions.is_empty() {
            return Err(Error::Usage("--conditions: no condition given".into()));
        }
        for (i, c) in self.conditions.iter().enumerate() {
            if self.conditions[..i].contains(c) {
                return Err(Error::Usage(format!(
                    "--conditions: {} is listed twice",
                    c.name()
                )));
            }
        }
        self.first_scene
            .checked_add(self.scenes)
            .filter(|_| self.scenes.checked_mul(self.frames).is_some())
            .ok_or_else(|| Error::Usage("--first-scene, --scenes or --frames too large".into()))
    }
}

/// Renders and writes every scene and condition of `cfg` in the TUM layout.
///
/// # Errors
/// [`Error::Usage`] for an empty condition list, zero scenes or frames or a bad image size;
/// I/O errors naming the file.
pub fn synthesize(cfg: &SynthConfig) -> Result<SynthSummary> {
    synthesize_layout(cfg, Layout::Tum)
}

/// Renders and writes every scene and condition of `cfg` in `layout` (see [`layout`]).
///
/// # Errors
/// As [`synthesize`].
pub fn synthesize_layout(cfg: &SynthConfig, layout: Layout) -> Result<SynthSummary> {
    let end = cfg.validate()?;
    let conditions = layout::rendered(layout, &cfg.conditions);
    let start = Instant::now();
    let total = (cfg.scenes * cfg.frames) as u64;
    let progress = Progress::new("synth", total, cfg.quiet);
    let mut folders = Vec::new();
    for k in cfg.first_scene..end {
        let scene = Scene::generate(scene_seed(cfg.seed, k), cfg.width, cfg.height)?
            .with_depth_noise(cfg.depth_noise);
        let dirs = layout::start_scene(layout, &cfg.out, k, &scene, cfg.frames, conditions)?;
        (0..cfg.frames)
            .into_par_iter()
            .try_for_each(|i| -> Result<()> {
                layout::write_frame(layout, &dirs, &scene, i, conditions)?;
                progress.inc(1);
                Ok(())
            })?;
        folders.extend(dirs);
    }
    progress.finish();
    let seconds = start.elapsed().as_secs_f64();
    let frames = cfg.scenes * cfg.frames;
    let condition_frames = frames * conditions.len();
    Ok(SynthSummary {
        folders,
        frames,
        condition_frames,
        seconds,
        frames_per_second: frames as f64 / seconds.max(1e-9),
        condition_frames_per_second: condition_frames as f64 / seconds.max(1e-9),
    })
}

/// File that marks a complete render of [`ensure_rendered`] in its scene folder, holding
/// the parameters it was rendered with.
pub const RENDER_MARKER: &str = ".demo-complete";

/// Renders scene `scene` of `seed` in every condition of [`DEMO_CONDITIONS`] under `data`
/// (as [`synthesize`] does), unless a complete render with the same parameters is already
/// there; returns the scene folder. `data` is claimed as `host-sim synth` output
/// ([`crate::runs::output`]; `force` as its `--force`). The marker of a complete render is
/// removed before rendering and written only once the render is complete, so a render
/// that fails or is cut off is never taken for a complete one.
///
/// # Errors
/// Rendering and I/O errors; a `data` folder of others' files without `force`.
pub fn ensure_rendered(
    data: &Path,
    scene: usize,
    seed: u64,
    frames: usize,
    size: (usize, usize),
    force: bool,
    quiet: bool,
) -> Result<PathBuf> {
    let scene_dir = data.join(format!("scene_{scene:02}"));
    let marker = scene_dir.join(RENDER_MARKER);
    let key = format!(
        "seed {seed} scene {scene} frames {frames} size {}x{}\n",
        size.0, size.1
    );
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(key.as_str()) {
        return Ok(scene_dir);
    }
    crate::runs::output::Output::new("synth", force).claim_dir(data)?;
    remove_if_present(&marker)?;
    let conditions = DEMO_CONDITIONS
        .iter()
        .map(|c| Condition::parse(c))
        .collect::<Result<Vec<_>>>()?;
    let summary = synthesize(&SynthConfig {
        out: data.to_path_buf(),
        scenes: 1,
        first_scene: scene,
        frames,
        width: size.0,
        height: size.1,
        seed,
        conditions,
        depth_noise: false,
        quiet,
    })?;
    println!(
        "rendered scene {scene} ({frames} frames x {} conditions) in {:.1} s",
        DEMO_CONDITIONS.len(),
        summary.seconds
    );
    crate::runs::write_atomically(&marker, key.as_bytes())?;
    Ok(scene_dir)
}
