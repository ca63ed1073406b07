//! Training the CAT U-Net (paper Section IV) on the host, with burn's Flex CPU backend.
//!
//! * [`model`]: the configurable U-Net ([`NetConfig::paper`], [`NetConfig::micro`]).
//! * [`data`]: pairs (any condition -> canonical) from `host-sim synth` scenes.
//! * [`trainer`]: leave-one-scene-out training with per-epoch validation, best
//!   checkpoint by validation loss, resume, loss curve, PSNR table.
//! * [`store`]: the model folder (`net.json` and burnpack weights), save and load.
//! * [`cat`]: `host-sim cat`, running a trained model on images.
//! * [`export`]: the `.catf` float model that `cat-int8` quantizes.
//!
//! Built only with the `train` feature (`cargo test -p host-sim --features train`), so
//! the default build stays free of burn.

pub mod cat;
pub mod data;
pub mod export;
pub mod model;
pub mod rng;
pub mod store;
pub mod trainer;

pub use model::{NetConfig, UNet};
pub use store::{load_model, save_model, ModelDir};
pub use trainer::{train, TrainOptions, TrainReport};

use crate::{Error, Result};
use burn::tensor::Device;
use std::path::PathBuf;

/// The compute device: Flex (pure-Rust CPU, the default and the tested one).
///
/// # Errors
/// [`Error::Usage`] for a device this build does not have.
pub fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" | "flex" => Ok(Device::flex()),
        _ => Err(Error::Usage(format!(
            "unknown device {name:?}: this build has only `cpu`"
        ))),
    }
}

/// `host-sim train`: learn a CAT from synthetic scenes.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Folder of scenes (`scene_XX/CONDITION/` TUM-layout sequences, as `host-sim synth`).
    #[arg(long)]
    pub data: PathBuf,
    /// Network configuration: `micro` or `paper`.
    #[arg(long, default_value = "micro")]
    pub config: String,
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
    /// Compute device (`cpu`).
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
        net: NetConfig::by_name(&a.config)?,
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
        device: device(&a.device)?,
    };
    let report = train(&opts)?;
    println!("{}", report.summary());
    Ok(())
}
