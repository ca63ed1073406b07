//! `host-sim synth`: renders synthetic illumination-change RGB-D sequences
//! ([`crate::data::synth`]) in the TUM, Virtual KITTI 2.0 or KITTI layout.

use crate::convert::parse_size;
use crate::data::synth::{
    layout, synthesize_layout, Condition, Layout, SynthConfig, DEFAULT_CONDITIONS,
};
use crate::runs::output::{ForceArg, Output};
use crate::Result;
use std::path::PathBuf;

/// The conditions of `--conditions`, in the order given.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionList(pub Vec<Condition>);

fn condition_list(text: &str) -> Result<ConditionList> {
    Condition::parse_list(text).map(ConditionList)
}

/// Options of `host-sim synth`.
#[derive(clap::Args, Debug, Clone)]
pub struct SynthArgs {
    /// Output root: one folder per scene and condition is written below it.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of scenes.
    #[arg(long, default_value_t = 6)]
    pub scenes: usize,
    /// Index of the first scene (renders scenes K..K+N; scene k always has the same content).
    #[arg(long, default_value_t = 0)]
    pub first_scene: usize,
    /// Frames per scene (30 per second).
    #[arg(long, default_value_t = 600)]
    pub frames: usize,
    /// Image size, WxH.
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Base seed; scene k uses a seed mixed from it and k.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Comma-separated conditions: static, local, global, local_global, flashlight, light,
    /// dark, or LIGHTING-light / LIGHTING-dark (e.g. global-dark).
    #[arg(long, default_value = DEFAULT_CONDITIONS, value_parser = condition_list)]
    pub conditions: ConditionList,
    /// Add Kinect-like depth noise (see the module documentation).
    #[arg(long)]
    pub depth_noise: bool,
    /// Folder layout: tum (also an ETHL root), vkitti (Virtual KITTI 2.0) or kitti (KITTI
    /// odometry stereo, first condition only); see `data::synth::layout`.
    #[arg(long, value_enum, default_value_t = Layout::Tum)]
    pub layout: Layout,
    /// Writing into a folder of others' files (a real dataset root among them).
    #[command(flatten)]
    pub force: ForceArg,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl SynthArgs {
    /// The configuration the options describe.
    pub fn config(&self) -> SynthConfig {
        SynthConfig {
            out: self.out.clone(),
            scenes: self.scenes,
            first_scene: self.first_scene,
            frames: self.frames,
            width: self.size.0,
            height: self.size.1,
            seed: self.seed,
            conditions: self.conditions.0.clone(),
            depth_noise: self.depth_noise,
            quiet: self.quiet,
        }
    }
}

/// Runs `host-sim synth`.
///
/// # Errors
/// As [`synthesize_layout`]; an output folder of others' files without `--force`
/// ([`crate::runs::output`]).
pub fn run(args: &SynthArgs) -> Result<()> {
    let cfg = args.config();
    // Bad options are refused before the output folder is claimed (nothing written).
    cfg.validate()?;
    Output::new("synth", args.force.force).claim_dir(&cfg.out)?;
    let s = synthesize_layout(&cfg, args.layout)?;
    println!(
        "synth: {} folders ({} scenes x {} conditions, {}x{}) under {}",
        s.folders.len(),
        cfg.scenes,
        layout::rendered(args.layout, &cfg.conditions).len(),
        cfg.width,
        cfg.height,
        cfg.out.display()
    );
    println!(
        "synth: {} frames, {} condition-frames in {:.2} s: {:.1} frames/s, {:.1} condition-frames/s",
        s.frames, s.condition_frames, s.seconds, s.frames_per_second, s.condition_frames_per_second
    );
    Ok(())
}
