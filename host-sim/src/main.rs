//! `host-sim`: the command-line front end. Each subcommand is a thin call into the library.

use clap::{Parser, Subcommand};
use host_sim::{demo, metrics, quantize, relight, reloc, study, synth, tables, vo};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "host-sim",
    version,
    about = "Direct visual localization under illumination change (How to Train a CAT), on the host"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: the paper's Tables I and II on a held-out synthetic scene, with plots and a report.
    Demo(demo::DemoArgs),
    /// The paper's Tables I and II for every sequence and condition under a dataset root.
    Tables(tables::TablesArgs),
    /// Render synthetic illumination-change RGB-D sequences in the TUM layout.
    Synth(synth::SynthArgs),
    /// Relight a calibrated RGB-D sequence from its own depth: training pairs for `train`.
    Relight(relight::command::RelightArgs),
    /// Compare an estimated trajectory with ground truth (the paper's metrics).
    Eval(metrics::EvalArgs),
    /// Run direct RGB-D visual odometry on a dataset sequence.
    Vo(vo::VoArgs),
    /// Build a keyframe map from a sequence (teach).
    Map(reloc::MapArgs),
    /// Relocalize a sequence against a keyframe map (repeat).
    Reloc(reloc::RelocArgs),
    /// Train the CAT U-Net on rendered or relit scenes (leave one scene out).
    #[cfg(feature = "train")]
    Train(host_sim::train::TrainArgs),
    /// Run a trained CAT on images: their canonical appearance.
    #[cfg(feature = "train")]
    Cat(host_sim::train::cat::CatArgs),
    /// Studies: `study quant` measures accuracy against quantization variant.
    Study(study::StudyArgs),
    /// Quantize a float CAT model (.catf) to the int8 blob (.cat8) from calibration frames.
    Quantize(quantize::QuantizeArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Tables(a) => tables::run(a),
        Command::Study(a) => study::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Relight(a) => relight::command::run(a),
        Command::Eval(a) => metrics::run(a),
        Command::Vo(a) => vo::run(a),
        Command::Map(a) => reloc::run_map(a),
        Command::Reloc(a) => reloc::run(a),
        #[cfg(feature = "train")]
        Command::Train(a) => host_sim::train::run(a),
        #[cfg(feature = "train")]
        Command::Cat(a) => host_sim::train::cat::run(a),
        Command::Quantize(a) => quantize::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
