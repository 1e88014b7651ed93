//! The dataset formats: one [`FileFormat`] per published layout, in its own file of `data/`,
//! listed once in [`FILE_FORMATS`]; the synthetic generator is the one source without files.
//!
//! A format says what its root holds, where its ground truth comes from, how its recordings are
//! found and named, how one is decoded, and which files a recording (and the dataset) is read
//! from, for the fingerprint that RunIds include. `data::source` does the rest once for every
//! format: the subject pattern, the rate and subject checks, the fingerprint's hashing.
//!
//! Adding a format: its file here (the decoder and its `FORMAT`), a line in [`FILE_FORMATS`],
//! and its `DatasetFormat` variant in `spec/run.rs` (with a manifest in `datasets/` if it is a
//! public dataset). `tests/loaders.rs` checks that every file format of the enum is listed once.

use super::asl::SegmentRules;
use super::validate::DataError;
use super::{Sequence, asl, idol, oxiod, ridi, ronin};
use crate::spec::DatasetFormat;
use std::path::{Path, PathBuf};

/// One recording on disk: a sequence folder (RoNIN, RIDI, ASL), an `imuK.csv` (OxIOD) or a
/// Feather file (IDOL). An ASL recording may give several sequences (split at gaps).
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub path: PathBuf,
    /// The name the subject pattern is matched against and the sequences are named after.
    pub name: String,
    /// How the device was carried, where the layout says (OxIOD's top folder, RIDI's lists).
    pub attachment: Option<String>,
}

/// What a layout says of itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayoutFacts {
    /// The grid's name of the format.
    pub format: DatasetFormat,
    /// What a root of this format must contain (for "not found" messages).
    pub layout: &'static str,
    /// Where the layout's ground-truth positions come from (Table 1 of the report).
    pub ground_truth: &'static str,
    /// The subject of a sequence from its name when the grid gives no `subject_pattern`: the
    /// first capture group.
    pub default_subject_pattern: &'static str,
}

/// A published layout of recordings on disk.
pub trait FileFormat: Sync {
    /// The layout's facts.
    fn facts(&self) -> LayoutFacts;

    /// The grid's name of the format.
    fn format(&self) -> DatasetFormat {
        self.facts().format
    }

    /// For a folder-per-sequence layout: whether `folder` is one recording. The default
    /// [`FileFormat::recordings`] and [`FileFormat::single_recording`] go by it; the layouts of
    /// files override those two instead.
    fn is_sequence_folder(&self, _folder: &Path) -> bool {
        false
    }

    /// The recordings under `root`, sorted by path (empty where the root holds none).
    fn recordings(&self, root: &Path) -> Result<Vec<Recording>, DataError> {
        let folders = sequence_folders(root, |folder| self.is_sequence_folder(folder))?;
        Ok(folders.iter().map(|f| named_after_file(f)).collect())
    }

    /// `path` itself as one recording of this format, if it is one.
    fn single_recording(&self, path: &Path) -> Option<Recording> {
        self.is_sequence_folder(path)
            .then(|| named_after_file(path))
    }

    /// Decodes and validates one recording.
    fn load(
        &self,
        recording: &Recording,
        subject: &str,
        rules: SegmentRules,
    ) -> Result<Vec<Sequence>, DataError>;

    /// The files a recording is read from (for the fingerprint): by default every file under it.
    fn files(&self, recording: &Recording) -> Vec<PathBuf> {
        super::files::files_under(&recording.path)
    }

    /// Files of the dataset beside its recordings that change what it gives (split or
    /// placement lists), for the fingerprint.
    fn dataset_files(&self, _root: &Path) -> Vec<PathBuf> {
        Vec::new()
    }
}

/// The formats that store recordings on disk, in the order `data inspect` tries them.
pub const FILE_FORMATS: [&dyn FileFormat; 5] = [
    &ronin::FORMAT,
    &ridi::FORMAT,
    &asl::FORMAT,
    &oxiod::FORMAT,
    &idol::FORMAT,
];

/// Where a dataset's sequences come from.
#[derive(Clone, Copy)]
pub enum Source {
    /// Generated from `dataset.*` and the seed (`data::synthetic`); no files.
    Synthetic,
    /// Recordings on disk in a published layout.
    Files(&'static dyn FileFormat),
}

/// The source a `dataset.format` names.
pub fn source(format: DatasetFormat) -> Source {
    match FILE_FORMATS.into_iter().find(|f| f.format() == format) {
        Some(file_format) => Source::Files(file_format),
        None => Source::Synthetic,
    }
}

/// The last component of a path, as text.
pub(crate) fn file_name(path: &Path) -> String {
    path.file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_string()
}

/// The sub-folders of `root` that are recordings of a folder-per-sequence format, sorted.
pub(crate) fn sequence_folders(
    root: &Path,
    is_recording: impl Fn(&Path) -> bool,
) -> Result<Vec<PathBuf>, DataError> {
    let entries = std::fs::read_dir(root)
        .map_err(|e| DataError::new(root, "dataset.root", format!("failed to list: {e}")))?;
    let mut folders: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_recording(p))
        .collect();
    folders.sort();
    Ok(folders)
}

/// `path` as a recording named after its last component.
pub(crate) fn named_after_file(path: &Path) -> Recording {
    Recording {
        path: path.to_path_buf(),
        name: file_name(path),
        attachment: None,
    }
}
