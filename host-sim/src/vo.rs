//! Runs `tracker-core` visual odometry over a dataset sequence (`host-sim vo`).

use crate::Result;
use std::path::PathBuf;

/// Options of `host-sim vo`.
#[derive(clap::Args, Debug, Clone)]
pub struct VoArgs {
    /// Sequence folder in the TUM layout.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Output folder for `trajectory.txt` and `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `host-sim vo`.
///
/// # Errors
/// Not yet implemented.
pub fn run(_args: &VoArgs) -> Result<()> {
    Err(crate::Error::Invalid("vo: not implemented yet".into()))
}
