//! Errors of the TUM layout's readers and writers; each names its file.

use std::path::{Path, PathBuf};

/// Errors reading or writing the layout; each names the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TumError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line of a list or trajectory file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// An image could not be decoded or encoded, or has an unsupported format.
    #[error("{path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TumError + '_ {
    move |source| TumError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(super) fn img_err(path: &Path, e: impl std::fmt::Display) -> TumError {
    TumError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}
