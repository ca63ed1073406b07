//! Workspace-level integration tests live in `tests/tests/`; this library holds their shared helpers.
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

/// The workspace root (where `models/` is).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate is inside the workspace")
        .to_path_buf()
}
