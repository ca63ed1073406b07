//! `host-sim`: the command-line front end; the commands are in `host_sim::commands`.

use clap::Parser;
use host_sim::commands::{run, Cli};
use std::process::ExitCode;

fn main() -> ExitCode {
    match run(&Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
