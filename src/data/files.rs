//! Finding dataset files on disk, and opening the header-less CSV files several layouts use.

use super::validate::DataError;
use std::path::{Path, PathBuf};

/// Every file under `root`, at any depth, sorted; unreadable folders are skipped (a dataset
/// root that cannot be listed is reported by the caller, which finds no recording in it).
pub fn files_under(root: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for path in entries.filter_map(|e| e.ok().map(|e| e.path())) {
            if path.is_dir() {
                stack.push(path);
            } else {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

/// A reader of a CSV file without a header row, fields trimmed, rows of any length (the caller
/// checks them, naming the line); lines starting with `comment` are skipped. `what` names the
/// columns in the error if the file cannot be opened.
pub fn headerless_csv(
    file: &Path,
    comment: Option<u8>,
    what: &str,
) -> Result<csv::Reader<std::fs::File>, DataError> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(comment)
        .trim(csv::Trim::All)
        .flexible(true)
        .from_path(file)
        .map_err(|e| DataError::new(file, what, format!("failed to open: {e}")))
}
