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

/// `OpenOptions` whose created files get [`FILE_MODE`].
pub fn open_options() -> OpenOptions {
    let mut options = OpenOptions::new();
    options.mode(FILE_MODE);
    options
}
