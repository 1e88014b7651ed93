//! Finding dataset files on disk.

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
