//! Atomic file writes: readers see the old file or the complete new one, never a partial one.

use super::{FileError, io_error};
use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A unique temporary name beside `path` (same directory, so rename/link stay on one filesystem).
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let unique = format!(
        ".{name}.tmp.{}.{:?}",
        std::process::id(),
        std::thread::current().id()
    );
    let unique: String = unique
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
        .collect();
    path.with_file_name(unique)
}

/// Writes (and, if `durable`, fsyncs) a temporary file beside `path`; returns its path.
fn write_temp(path: &Path, bytes: &[u8]) -> Result<PathBuf, FileError> {
    write_temp_with(path, bytes, true)
}

fn write_temp_with(path: &Path, bytes: &[u8], durable: bool) -> Result<PathBuf, FileError> {
    if let Some(parent) = path.parent() {
        super::modes::create_dir_all(parent).map_err(io_error("create the directory", parent))?;
    }
    let temp = temp_path(path);
    let result = (|| -> io::Result<()> {
        // A leftover of a crashed writer with the same pid and thread goes first (removing a
        // symbolic link removes the link); `create_new` then never follows one planted there.
        let _ = fs::remove_file(&temp);
        let mut file = super::modes::open_options()
            .write(true)
            .create_new(true)
            .open(&temp)?;
        file.write_all(bytes)?;
        if durable { file.sync_all() } else { Ok(()) }
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&temp);
        return Err(FileError::Io {
            action: "write",
            path: path.to_path_buf(),
            source: e,
        });
    }
    Ok(temp)
}

/// Makes the directory entry durable after a rename or link.
fn sync_parent(path: &Path) {
    if let Some(parent) = path.parent()
        && let Ok(dir) = File::open(parent)
    {
        // Best effort: not every filesystem supports fsync on directories.
        let _ = dir.sync_all();
    }
}

/// Replaces `path` atomically (temp file, fsync, rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let temp = write_temp(path, bytes)?;
    if let Err(e) = fs::rename(&temp, path) {
        let _ = fs::remove_file(&temp);
        return Err(FileError::Io {
            action: "rename into place",
            path: path.to_path_buf(),
            source: e,
        });
    }
    sync_parent(path);
    Ok(())
}

/// Replaces `path` atomically but without fsync: readers never see a partial file, but after a
/// power cut the old one may be back. For files that are rewritten often and lose nothing if
/// stale (heartbeats, the informational copy of a run's spec); results and checkpoints use
/// [`write_atomic`].
pub fn write_atomic_unsynced(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let temp = write_temp_with(path, bytes, false)?;
    fs::rename(&temp, path).map_err(|e| {
        let _ = fs::remove_file(&temp);
        FileError::Io {
            action: "rename into place",
            path: path.to_path_buf(),
            source: e,
        }
    })
}

/// Creates `path` atomically if it does not exist (temp file, fsync, hard link). Returns false,
/// writing nothing, if it already exists.
pub fn write_new_atomic(path: &Path, bytes: &[u8]) -> Result<bool, FileError> {
    if path.exists() {
        return Ok(false);
    }
    let temp = write_temp(path, bytes)?;
    let linked = fs::hard_link(&temp, path);
    let _ = fs::remove_file(&temp);
    match linked {
        Ok(()) => {
            sync_parent(path);
            Ok(true)
        }
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Ok(false),
        Err(e) => Err(FileError::Io {
            action: "commit",
            path: path.to_path_buf(),
            source: e,
        }),
    }
}
