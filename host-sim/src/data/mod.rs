//! Dataset input and output: calibration, images, trajectories, the dataset readers (TUM
//! RGB-D layout, ETHL, Virtual KITTI, KITTI odometry), stereo matching and the `--dataset`
//! option that loads any of them.

pub mod camera;
pub mod ethl;
pub mod image;
pub mod kitti;
pub mod preprocess;
pub mod spec;
pub mod stereo;
pub mod trajectory;
pub mod tum;
pub mod vkitti;

use crate::{Error, Result};
use std::path::Path;

/// The names of the sub-folders of `dir`, sorted (the readers' layout listings).
///
/// # Errors
/// I/O errors naming the folder.
pub(crate) fn subfolders(dir: &Path) -> Result<Vec<String>> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let e = e.map_err(|e| Error::io(dir, e))?;
        if e.path().is_dir() {
            v.push(e.file_name().to_string_lossy().into_owned());
        }
    }
    v.sort();
    Ok(v)
}
