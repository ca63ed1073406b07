//! The paper's metrics (frames tracked, KITTI-style segment errors), ATE and RPE (`host-sim eval`).

use crate::Result;
use std::path::PathBuf;

/// Options of `host-sim eval`.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Ground-truth trajectory (TUM format).
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated trajectory (TUM format).
    #[arg(long)]
    pub est: PathBuf,
}

/// Runs `host-sim eval`.
///
/// # Errors
/// Not yet implemented.
pub fn run(_args: &EvalArgs) -> Result<()> {
    Err(crate::Error::Invalid("eval: not implemented yet".into()))
}
