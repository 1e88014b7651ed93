//! The bottom floor's file I/O: atomic writes (readers see the old file or the whole new one),
//! the modes and link-refusing flags every file ctin-exp writes is opened with, and sealed
//! files (content with its own checksum). Used by the store, the dataset cache and the reports
//! alike; it imports nothing of the crate.

pub mod atomic;
pub mod modes;
pub mod sealed;

use std::io;
use std::path::{Path, PathBuf};

/// A file operation that failed, naming the path it concerns.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("failed to {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: io::Error,
    },
}

/// Turns an `io::Error` into a [`FileError`] that says what was done to which path.
pub fn io_error<'a>(
    action: &'static str,
    path: &'a Path,
) -> impl FnOnce(io::Error) -> FileError + 'a {
    move |source| FileError::Io {
        action,
        path: path.to_path_buf(),
        source,
    }
}
