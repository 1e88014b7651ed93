//! `extends:`: a grid built on another grid file, which is parsed first and laid under it.

use super::super::SpecError;
use super::super::locate::KeyPath;
use super::Grid;
use super::parse::InFile;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How many grids an `extends:` chain may stack (a cycle is refused before this).
const MAX_EXTENDS: usize = 16;

/// The grid that `reference` (relative to this file's folder) names, parsed with this file
/// added to `chain` (the files that extend this one, innermost last), so that a cycle or a
/// chain deeper than [`MAX_EXTENDS`] is refused at this file's `extends:` key.
pub(super) fn load_parent(
    here: &InFile,
    reference: Option<&str>,
    chain: &[PathBuf],
) -> Result<Option<Arc<Grid>>, SpecError> {
    let Some(reference) = reference else {
        return Ok(None);
    };
    let file = here.file;
    let parent_file = file.parent().unwrap_or(Path::new("")).join(reference);
    let canonical = file.canonicalize().unwrap_or_else(|_| file.to_path_buf());
    let there = parent_file
        .canonicalize()
        .unwrap_or_else(|_| parent_file.clone());
    if there == canonical || chain.contains(&there) {
        return Err(here.error(
            KeyPath::keys(["extends"]),
            format!(
                "{} extends itself (through {})",
                parent_file.display(),
                reference
            ),
        ));
    }
    if chain.len() >= MAX_EXTENDS {
        return Err(here.error(
            KeyPath::keys(["extends"]),
            format!("more than {MAX_EXTENDS} grids extend one another"),
        ));
    }
    // A parent that cannot be read is this file's error, at its `extends:`, in its words.
    let unreadable = match std::fs::metadata(&parent_file) {
        Ok(meta) if meta.is_file() => None,
        Ok(_) => Some("not a regular file".to_string()),
        Err(e) => Some(e.to_string()),
    };
    if let Some(why) = unreadable {
        return Err(here.error(
            KeyPath::keys(["extends"]),
            format!(
                "cannot read the grid {reference:?} it extends ({}: {why})",
                parent_file.display()
            ),
        ));
    }
    let mut longer = chain.to_vec();
    longer.push(canonical);
    Ok(Some(Arc::new(Grid::load_in_chain(&parent_file, &longer)?)))
}
