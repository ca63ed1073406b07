//! Workspace-level integration tests live in `tests/tests/`; this library holds their shared helpers.
#![deny(missing_docs)]
