//! The synthetic illumination-change RGB-D renderer (`host-sim synth`).

use crate::Result;
use std::path::PathBuf;

/// Options of `host-sim synth`.
#[derive(clap::Args, Debug, Clone)]
pub struct SynthArgs {
    /// Output root: one folder per scene and condition is written below it.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `host-sim synth`.
///
/// # Errors
/// Not yet implemented.
pub fn run(_args: &SynthArgs) -> Result<()> {
    Err(crate::Error::Invalid("synth: not implemented yet".into()))
}
