//! Loading a run's dataset, whatever its format: the synthetic generator or a folder of
//! recordings in a published layout. Also the dataset fingerprint that RunIds include, so that
//! changed files are never mistaken for the ones a result was computed from.

pub use super::formats::{FILE_FORMATS, FileFormat, Recording, Source, source};
use super::validate::DataError;
use super::{Sequence, asl, synthetic};
use crate::spec::{DatasetFormat, DatasetSpec};
use std::path::{Path, PathBuf};

/// The sequences of a dataset and which subjects are "seen" (trained on).
#[derive(Debug, Clone)]
pub struct LoadedDataset {
    pub sequences: Vec<Sequence>,
    pub seen_subjects: Vec<String>,
}

/// The recordings under `root` in `format`'s layout, sorted by path: an error naming the root
/// where there are none (or it is missing, or not a folder).
pub fn discover(root: &Path, format: DatasetFormat) -> Result<Vec<Recording>, DataError> {
    recordings_of(root, file_format(root, format)?)
}

/// [`discover`], for a layout already looked up.
fn recordings_of(root: &Path, file_format: &dyn FileFormat) -> Result<Vec<Recording>, DataError> {
    if !root.exists() {
        return Err(DataError::new(
            root,
            "dataset.root",
            "does not exist; expected the dataset's root folder",
        ));
    }
    let recordings = file_format.recordings(root)?;
    if recordings.is_empty() {
        if !root.is_dir() {
            return Err(DataError::new(
                root,
                "dataset.root",
                "not a folder; expected the dataset's root folder",
            ));
        }
        return Err(DataError::new(
            root,
            "dataset.root",
            format!("no sequence found; expected {}", file_format.facts().layout),
        ));
    }
    Ok(recordings)
}

/// The layout of `format`, whose files are under `root`: an error naming the root for the
/// synthetic source, which reads none.
fn file_format(root: &Path, format: DatasetFormat) -> Result<&'static dyn FileFormat, DataError> {
    match source(format) {
        Source::Files(file_format) => Ok(file_format),
        Source::Synthetic => Err(DataError::new(
            root,
            "dataset.root",
            "the synthetic source is generated and reads no files: expected no root",
        )),
    }
}

/// The format and recordings of `path`: one recording (a sequence folder, an OxIOD `imuK.csv`,
/// an IDOL Feather file) or a dataset root. `None` if no format recognises it.
pub fn detect(path: &Path) -> Option<(&'static dyn FileFormat, Vec<Recording>)> {
    if let Some((format, recording)) = FILE_FORMATS
        .into_iter()
        .find_map(|f| f.single_recording(path).map(|r| (f, r)))
    {
        return Some((format, vec![recording]));
    }
    if path.is_file() {
        return None;
    }
    FILE_FORMATS
        .into_iter()
        .find_map(|f| recordings_of(path, f).ok().map(|found| (f, found)))
}

/// The subject of a recording from its name, or `None` if the pattern does not match.
pub fn subject_of(pattern: &regex::Regex, name: &str) -> Option<String> {
    pattern
        .captures(name)
        .and_then(|c| c.get(1))
        .map(|m| m.as_str().to_string())
}

/// Loads every sequence of the dataset a spec names, validated.
pub fn load(spec: &DatasetSpec) -> Result<LoadedDataset, DataError> {
    let Source::Files(format) = source(spec.format) else {
        let seen_subjects = synthetic::subjects(spec)
            .into_iter()
            .take(spec.seen_subjects)
            .map(|s| s.name)
            .collect();
        return Ok(LoadedDataset {
            sequences: synthetic::generate(spec),
            seen_subjects,
        });
    };
    let root = PathBuf::from(
        spec.root
            .as_deref()
            .expect("file formats have a root (validated)"),
    );
    let pattern = spec
        .subject_pattern
        .as_deref()
        .unwrap_or(format.facts().default_subject_pattern);
    let pattern = regex::Regex::new(pattern).expect("validated at plan time");
    let rules = asl::SegmentRules {
        max_gap_s: spec.max_gap_s,
        min_segment_s: spec.min_segment_s,
    };
    let mut sequences = Vec::new();
    for recording in recordings_of(&root, format)? {
        let Some(subject) = subject_of(&pattern, &recording.name) else {
            return Err(DataError::new(
                &recording.path,
                "dataset.subject_pattern",
                format!(
                    "sequence name {:?} does not match {:?}",
                    recording.name,
                    pattern.as_str()
                ),
            ));
        };
        sequences.extend(format.load(&recording, &subject, rules)?);
    }
    check_rate(&root, spec, &sequences)?;
    let mut subjects: Vec<String> = sequences.iter().map(|s| s.subject.clone()).collect();
    subjects.sort();
    subjects.dedup();
    for unseen in &spec.unseen_subjects {
        if !subjects.contains(unseen) {
            return Err(DataError::new(
                &root,
                "dataset.unseen_subjects",
                format!(
                    "no subject {unseen:?}; the subjects are {}",
                    subjects.join(", ")
                ),
            ));
        }
    }
    if let Some(expected) = &spec.expected_subjects {
        let missing: Vec<&String> = expected.iter().filter(|s| !subjects.contains(s)).collect();
        let extra: Vec<&String> = subjects.iter().filter(|s| !expected.contains(s)).collect();
        if !missing.is_empty() || !extra.is_empty() {
            return Err(DataError::new(
                &root,
                "dataset.expected_subjects",
                format!(
                    "the files give subjects {}; expected {} (missing: {missing:?}, unexpected: {extra:?})",
                    subjects.join(", "),
                    expected.join(", ")
                ),
            ));
        }
    }
    let seen_subjects = subjects
        .into_iter()
        .filter(|s| !spec.unseen_subjects.contains(s))
        .collect();
    Ok(LoadedDataset {
        sequences,
        seen_subjects,
    })
}

/// Every sequence's measured rate within 5 % of `dataset.expected_rate_hz`, where set (a
/// manifest states it): rates come from the timestamps, and a mismatch means the wrong files or
/// timestamps in the wrong unit.
fn check_rate(root: &Path, spec: &DatasetSpec, sequences: &[Sequence]) -> Result<(), DataError> {
    let Some(expected) = spec.expected_rate_hz else {
        return Ok(());
    };
    match sequences
        .iter()
        .find(|s| (s.rate_hz() / expected - 1.0).abs() > 0.05)
    {
        Some(s) => Err(DataError::new(
            root,
            "dataset.expected_rate_hz",
            format!(
                "sequence {} is sampled at {:.1} Hz (from its timestamps); expected {expected} Hz",
                s.name,
                s.rate_hz()
            ),
        )),
        None => Ok(()),
    }
}

/// A fingerprint of a file dataset: every file's relative path, size, and the hash of its first
/// and last 64 KiB. It survives copying (unlike modification times) and notices truncation,
/// appends and most edits, without reading gigabytes at every plan.
pub fn fingerprint(root: &Path, format: DatasetFormat) -> Result<String, DataError> {
    let mut hasher = blake3::Hasher::new();
    let format = file_format(root, format)?;
    let recordings = recordings_of(root, format)?;
    let mut files: Vec<PathBuf> = recordings.iter().flat_map(|r| format.files(r)).collect();
    files.extend(format.dataset_files(root));
    files.sort();
    files.dedup();
    for file in files {
        let relative = file.strip_prefix(root).unwrap_or(&file);
        hasher.update(relative.to_string_lossy().as_bytes());
        hash_ends(&file, &mut hasher)
            .map_err(|e| DataError::new(&file, "dataset.root", format!("failed to read: {e}")))?;
    }
    Ok(hasher.finalize().to_hex()[..16].to_string())
}

/// A hash of the RoNIN-style list files in `folder` (those that exist), so that a RunId changes
/// when the split it was trained on does.
pub fn lists_fingerprint(folder: &Path) -> Result<String, DataError> {
    let mut hasher = blake3::Hasher::new();
    for (file, ..) in super::split::LIST_FILES {
        let path = folder.join(file);
        if path.is_file() {
            hasher.update(file.as_bytes());
            hash_ends(&path, &mut hasher).map_err(|e| {
                DataError::new(&path, "dataset.split_lists", format!("failed to read: {e}"))
            })?;
        }
    }
    Ok(hasher.finalize().to_hex()[..16].to_string())
}

/// Feeds a file's length and its first and last 64 KiB to `hasher`.
fn hash_ends(file: &Path, hasher: &mut blake3::Hasher) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    const EDGE: u64 = 64 * 1024;
    let mut handle = std::fs::File::open(file)?;
    let len = handle.metadata()?.len();
    hasher.update(&len.to_le_bytes());
    let mut buffer = Vec::with_capacity(EDGE as usize);
    (&mut handle).take(EDGE).read_to_end(&mut buffer)?;
    hasher.update(&buffer);
    if len > EDGE {
        handle.seek(SeekFrom::Start(len.saturating_sub(EDGE).max(EDGE)))?;
        buffer.clear();
        handle.take(EDGE).read_to_end(&mut buffer)?;
        hasher.update(&buffer);
    }
    Ok(())
}
