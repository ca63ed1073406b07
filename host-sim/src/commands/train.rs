//! `host-sim train` (feature `train`): trains the CAT U-Net with burn ([`crate::train`]).

use crate::train::{train, NetPreset, TrainOptions};
use crate::Result;
use std::path::PathBuf;

/// `host-sim train`: learn a CAT from synthetic scenes.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Folder of scenes (`SCENE/CONDITION/` TUM-layout sequences, as `host-sim synth` and
    /// `host-sim relight` write).
    #[arg(long)]
    pub data: PathBuf,
    /// Network configuration.
    #[arg(long, value_enum, default_value_t = NetPreset::Micro)]
    pub config: NetPreset,
    /// Model folder to write (`net.json`, `model.bpk`, `loss.csv`, ...).
    #[arg(long)]
    pub out: PathBuf,
    /// Held-out validation scene (folder name); default: the last scene.
    #[arg(long)]
    pub val_scene: Option<String>,
    /// Canonical condition (the target appearance).
    #[arg(long, default_value = "static")]
    pub canonical: String,
    /// Epochs (in total, counting resumed ones).
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Pairs per batch.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Seed of the initialisation, shuffles, crops and dropout.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Training frames are loaded at this multiple of the network size, then randomly
    /// cropped to it (the paper: 1.25).
    #[arg(long, default_value_t = 1.25)]
    pub aug_scale: f64,
    /// Use every n-th frame of the training scenes.
    #[arg(long, default_value_t = 1)]
    pub frame_stride: usize,
    /// Use every n-th frame of the validation scene.
    #[arg(long, default_value_t = 2)]
    pub val_stride: usize,
    /// Continue from the last checkpoint in `--out`.
    #[arg(long)]
    pub resume: bool,
    /// Compute device: `cpu`, or `cuda` / `cuda:N` (build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `host-sim train`.
///
/// # Errors
/// Bad options, unreadable data, or a failed write.
pub fn run(a: &TrainArgs) -> Result<()> {
    let opts = TrainOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        net: a.config.config(),
        dropout_levels: a.config.dropout_levels(),
        canonical: a.canonical.clone(),
        val_scene: a.val_scene.clone(),
        epochs: a.epochs,
        batch: a.batch,
        lr: a.lr,
        seed: a.seed,
        aug_scale: a.aug_scale,
        frame_stride: a.frame_stride,
        val_stride: a.val_stride,
        resume: a.resume,
        quiet: a.quiet,
        device: crate::train::device(&a.device)?,
    };
    let report = train(&opts)?;
    println!("{}", report.summary());
    Ok(())
}
