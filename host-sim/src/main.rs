//! `host-sim`: the command-line front end. Each subcommand is a thin call into the library.

use clap::{Parser, Subcommand};
use host_sim::{metrics, synth, vo};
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
    /// Render synthetic illumination-change RGB-D sequences in the TUM layout.
    Synth(synth::SynthArgs),
    /// Compare an estimated trajectory with ground truth (the paper's metrics).
    Eval(metrics::EvalArgs),
    /// Run direct RGB-D visual odometry on a dataset sequence.
    Vo(vo::VoArgs),
    /// Train the CAT U-Net on synthetic scenes (leave one scene out).
    #[cfg(feature = "train")]
    Train(host_sim::train::TrainArgs),
    /// Run a trained CAT on images: their canonical appearance.
    #[cfg(feature = "train")]
    Cat(host_sim::train::cat::CatArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Eval(a) => metrics::run(a),
        Command::Vo(a) => vo::run(a),
        #[cfg(feature = "train")]
        Command::Train(a) => host_sim::train::run(a),
        #[cfg(feature = "train")]
        Command::Cat(a) => host_sim::train::cat::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
