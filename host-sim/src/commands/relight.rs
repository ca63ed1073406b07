//! `host-sim relight`: a calibrated RGB-D teach run relit from its own depth
//! ([`crate::data::relight`]) into the scenes `host-sim train` reads, with PNG panels of
//! example frames ([`crate::report::relight`]) in `OUT/panels/`.

use crate::convert::parse_size;
use crate::data::camera::Camera;
use crate::data::relight::{self, Condition, RelightConfig, RelightSummary, DEFAULT_CONDITIONS};
use crate::data::DatasetSpec;
use crate::{Error, Result};
use std::path::PathBuf;

/// The conditions of `--conditions`, in the order given.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionList(pub Vec<Condition>);

fn condition_list(text: &str) -> Result<ConditionList> {
    Condition::parse_list(text).map(ConditionList)
}

fn camera(text: &str) -> Result<Camera> {
    Camera::parse_option(text)
}

/// Options of `host-sim relight`.
#[derive(clap::Args, Debug, Clone)]
pub struct RelightArgs {
    /// The teach run: a TUM-layout RGB-D sequence with ground truth (`DIR` or `tum:DIR`).
    #[arg(long)]
    pub dataset: String,
    /// Intrinsics when the sequence has no camera.txt: tum-fr1, tum-fr2, tum-fr3,
    /// ethl-syn, ethl-real, fx,fy,cx,cy or fx,fy,cx,cy,k1,k2,p1,p2,k3.
    #[arg(long, value_parser = camera)]
    pub camera: Option<Camera>,
    /// Output root (see `data::relight::write` for the rule on existing folders).
    #[arg(long)]
    pub out: PathBuf,
    /// Scene name (folder `SCENE-sSEED`); default: the dataset folder's name.
    #[arg(long)]
    pub scene: Option<String>,
    /// Comma-separated conditions, `static` among them: a lighting (static, local, global,
    /// local_global, flashlight), then optionally modifiers (gain, white_balance, noise,
    /// response, gamma) and light or dark, joined by `-` (e.g. local-noise, gamma).
    #[arg(long, default_value = DEFAULT_CONDITIONS, value_parser = condition_list)]
    pub conditions: ConditionList,
    /// Seed of the lights, curves and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of seeds (`--seed`, `--seed` + 1, ...), one scene each.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Output size WxH (undistort, resize to cover, centre-crop); default: as stored.
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(usize, usize)>,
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

impl RelightArgs {
    /// The configuration the options describe.
    ///
    /// # Errors
    /// [`Error::Usage`] for a `--dataset` that is not a TUM-layout sequence.
    pub fn config(&self) -> Result<RelightConfig> {
        let dataset = match DatasetSpec::parse(&self.dataset)? {
            DatasetSpec::Tum(d) => d,
            _ => {
                return Err(Error::Usage(format!(
                    "--dataset {}: relight reads TUM-layout sequences (DIR or tum:DIR)",
                    self.dataset
                )))
            }
        };
        Ok(RelightConfig {
            dataset,
            camera: self.camera,
            out: self.out.clone(),
            scene: self.scene.clone(),
            conditions: self.conditions.0.clone(),
            seed: self.seed,
            seeds: self.seeds,
            size: self.size,
            first_frame: self.first_frame,
            frames: self.frames,
            frame_stride: self.frame_stride,
            examples: self.panels,
            force: self.force,
            quiet: self.quiet,
        })
    }
}

/// Relights the sequence of `args` and writes the example panels to `OUT/panels/`.
///
/// # Errors
/// As [`relight::relight`]; a panel that cannot be written.
pub fn relight(args: &RelightArgs) -> Result<RelightSummary> {
    let cfg = args.config()?;
    let summary = relight::relight(&cfg)?;
    if !summary.examples.is_empty() {
        let dir = cfg.out.join("panels");
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        for e in &summary.examples {
            crate::report::relight::panel(&e.frame, &e.relit, &summary.conditions)
                .save(&dir.join(format!("{}.png", e.name)))?;
        }
    }
    Ok(summary)
}

/// Runs `host-sim relight` and prints what it wrote.
///
/// # Errors
/// As [`relight()`].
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
