//! `host-sim eval`: reads two TUM trajectories, prints the metrics ([`crate::eval`]),
//! optionally writes JSON.

use crate::data::kind::ETHL_SEGMENTS_M;
use crate::data::trajectory::read_tum;
use crate::eval::{
    evaluate, EvalOptions, Report, DEFAULT_MAX_DT, DEFAULT_WITHIN_DEG, DEFAULT_WITHIN_M,
};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Options of `host-sim eval`.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Ground-truth trajectory (TUM format, one pose per frame).
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated trajectory (TUM format, poses of the tracked frames).
    #[arg(long)]
    pub est: PathBuf,
    /// Segment lengths (m) of the translational and rotational errors, comma separated
    /// (ETHL's by default; Virtual KITTI: 25,50,100,200,300; KITTI: 100,200,400,600,800).
    #[arg(long, value_delimiter = ',', default_values_t = ETHL_SEGMENTS_M)]
    pub segments: Vec<f64>,
    /// Write the metrics to this JSON file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Largest timestamp difference (s) between an estimated pose and its ground-truth frame.
    #[arg(long, default_value_t = DEFAULT_MAX_DT)]
    pub max_dt: f64,
    /// The poses the tracker reported for its lost frames (TUM format, as `lost.txt` of a
    /// run): counts the lost frames that were in fact near ground truth.
    #[arg(long)]
    pub lost: Option<PathBuf>,
    /// A tracked frame is near ground truth within this many metres...
    #[arg(long, default_value_t = DEFAULT_WITHIN_M)]
    pub within_m: f64,
    /// ... and this many degrees.
    #[arg(long, default_value_t = DEFAULT_WITHIN_DEG)]
    pub within_deg: f64,
}

/// Runs `host-sim eval`: prints the report and writes it as JSON when `--json` is given.
///
/// # Errors
/// Invalid options; unreadable or malformed trajectories, and an estimate that cannot be
/// evaluated against the ground truth (for example no timestamp in common), naming the
/// files; a JSON file that cannot be written.
pub fn run(args: &EvalArgs) -> Result<()> {
    let opts = EvalOptions {
        max_dt: args.max_dt,
        within_m: args.within_m,
        within_deg: args.within_deg,
        ..EvalOptions::with_segments(&args.segments)
    };
    opts.validate()?;
    let gt = read_tum(&args.gt)?;
    let est = read_tum(&args.est)?;
    let against = |file: &Path, e: Error| {
        Error::format(
            file,
            None,
            format!("against ground truth {}: {e}", args.gt.display()),
        )
    };
    let mut report = evaluate(&gt, &est, &opts).map_err(|e| against(&args.est, e))?;
    if let Some(lost) = &args.lost {
        report
            .gt_check
            .add_lost(&gt, &read_tum(lost)?, &opts)
            .map_err(|e| against(lost, e))?;
    }
    println!("ground truth        {}", args.gt.display());
    println!("estimate            {}", args.est.display());
    print!("{report}");
    if let Some(path) = &args.json {
        write_report_json(path, &report)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Writes `report` as pretty-printed JSON (field names as in [`Report`], `None` as `null`).
///
/// # Errors
/// I/O errors naming the file.
pub fn write_report_json(path: &Path, report: &Report) -> Result<()> {
    let mut text = serde_json::to_string_pretty(report).map_err(|e| {
        Error::Invalid(format!("{}: cannot encode the report: {e}", path.display()))
    })?;
    text.push('\n');
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}
