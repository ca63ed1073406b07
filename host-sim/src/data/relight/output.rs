//! Where `host-sim relight` may write: never into the dataset it reads, never into a
//! folder of someone else's files without `--force` (the reliability issue's rule).

use crate::{Error, Result};
use std::path::Path;

/// The file that marks an output folder as written by `host-sim relight`.
pub const MARKER: &str = ".host-sim-relight";

/// `p` made absolute (the output rule's, [`crate::runs::output::absolute`]).
pub(crate) use crate::runs::output::absolute;

/// Checks `out` against the rule of the module documentation and creates it with its
/// marker.
///
/// # Errors
/// [`Error::Usage`] for an output folder that is, holds or lies in the dataset, or that
/// holds files of others (without `force`); I/O errors naming the path.
pub fn claim_output(out: &Path, dataset: &Path, force: bool) -> Result<()> {
    let (o, d) = (absolute(out)?, absolute(dataset)?);
    if o.starts_with(&d) || d.starts_with(&o) {
        return Err(Error::Usage(format!(
            "--out {}: {} the dataset folder {}; write the relit scenes elsewhere",
            out.display(),
            if o == d {
                "is"
            } else if o.starts_with(&d) {
                "lies inside"
            } else {
                "contains"
            },
            dataset.display()
        )));
    }
    if out.exists() && !out.is_dir() {
        return Err(Error::Usage(format!(
            "--out {}: exists and is not a folder",
            out.display()
        )));
    }
    if out.is_dir() && !out.join(MARKER).is_file() && !force {
        let mut entries = std::fs::read_dir(out).map_err(|e| Error::io(out, e))?;
        if entries.next().is_some() {
            return Err(Error::Usage(format!(
                "--out {}: the folder is not empty and was not written by host-sim relight \
                 (no {MARKER}); choose an empty or new folder, or pass --force to write \
                 into it (files of the same names are replaced, nothing else is touched)",
                out.display()
            )));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let marker = out.join(MARKER);
    std::fs::write(&marker, "written by host-sim relight\n").map_err(|e| Error::io(&marker, e))
}
