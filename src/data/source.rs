//! Loading a run's dataset, whatever its format: the synthetic generator or a folder of
//! recordings in a published layout. Also the dataset fingerprint that RunIds include, so that
//! changed files are never mistaken for the ones a result was computed from.

use super::validate::DataError;
use super::{Sequence, asl, ridi, ronin, synthetic};
use crate::spec::{DatasetFormat, DatasetSpec};
use std::path::{Path, PathBuf};

/// The sequences of a dataset and which subjects are "seen" (trained on).
#[derive(Debug, Clone)]
pub struct LoadedDataset {
    pub sequences: Vec<Sequence>,
    pub seen_subjects: Vec<String>,
}

/// Loads every sequence of the dataset a spec names, validated.
pub fn load(spec: &DatasetSpec) -> Result<LoadedDataset, DataError> {
    if spec.format == DatasetFormat::Synthetic {
        let seen_subjects = synthetic::subjects(spec)
            .into_iter()
            .take(spec.seen_subjects)
            .map(|s| s.name)
            .collect();
        return Ok(LoadedDataset {
            sequences: synthetic::generate(spec),
            seen_subjects,
        });
    }
    let root = PathBuf::from(
        spec.root
            .as_deref()
            .expect("file formats have a root (validated)"),
    );
    let pattern = spec
        .subject_pattern
        .as_deref()
        .unwrap_or(spec.format.default_subject_pattern());
    let pattern = regex::Regex::new(pattern).expect("validated at plan time");
    let rules = asl::SegmentRules {
        max_gap_s: spec.max_gap_s,
        min_segment_s: spec.min_segment_s,
    };
    let mut sequences = Vec::new();
    for folder in sequence_folders(&root, spec.format)? {
        let name = folder
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        let subject = match pattern.captures(&name).and_then(|c| c.get(1)) {
            Some(m) => m.as_str().to_string(),
            None => {
                return Err(DataError::new(
                    &folder,
                    "dataset.subject_pattern",
                    format!("folder name {name:?} does not match {:?}", pattern.as_str()),
                ));
            }
        };
        match spec.format {
            DatasetFormat::Ronin => sequences.push(ronin::load(&folder, &name, &subject)?),
            DatasetFormat::Ridi => sequences.push(ridi::load(&folder, &name, &subject)?),
            DatasetFormat::Asl => sequences.extend(asl::load(&folder, &name, &subject, rules)?),
            DatasetFormat::Synthetic => unreachable!(),
        }
    }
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
    let seen_subjects = subjects
        .into_iter()
        .filter(|s| !spec.unseen_subjects.contains(s))
        .collect();
    Ok(LoadedDataset {
        sequences,
        seen_subjects,
    })
}

/// The folders under `root` that hold one recording each, sorted by name.
pub fn sequence_folders(root: &Path, format: DatasetFormat) -> Result<Vec<PathBuf>, DataError> {
    let is_sequence = |p: &Path| match format {
        DatasetFormat::Ronin => p.join("data.hdf5").is_file(),
        DatasetFormat::Ridi => ridi::data_file(p).is_file(),
        DatasetFormat::Asl => asl::is_recording(p),
        DatasetFormat::Synthetic => false,
    };
    let entries = std::fs::read_dir(root)
        .map_err(|e| DataError::new(root, "dataset.root", format!("failed to list: {e}")))?;
    let mut folders: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_sequence(p))
        .collect();
    folders.sort();
    if folders.is_empty() {
        let expected = match format {
            DatasetFormat::Ronin => "sub-folders with data.hdf5 and info.json",
            DatasetFormat::Ridi => "sub-folders with processed/data.csv",
            _ => "sub-folders with mav0/imu0/data.csv and mav0/mocap0/data.csv",
        };
        return Err(DataError::new(
            root,
            "dataset.root",
            format!("no sequence found; expected {expected}"),
        ));
    }
    Ok(folders)
}

/// A fingerprint of a file dataset: every file's relative path, size, and the hash of its first
/// and last 64 KiB. It survives copying (unlike modification times) and notices truncation,
/// appends and most edits, without reading gigabytes at every plan.
pub fn fingerprint(root: &Path, format: DatasetFormat) -> Result<String, DataError> {
    let mut hasher = blake3::Hasher::new();
    let mut stack = sequence_folders(root, format)?;
    let mut files = Vec::new();
    while let Some(path) = stack.pop() {
        let entries = std::fs::read_dir(&path)
            .map_err(|e| DataError::new(&path, "dataset.root", format!("failed to list: {e}")))?;
        for entry in entries.filter_map(Result::ok) {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.push(p);
            }
        }
    }
    files.sort();
    for file in files {
        let relative = file.strip_prefix(root).unwrap_or(&file);
        hasher.update(relative.to_string_lossy().as_bytes());
        hash_ends(&file, &mut hasher)
            .map_err(|e| DataError::new(&file, "dataset.root", format!("failed to read: {e}")))?;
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
