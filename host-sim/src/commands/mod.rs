//! The commands layer: the `host-sim` command line. Each subcommand's options are a clap
//! struct beside the function that runs it; the functions are thin calls into the layers
//! below, so tests call the same code the command line runs.
//!
//! Options mean one thing everywhere: `--cat MODEL` a CAT model (a folder, a `.catf` or a
//! `.cat8` file), `--affine` the affine brightness baseline, `--dataset SPEC` one sequence,
//! `--dataset-root ROOT --kind KIND` every sequence of a dataset, `--size WxH` the working
//! size, `--segments` the segment lengths of the errors, `--out` where results go. Closed
//! sets of values are value enums (`--kind`, `--layout`, `--method`, `--weight-bits`,
//! `--config`), open ones are parsed when the command line is (sizes, cameras, condition
//! lists).

pub mod cat;
pub mod demo;
pub mod eval;
pub mod quantize;
pub mod relight;
pub mod study;
pub mod synth;
pub mod tables;
pub mod track;
#[cfg(feature = "train")]
pub mod train;

use crate::Result;
use clap::{Parser, Subcommand};

/// The tracker's switches of every command that tracks (`track`, `tables`, `demo`),
/// flattened into each one's options.
#[derive(clap::Args, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerArgs {
    /// The CAT's own poses: no refinement on the frames' images
    /// (`tracker_core::Config::refine`; a run without a CAT has none to skip).
    #[arg(long)]
    pub no_refine: bool,
    /// Align the finest level on the frames' depth too (in every column of `tables` and
    /// `demo`; `tracker_core::Config::depth_residual`, on in the `handheld` preset), and
    /// track a frame whose depth agrees at a lower photometric inlier ratio (a
    /// depth-confirmed frame, `tracker_core::vo`): the paper's tracker is photometric only.
    #[arg(long)]
    pub depth: bool,
}

/// The `host-sim` command line.
#[derive(Parser, Debug)]
#[command(
    name = "host-sim",
    version,
    about = "Direct visual localization under illumination change (How to Train a CAT), on the host"
)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// The main job: the paper's Tables I and II on held-out synthetic scenes (each, mean and worst), with plots and a report.
    Demo(demo::DemoArgs),
    /// The paper's Tables I and II for every sequence and condition under a dataset root.
    Tables(tables::TablesArgs),
    /// Render synthetic illumination-change RGB-D sequences in the TUM layout.
    Synth(synth::SynthArgs),
    /// Relight a calibrated RGB-D sequence from its own depth: training pairs for `train`.
    Relight(relight::RelightArgs),
    /// Compare an estimated trajectory with ground truth (the paper's metrics).
    Eval(eval::EvalArgs),
    /// Run direct RGB-D visual odometry on a dataset sequence, with or without a CAT.
    Vo(track::VoArgs),
    /// Build a keyframe map from a sequence (teach).
    Map(track::MapArgs),
    /// Relocalize a sequence against a keyframe map (repeat).
    Reloc(track::RelocArgs),
    /// Run a CAT on images: their canonical appearance.
    Cat(cat::CatArgs),
    /// Train the CAT U-Net on rendered or relit scenes (leave one scene out).
    #[cfg(feature = "train")]
    Train(train::TrainArgs),
    /// Studies: `study quant` measures accuracy against quantization variant.
    Study(study::StudyArgs),
    /// Quantize a float CAT model (.catf) to the int8 blob (.cat8) from calibration frames.
    Quantize(quantize::QuantizeArgs),
}

/// Runs one command.
///
/// # Errors
/// The command's errors, each naming the file or option at fault.
pub fn run(command: &Command) -> Result<()> {
    match command {
        Command::Demo(a) => demo::run(a),
        Command::Tables(a) => tables::run(a),
        Command::Study(a) => study::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Relight(a) => relight::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Vo(a) => track::run_vo(a),
        Command::Map(a) => track::run_map(a),
        Command::Reloc(a) => track::run_reloc(a),
        Command::Cat(a) => cat::run(a).map(|_| ()),
        #[cfg(feature = "train")]
        Command::Train(a) => train::run(a),
        Command::Quantize(a) => quantize::run(a),
    }
}
