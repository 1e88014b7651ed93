//! File and folder modes. What ctin-exp writes follows the user's umask and is, whatever the
//! umask, never world-writable: on a shared cluster filesystem a world-writable result,
//! checkpoint or run folder could be replaced by any other user, and a sweep would then count
//! a result nobody computed. Group write is left to the umask (teams share results by group).

use std::fs::{DirBuilder, OpenOptions};
use std::io;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::Path;

/// The mode files are created with, before the umask.
pub const FILE_MODE: u32 = 0o664;
/// The mode folders are created with, before the umask.
pub const DIR_MODE: u32 = 0o775;

/// `fs::create_dir_all` with [`DIR_MODE`] for every folder it creates.
pub fn create_dir_all(path: &Path) -> io::Result<()> {
    DirBuilder::new()
        .recursive(true)
        .mode(DIR_MODE)
        .create(path)
}

/// Creates one folder with [`DIR_MODE`] (its parents too, if missing); a folder that appeared
/// meanwhile is not an error.
pub fn create_dir(path: &Path) -> io::Result<()> {
    if let Some(parent) = path.parent() {
        create_dir_all(parent)?;
    }
    match DirBuilder::new().mode(DIR_MODE).create(path) {
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists && path.is_dir() => Ok(()),
        other => other,
    }
}

/// `OpenOptions` whose created files get [`FILE_MODE`], and which never follow a symbolic
/// link at the final component (`O_NOFOLLOW`): a link planted where ctin-exp appends or locks
/// (a run's `history.jsonl`, its log, the events, the locks) makes the open fail instead of
/// writing through it to a file elsewhere.
pub fn open_options() -> OpenOptions {
    let mut options = OpenOptions::new();
    options.mode(FILE_MODE).custom_flags(libc::O_NOFOLLOW);
    options
}
