//! Decoded datasets, cached so that a sweep decodes each dataset once.
//!
//! The key is a hash of the dataset's fingerprint (its files' paths, sizes and ends; see
//! [`super::source::fingerprint`]) and of every dataset setting that changes what decoding gives
//! (format, root, subject pattern, gap rules, unseen subjects, the synthetic generator's
//! parameters), plus this module's format version. Two layers:
//!
//! - in memory, shared by the runs of one process while any of them holds the dataset (weak
//!   references, so memory is given back when the last run using it ends);
//! - on disk, one file per key, for runs in other processes (subprocess and Slurm executors) and
//!   later sweeps. A file is written to a temporary name and renamed, ends with a hash of its
//!   contents, and is ignored (and rewritten) if it does not verify: a crash or a corrupt file
//!   never yields a partial dataset. Nothing is cached for a dataset that fails validation.
//!
//! Preprocessing (orientation source, frame rotation, windows) is not cached: it depends on the
//! run's preprocess settings and costs a fraction of decoding (see the benchmark suite).

use super::Sequence;
use super::source::{self, LoadedDataset};
use super::validate::DataError;
use crate::spec::DatasetSpec;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};

/// Bumped whenever the file layout or a loader's output changes.
const FORMAT_VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"CTINSEQ\0";

/// A cache of decoded datasets; `folder: None` keeps only the in-memory layer.
#[derive(Debug, Default)]
pub struct DatasetCache {
    folder: Option<PathBuf>,
    live: Mutex<HashMap<String, Weak<LoadedDataset>>>,
}

/// Where a dataset came from, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CacheOutcome {
    Memory,
    Disk,
    Decoded,
}

impl DatasetCache {
    pub fn new(folder: Option<PathBuf>) -> Self {
        DatasetCache {
            folder,
            live: Mutex::default(),
        }
    }

    /// The folder of the on-disk layer, if any.
    pub fn folder(&self) -> Option<&Path> {
        self.folder.as_deref()
    }

    /// The dataset `spec` names: from memory, from disk, or decoded (and then stored).
    pub fn load(
        &self,
        spec: &DatasetSpec,
    ) -> Result<(Arc<LoadedDataset>, CacheOutcome), DataError> {
        let key = key(spec)?;
        if let Some(live) = self.lock().get(&key).and_then(Weak::upgrade) {
            return Ok((live, CacheOutcome::Memory));
        }
        let file = self.folder.as_ref().map(|f| f.join(format!("{key}.bin")));
        let from_disk = file.as_deref().and_then(|f| read(f).ok());
        let (dataset, outcome) = match from_disk {
            Some(dataset) => (dataset, CacheOutcome::Disk),
            None => {
                let dataset = source::load(spec)?;
                if let Some(file) = &file {
                    // A cache that cannot be written is slower, not wrong: the run goes on.
                    let _ = write(file, &dataset);
                }
                (dataset, CacheOutcome::Decoded)
            }
        };
        let dataset = Arc::new(dataset);
        let mut live = self.lock();
        // Another run may have decoded it meanwhile; keep one copy in memory.
        if let Some(existing) = live.get(&key).and_then(Weak::upgrade) {
            return Ok((existing, outcome));
        }
        live.retain(|_, weak| weak.strong_count() > 0);
        live.insert(key, Arc::downgrade(&dataset));
        Ok((dataset, outcome))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Weak<LoadedDataset>>> {
        self.live.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The cache key of a dataset spec (see the module docs). Reads the files' fingerprint.
pub fn key(spec: &DatasetSpec) -> Result<String, DataError> {
    let fingerprint = match (&spec.root, source::source(spec.format)) {
        (Some(root), source::Source::Files(_)) => {
            source::fingerprint(Path::new(root), spec.format)?
        }
        _ => String::new(),
    };
    // The manifest's name is left out: its settings are already expanded into the spec.
    let decoding = DatasetSpec {
        manifest: None,
        ..spec.clone()
    };
    let mut hasher = blake3::Hasher::new();
    hasher.update(&FORMAT_VERSION.to_le_bytes());
    hasher.update(fingerprint.as_bytes());
    hasher.update(
        serde_json::to_string(&decoding)
            .expect("a spec serialises")
            .as_bytes(),
    );
    Ok(hasher.finalize().to_hex()[..24].to_string())
}

/// What the header of a cache file says about each sequence.
#[derive(serde::Serialize, serde::Deserialize)]
struct Header {
    seen_subjects: Vec<String>,
    sequences: Vec<SequenceHeader>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct SequenceHeader {
    name: String,
    subject: String,
    attachment: String,
    samples: usize,
    has_device: bool,
}

/// Writes a dataset: magic, header length, JSON header, the f64 arrays of every sequence, and a
/// blake3 hash of all that. Atomically: a temporary file renamed over the old one.
pub fn write(file: &Path, dataset: &LoadedDataset) -> std::io::Result<()> {
    let header = Header {
        seen_subjects: dataset.seen_subjects.clone(),
        sequences: dataset
            .sequences
            .iter()
            .map(|s| SequenceHeader {
                name: s.name.clone(),
                subject: s.subject.clone(),
                attachment: s.attachment.clone(),
                samples: s.len(),
                has_device: s.orientation_device.is_some(),
            })
            .collect(),
    };
    let header = serde_json::to_vec(&header).map_err(std::io::Error::other)?;
    let mut bytes = Vec::new();
    let mut put = |values: &mut dyn Iterator<Item = f64>| {
        for v in values {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    };
    for s in &dataset.sequences {
        put(&mut s.times.iter().copied());
        put(&mut s.gyro.iter().flat_map(|v| [v.x, v.y, v.z]));
        put(&mut s.acc.iter().flat_map(|v| [v.x, v.y, v.z]));
        put(&mut s.orientation_truth.iter().flat_map(quaternion_parts));
        if let Some(device) = &s.orientation_device {
            put(&mut device.iter().flat_map(quaternion_parts));
        }
        put(&mut s.position.iter().flat_map(|v| [v.x, v.y, v.z]));
    }
    let sealed = crate::fsio::sealed::seal(MAGIC, &header, &bytes);
    crate::fsio::atomic::write_atomic(file, &sealed)
        .map_err(|e| std::io::Error::other(e.to_string()))
}

fn quaternion_parts(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Why a cache file was not used (it is then decoded afresh from the dataset).
#[derive(Debug, thiserror::Error)]
pub enum CacheFileError {
    #[error(transparent)]
    Read(#[from] std::io::Error),
    #[error(transparent)]
    Sealed(#[from] crate::fsio::sealed::SealError),
    #[error(transparent)]
    Header(#[from] serde_json::Error),
    #[error("fewer values than the header says")]
    TooFewValues,
    #[error("more values than the header says")]
    TooManyValues,
}

/// Reads a cache file; any mismatch (magic, hash, lengths) is an error, never a partial dataset.
pub fn read(file: &Path) -> Result<LoadedDataset, CacheFileError> {
    let bytes = std::fs::read(file)?;
    let (header, payload) = crate::fsio::sealed::open(&bytes, MAGIC)?;
    let header: Header = serde_json::from_slice(header)?;
    let mut values = payload
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")));
    let mut take = |n: usize| -> Result<Vec<f64>, CacheFileError> {
        let taken: Vec<f64> = values.by_ref().take(n).collect();
        if taken.len() == n {
            Ok(taken)
        } else {
            Err(CacheFileError::TooFewValues)
        }
    };
    let vectors = |flat: Vec<f64>| -> Vec<Vector3<f64>> {
        flat.chunks_exact(3)
            .map(|c| Vector3::new(c[0], c[1], c[2]))
            .collect()
    };
    let quaternions = |flat: Vec<f64>| -> Vec<UnitQuaternion<f64>> {
        flat.chunks_exact(4)
            .map(|c| {
                UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c[0], c[1], c[2], c[3]))
            })
            .collect()
    };
    let mut sequences = Vec::with_capacity(header.sequences.len());
    for h in header.sequences {
        let n = h.samples;
        let times = take(n)?;
        let gyro = vectors(take(3 * n)?);
        let acc = vectors(take(3 * n)?);
        let orientation_truth = quaternions(take(4 * n)?);
        let orientation_device = if h.has_device {
            Some(quaternions(take(4 * n)?))
        } else {
            None
        };
        let position = vectors(take(3 * n)?);
        sequences.push(Sequence {
            name: h.name,
            subject: h.subject,
            attachment: h.attachment,
            times,
            gyro,
            acc,
            orientation_truth,
            orientation_device,
            position,
        });
    }
    if values.next().is_some() {
        return Err(CacheFileError::TooManyValues);
    }
    Ok(LoadedDataset {
        sequences,
        seen_subjects: header.seen_subjects,
    })
}

/// The default on-disk cache folder: `$XDG_CACHE_HOME/ctin-exp/datasets`, else
/// `$HOME/.cache/ctin-exp/datasets`; `None` if neither is set.
pub fn default_folder() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|v| !v.is_empty())
                .map(|h| PathBuf::from(h).join(".cache"))
        })?;
    Some(base.join("ctin-exp").join("datasets"))
}
