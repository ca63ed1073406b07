//! The runs layer: the one place that writes what a run leaves on disk.
//!
//! A run is one pass of a [`crate::pipeline::Pipeline`] over a sequence ([`Track`]). Its
//! folder ([`RunDir`]) holds:
//!
//! | file | what |
//! |---|---|
//! | `trajectory.txt` | tracked frames only, camera to world, TUM format (readable by `evo`) |
//! | `groundtruth.txt` | the ground truth at the frame times, TUM format |
//! | `frames.csv` | per frame: status (`tracked` or `lost:REASON`), keyframe flag, the finest level's visible points and inliers, inlier ratio, RMS whitened residual, Hessian condition, solver iterations per level (`it0`, `it1`, ... for the levels the tracker ran), affine gain and bias, `refined` (1: the pose is the refinement on the raw image, `tracker_core::vo` "Refinement on the raw image"), tracking time, the finest level's points with a depth residual and their depth inliers (0 without `--depth`), `depth_confirmed` (1: tracked by the depth-confirmed rule, `tracker_core::vo` "Tracking-quality decision") |
//! | `keyframes.txt` | the keyframes the run made (visual odometry, at their frame's time) or the map's it relocalized against (at their index as the time), camera to world, TUM format |
//! | `metrics.json` | what the run reports ([`crate::eval::run::RunReport`]), with every lost frame |
//!
//! Maps go through [`write_atomically`] (a temporary file, fsync, rename), so a crash never
//! leaves half a file where a map or model was. Where a command may write at all is
//! [`output`]'s rule.

use crate::data::trajectory::{write_tum, Stamped};
use crate::data::LoadedSequence;
use crate::pipeline::Track;
use crate::{Error, Result};
use serde::Serialize;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use tracker_core::Status;

pub mod output;

/// File of a run's tracked poses.
pub const TRAJECTORY_FILE: &str = "trajectory.txt";
/// File of a run's ground truth.
pub const GROUNDTRUTH_FILE: &str = "groundtruth.txt";
/// File of a run's per-frame results.
pub const FRAMES_FILE: &str = "frames.csv";
/// File of a run's keyframes (made, or the map's).
pub const KEYFRAMES_FILE: &str = "keyframes.txt";
/// File of what a run reports.
pub const METRICS_FILE: &str = "metrics.json";

/// The name of a frame's status in `frames.csv`: `tracked`, or `lost:` and the reason.
pub fn status_name(status: Status) -> String {
    match status {
        Status::Tracked => "tracked".to_string(),
        Status::Lost(why) => format!("lost:{why:?}"),
    }
}

/// The estimate of a run: the poses of its tracked frames.
pub fn estimate(track: &Track) -> Vec<Stamped> {
    track
        .tracked()
        .map(|r| Stamped {
            t: r.t,
            pose: r.pose,
        })
        .collect()
}

/// The output folder of one run.
#[derive(Clone, Debug)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// The folder `path`, created with its parents.
    ///
    /// # Errors
    /// I/O errors naming the folder.
    pub fn create(path: &Path) -> Result<RunDir> {
        std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        Ok(RunDir {
            path: path.to_path_buf(),
        })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `trajectory.txt`, `groundtruth.txt`, `keyframes.txt` and `frames.csv` of
    /// `track` on `seq`.
    ///
    /// # Errors
    /// I/O errors naming the file.
    pub fn write_track(&self, track: &Track, seq: &LoadedSequence) -> Result<()> {
        write_tum(&self.path.join(TRAJECTORY_FILE), &estimate(track))?;
        write_tum(&self.path.join(GROUNDTRUTH_FILE), &seq.groundtruth())?;
        write_tum(&self.path.join(KEYFRAMES_FILE), &track.keyframe_poses())?;
        self.write_text(FRAMES_FILE, &frames_csv(track))
    }

    /// Writes `value` as pretty-printed JSON to file `name` of the folder.
    ///
    /// # Errors
    /// I/O errors naming the file.
    pub fn write_json(&self, name: &str, value: &impl Serialize) -> Result<()> {
        let path = self.path.join(name);
        let text = serde_json::to_string_pretty(value)
            .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
        self.write_text(name, &(text + "\n"))
    }

    /// Writes `text` to file `name` of the folder.
    ///
    /// # Errors
    /// I/O errors naming the file.
    pub fn write_text(&self, name: &str, text: &str) -> Result<()> {
        let path = self.path.join(name);
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
    }
}

/// `frames.csv` of a run (columns in the module docs).
pub fn frames_csv(track: &Track) -> String {
    let mut csv =
        String::from("t,status,new_keyframe,visible,inliers,inlier_ratio,residual_rms,condition,");
    for l in 0..track.levels {
        let _ = write!(csv, "it{l},");
    }
    csv += "gain,bias,refined,track_ms,depth_visible,depth_inliers,depth_confirmed\n";
    for r in &track.records {
        let s = &r.stats;
        let _ = write!(
            csv,
            "{:.6},{},{},{},{},{:.4},{:.4},{:.3e},",
            r.t,
            status_name(r.status),
            r.new_keyframe as u8,
            s.levels[0].visible,
            s.levels[0].inliers,
            s.inlier_ratio,
            s.residual_rms,
            s.condition,
        );
        for level in &s.levels[..track.levels] {
            let _ = write!(csv, "{},", level.iterations);
        }
        let _ = writeln!(
            csv,
            "{:.4},{:.4},{},{:.3},{},{},{}",
            s.affine.gain,
            s.affine.bias,
            s.refined as u8,
            r.track_ms,
            s.levels[0].depth_visible,
            s.levels[0].depth_inliers,
            s.depth_confirmed as u8
        );
    }
    csv
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, fsync, rename, and an
/// fsync of the folder, so a crash never leaves a half-written file.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    replace_atomically(path, |tmp, f| {
        f.write_all(bytes).map_err(|e| Error::io(tmp, e))
    })
}

/// Replaces `path` atomically with what `write` puts into a new temporary file beside it
/// (given its path and the open file; a writer that takes a path may write the path
/// instead): then fsync, rename onto `path`, and an fsync of the folder. The temporary
/// file is opened with `create_new`, so a file or link planted under its name is neither
/// written through nor removed.
///
/// # Errors
/// I/O errors naming the file; the errors of `write` (the temporary file is removed then).
pub fn replace_atomically(
    path: &Path,
    write: impl FnOnce(&Path, &mut std::fs::File) -> Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path
        .file_name()
        .ok_or_else(|| Error::Usage(format!("{}: not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| Error::io(&tmp, e))?;
    let result = (|| {
        write(&tmp, &mut f)?;
        // Reopened: a writer that wrote the path wrote another handle.
        std::fs::File::open(&tmp)
            .and_then(|g| g.sync_all())
            .map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn the_temporary_file_is_never_opened_through_a_planted_link() {
        let d = std::env::temp_dir().join(format!("host-sim-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let victim = d.join("victim.txt");
        std::fs::write(&victim, "precious").unwrap();
        let target = d.join("map.bin");
        let tmp = d.join(format!(".map.bin.tmp{}", std::process::id()));
        std::os::unix::fs::symlink(&victim, &tmp).unwrap();
        let e = write_atomically(&target, b"CATMAP")
            .unwrap_err()
            .to_string();
        assert!(e.contains(".map.bin.tmp"), "{e}");
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        assert!(
            tmp.symlink_metadata().is_ok(),
            "the planted link was removed"
        );
        assert!(!target.exists());
        std::fs::remove_file(&tmp).unwrap();
        write_atomically(&target, b"CATMAP").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"CATMAP");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
