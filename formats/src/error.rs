//! Errors of the readers and writers of this crate (the TUM layout, whole-file writes); each names its file.

use std::path::{Path, PathBuf};

/// Errors reading or writing a file; each names the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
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

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
    move |source| FileError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(crate) fn img_err(path: &Path, e: impl std::fmt::Display) -> FileError {
    FileError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}
