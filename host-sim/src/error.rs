//! The one error type of the host program: every failure names the file (and line) it is about.

use std::fmt;
use std::path::{Path, PathBuf};

/// A host-side failure, with enough context for a user to find and fix the cause.
#[derive(Debug)]
pub enum Error {
    /// A file or directory could not be read or written.
    Io {
        /// The file the operation was on.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A file's contents are malformed or inconsistent.
    Format {
        /// The offending file.
        path: PathBuf,
        /// 1-based line number, for text files.
        line: Option<usize>,
        /// What is wrong.
        msg: String,
    },
    /// A command-line argument or option combination is invalid.
    Usage(String),
    /// A computation could not produce a meaningful result (for example too few poses).
    Invalid(String),
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A format error in `path`, optionally at a 1-based `line`.
    pub fn format(path: impl AsRef<Path>, line: Option<usize>, msg: impl Into<String>) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            line,
            msg: msg.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Io { path, source } => write!(f, "{}: {}", path.display(), source),
            Error::Format {
                path,
                line: Some(line),
                msg,
            } => write!(f, "{}:{}: {}", path.display(), line, msg),
            Error::Format {
                path,
                line: None,
                msg,
            } => write!(f, "{}: {}", path.display(), msg),
            Error::Usage(msg) => write!(f, "usage: {msg}"),
            Error::Invalid(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Result with the host [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
