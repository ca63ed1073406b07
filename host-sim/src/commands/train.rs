//! `host-sim train` (feature `train`): trains the CAT U-Net with burn ([`crate::train`]).

use crate::runs::output::{ForceArg, Output};
use crate::train::{train, NetPreset, Recipe, TrainOptions, STATE_FILE};
use crate::Result;
use std::path::PathBuf;

/// `host-sim train`: learn a CAT from synthetic scenes.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Folder of scenes (`SCENE/CONDITION/` TUM-layout sequences, as `host-sim synth` and
    /// `host-sim relight` write).
    #[arg(long)]
    pub data: PathBuf,
    /// Network configuration, and the training recipe it brings (the flags below
    /// override it): `paper` trains as the paper (Adam, learning rate 1e-4, beta1 0.5,
    /// batch 64, 100 epochs, L2 loss), `micro` with beta1 0.9, batch 16, 10 epochs, L2.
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
    /// Epochs (in total, counting resumed ones); default: the configuration's.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Pairs per batch; default: the configuration's.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Adam learning rate; default: the configuration's.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Adam's beta1; default: the configuration's.
    #[arg(long)]
    pub beta1: Option<f64>,
    /// Weight of the loss term on image gradients (the error of horizontal and vertical
    /// pixel differences) beside the L2 loss; 0 is the paper's L2 alone, the default.
    #[arg(long)]
    pub grad_weight: Option<f64>,
    /// Residual output: the network predicts a correction added to its input image
    /// (`clamp(x + tanh(z), 0, 1)`), so that where light does not change it can pass
    /// the image through; exported with the flag in `model.catf` (needs as many output
    /// channels as input channels).
    #[arg(long)]
    pub residual: bool,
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
    /// Without `--resume`: write into a non-empty `--out` (its files of the same names
    /// are replaced).
    #[command(flatten)]
    pub force: ForceArg,
    /// Compute device: `cpu`, or `cuda` / `cuda:N` (build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainArgs {
    /// The network of `--config`, with `--residual`'s output.
    pub fn net(&self) -> cat_int8::UNetConfig {
        let mut net = self.config.config();
        net.residual = self.residual;
        net
    }

    /// The recipe of `--config`, with what the flags set instead.
    pub fn recipe(&self) -> Recipe {
        let r = self.config.recipe();
        Recipe {
            epochs: self.epochs.unwrap_or(r.epochs),
            batch: self.batch.unwrap_or(r.batch),
            lr: self.lr.unwrap_or(r.lr),
            beta1: self.beta1.unwrap_or(r.beta1),
            grad_weight: self.grad_weight.unwrap_or(r.grad_weight),
        }
    }
}

/// Runs `host-sim train`.
///
/// # Errors
/// Bad options, unreadable data, or a failed write; a non-empty `--out` without
/// `--resume` or `--force`, or an `--out` that overlaps `--data`
/// ([`crate::runs::output`]).
pub fn run(a: &TrainArgs) -> Result<()> {
    let keep = a.resume.then_some(STATE_FILE);
    Output::new("train", a.force.force)
        .reading(&a.data)
        .claim_fresh_dir(&a.out, keep)?;
    let r = a.recipe();
    let opts = TrainOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        net: a.net(),
        dropout_levels: a.config.dropout_levels(),
        canonical: a.canonical.clone(),
        val_scene: a.val_scene.clone(),
        epochs: r.epochs,
        batch: r.batch,
        lr: r.lr,
        beta1: r.beta1,
        grad_weight: r.grad_weight,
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

#[cfg(test)]
mod tests {
    use crate::commands::{Cli, Command};
    use crate::train::Recipe;
    use clap::Parser;

    fn args(args: &[&str]) -> crate::commands::train::TrainArgs {
        let base = ["host-sim", "train", "--data", "d", "--out", "o"];
        let cli = Cli::try_parse_from(base.iter().chain(args)).unwrap();
        match cli.command {
            Command::Train(a) => a,
            other => panic!("parsed as {other:?}"),
        }
    }

    fn recipe(a: &[&str]) -> Recipe {
        args(a).recipe()
    }

    #[test]
    fn residual_flag_sets_the_networks_output() {
        assert!(!args(&[]).net().residual);
        let mut micro = cat_int8::UNetConfig::micro();
        micro.residual = true;
        assert_eq!(args(&["--residual"]).net(), micro);
    }

    #[test]
    fn paper_config_trains_with_the_papers_recipe() {
        let paper = Recipe {
            epochs: 100,
            batch: 64,
            lr: 1e-4,
            beta1: 0.5,
            grad_weight: 0.0,
        };
        assert_eq!(recipe(&["--config", "paper"]), paper);
        let micro = Recipe {
            epochs: 10,
            batch: 16,
            lr: 1e-4,
            beta1: 0.9,
            grad_weight: 0.0,
        };
        assert_eq!(recipe(&[]), micro);
        assert_eq!(recipe(&["--config", "micro"]), micro);
        // Every flag overrides the configuration's value, and only its own.
        let flags = [
            "--config",
            "paper",
            "--epochs",
            "3",
            "--batch",
            "8",
            "--lr",
            "2e-4",
            "--beta1",
            "0.9",
            "--grad-weight",
            "0.5",
        ];
        let all = Recipe {
            epochs: 3,
            batch: 8,
            lr: 2e-4,
            beta1: 0.9,
            grad_weight: 0.5,
        };
        assert_eq!(recipe(&flags), all);
        assert_eq!(
            recipe(&["--config", "paper", "--beta1", "0.9"]),
            Recipe {
                beta1: 0.9,
                ..paper
            }
        );
    }
}
