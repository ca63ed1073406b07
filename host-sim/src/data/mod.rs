//! The data layer: everything that turns files (or the renderer) into frames, and nothing
//! above it (it uses only `tracker-core` types and the crate's error and conversion
//! helpers).
//!
//! - Files: calibration ([`camera`]), images ([`image`]), trajectories ([`trajectory`]),
//!   the paper's preprocessing ([`preprocess`]), stereo matching ([`stereo`]).
//! - Readers, one per dataset layout, each behind [`SequenceReader`]: the TUM RGB-D layout
//!   ([`tum`]), ETHL ([`ethl`]), Virtual KITTI ([`vkitti`]), KITTI odometry ([`kitti`]).
//! - The dataset families and their facts ([`DatasetKind`]: name, canonical condition,
//!   segment lengths, tracker preset), the `--dataset` option ([`DatasetSpec`]) and one
//!   loader for all of them ([`load_dataset`], giving a [`LoadedSequence`]).
//! - Which frames and conditions are evaluated together ([`plan`]).
//! - The synthetic renderer ([`synth`]), the relighting of a real RGB-D teach run from its
//!   own depth ([`relight`]), both writing training and evaluation datasets, and the
//!   firmware's frame stream ([`stream`]).

pub mod camera;
pub mod ethl;
pub mod image;
pub mod kind;
pub mod kitti;
pub mod plan;
pub mod preprocess;
pub mod reader;
pub mod relight;
pub mod spec;
pub mod stereo;
pub mod stream;
pub mod synth;
pub mod trajectory;
pub mod tum;
pub mod vkitti;

pub use kind::DatasetKind;
pub use plan::{discover, pair_conditions, ConditionFrames, Selection, SequencePlan};
pub use reader::{load_dataset, DepthKind, LoadOptions, LoadedSequence, Opened, SequenceReader};
pub use spec::DatasetSpec;

use crate::{Error, Result};
use std::path::{Path, PathBuf};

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

/// The lines of a text file that hold something: `(1-based line number, trimmed line)`,
/// without blank lines and `#` comments (the lists, trajectories and calibrations of
/// every dataset layout).
pub(crate) fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// Longest piece of a line an error message quotes (in characters).
pub const QUOTE_CHARS: usize = 60;

/// `text` quoted for an error message: in full when short, else its first
/// [`QUOTE_CHARS`] characters and how long it was, so that a runaway line (a binary file,
/// a megabyte without a newline) is not echoed whole.
pub fn quote(text: &str) -> String {
    match text.char_indices().nth(QUOTE_CHARS) {
        None => format!("{text:?}"),
        Some((end, _)) => format!("{:?}... ({} bytes in all)", &text[..end], text.len()),
    }
}

/// The sub-folders of `dir` for a message: their names, comma separated, or `nothing`
/// (also when `dir` cannot be read).
pub(crate) fn holds(dir: &Path) -> String {
    let found = subfolders(dir).unwrap_or_default();
    if found.is_empty() {
        "nothing".to_string()
    } else {
        found.join(", ")
    }
}

/// The sub-folders of `dir` as paths, sorted.
///
/// # Errors
/// I/O errors naming the folder.
pub fn subfolder_paths(dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(subfolders(dir)?.into_iter().map(|n| dir.join(n)).collect())
}
