//! The RIDI layout: one folder per sequence, `<subject>_<attachment><n>/processed/data.csv`
//! (pandas index column first; `time` in ns; `gyro_*` rad/s; `acce_*` m/s² including gravity;
//! `pos_*` m and `ori_w..z` from Tango, the ground truth; `rv_w..z` the device's rotation vector).
//! Columns are found by name, so extra columns (`linacce_*`, `grav_*`, `magnet_*`) are ignored.

use super::Sequence;
use super::asl::SegmentRules;
use super::formats::{FileFormat, LayoutFacts, Recording, named_after_file, sequence_folders};
use super::sequence::align_to_truth;
use super::validate::{
    DataError, OrientationOrigin, check_quaternions, check_sequence, check_times, quaternion_wxyz,
};
use crate::spec::DatasetFormat;
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

/// The data file of a RIDI sequence folder.
pub fn data_file(folder: &Path) -> PathBuf {
    folder.join("processed/data.csv")
}

const COLUMNS: [&str; 18] = [
    "time", "gyro_x", "gyro_y", "gyro_z", "acce_x", "acce_y", "acce_z", "pos_x", "pos_y", "pos_z",
    "ori_w", "ori_x", "ori_y", "ori_z", "rv_w", "rv_x", "rv_y", "rv_z",
];

/// RIDI's list files in a dataset root (`list_train_publish_v2.txt`, …): `*.txt` files.
pub fn list_files(root: &Path) -> Vec<std::path::PathBuf> {
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "txt"))
        .collect();
    files.sort();
    files
}

/// Each listed sequence's placement from RIDI's list files, lines `name,placement`
/// (`huayi_lopata1,body`); lines without a placement, and unreadable files, give none.
pub fn listed_placements(root: &Path) -> std::collections::BTreeMap<String, String> {
    let mut placements = std::collections::BTreeMap::new();
    for file in list_files(root) {
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        for line in text.lines() {
            if let Some((name, placement)) = line.split_once(',') {
                let (name, placement) = (name.trim(), placement.trim());
                let word =
                    !placement.is_empty() && placement.chars().all(|c| c.is_ascii_alphabetic());
                if !name.is_empty() && word {
                    placements.insert(name.to_string(), placement.to_string());
                }
            }
        }
    }
    placements
}

/// The attachment of a RIDI sequence name: `dan_bag1` → `bag` (RIDI's lists, where the root has
/// them, take precedence: [`listed_placements`]).
pub fn attachment_of(name: &str) -> String {
    let after = name.split_once('_').map(|(_, rest)| rest).unwrap_or("");
    let word: String = after
        .chars()
        .take_while(|c| c.is_ascii_alphabetic())
        .collect();
    if word.is_empty() {
        "unknown".into()
    } else {
        word
    }
}

/// Loads one RIDI sequence folder.
///
/// (Long: reads RIDI's CSV columns one by one, each with its checks and the error that names the
/// column.)
pub fn load(folder: &Path, name: &str, subject: &str) -> Result<Sequence, DataError> {
    let path = data_file(folder);
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(&path)
        .map_err(|e| DataError::new(&path, "data.csv", format!("failed to open: {e}")))?;
    let header = reader
        .headers()
        .map_err(|e| DataError::new(&path, "header", e.to_string()))?
        .clone();
    if header.is_empty() {
        return Err(DataError::new(
            &path,
            "header",
            format!(
                "the file is empty; expected a header ({}) and one row per sample",
                COLUMNS.join(", ")
            ),
        ));
    }
    let mut index = [0usize; COLUMNS.len()];
    for (slot, column) in index.iter_mut().zip(COLUMNS) {
        *slot = header.iter().position(|h| h == column).ok_or_else(|| {
            DataError::new(
                &path,
                column,
                format!(
                    "missing column; expected {} in the header",
                    COLUMNS.join(", ")
                ),
            )
        })?;
    }
    let mut rows: Vec<[f64; COLUMNS.len()]> = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let line = i + 2;
        let record =
            record.map_err(|e| DataError::new(&path, "data.csv", format!("line {line}: {e}")))?;
        let mut row = [0.0; COLUMNS.len()];
        for (k, (&c, column)) in index.iter().zip(COLUMNS).enumerate() {
            let text = record.get(c).unwrap_or("");
            row[k] = text.parse().map_err(|_| {
                DataError::new(
                    &path,
                    column,
                    format!("line {line}: {text:?} is not a number"),
                )
            })?;
        }
        rows.push(row);
    }
    if rows.len() < 2 {
        return Err(DataError::new(&path, "data.csv", "fewer than 2 data rows"));
    }
    let raw: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    check_times(&path, "time", &raw)?;
    let t0 = rows[0][0];
    let times: Vec<f64> = rows.iter().map(|r| (r[0] - t0) * 1e-9).collect();
    let quaternion = |r: &[f64; COLUMNS.len()], at: usize| [r[at], r[at + 1], r[at + 2], r[at + 3]];
    let truth: Vec<[f64; 4]> = rows.iter().map(|r| quaternion(r, 10)).collect();
    let device: Vec<[f64; 4]> = rows.iter().map(|r| quaternion(r, 14)).collect();
    check_quaternions(&path, "ori_w..ori_z", "w, x, y, z", &truth)?;
    check_quaternions(&path, "rv_w..rv_z", "w, x, y, z", &device)?;
    let orientation_truth: Vec<_> = truth.iter().map(|q| quaternion_wxyz(*q)).collect();
    let device = align_to_truth(
        orientation_truth[0],
        device.iter().map(|q| quaternion_wxyz(*q)).collect(),
    );
    let sequence = Sequence {
        name: name.to_string(),
        subject: subject.to_string(),
        attachment: attachment_of(name),
        times,
        gyro: rows
            .iter()
            .map(|r| Vector3::new(r[1], r[2], r[3]))
            .collect(),
        acc: rows
            .iter()
            .map(|r| Vector3::new(r[4], r[5], r[6]))
            .collect(),
        orientation_truth,
        orientation_device: Some(device),
        position: rows
            .iter()
            .map(|r| Vector3::new(r[7], r[8], r[9]))
            .collect(),
    };
    let origin = OrientationOrigin {
        file: &path,
        truth: "ori_w..ori_z",
        device: "rv_w..rv_z",
        order: "w, x, y, z",
    };
    check_sequence(&path, &sequence, origin)?;
    Ok(sequence)
}

/// Writes `sequence` as `folder/processed/data.csv` (for fixtures and benchmarks): the columns
/// this loader reads plus `linacce_*` as zeros, times in ns, the device estimate as `rv_*`.
pub fn write(folder: &Path, sequence: &Sequence) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let path = data_file(folder);
    if let Some(parent) = path.parent() {
        crate::fsio::modes::create_dir_all(parent)?;
    }
    let mut text = String::from(
        ",time,gyro_x,gyro_y,gyro_z,acce_x,acce_y,acce_z,linacce_x,linacce_y,linacce_z,pos_x,pos_y,pos_z,ori_w,ori_x,ori_y,ori_z,rv_w,rv_x,rv_y,rv_z\n",
    );
    let device = sequence
        .orientation_device
        .as_ref()
        .unwrap_or(&sequence.orientation_truth);
    for (i, r) in device.iter().enumerate() {
        let (g, a, p, q) = (
            sequence.gyro[i],
            sequence.acc[i],
            sequence.position[i],
            sequence.orientation_truth[i],
        );
        let nanoseconds = (sequence.times[i] * 1e9).round() as i64;
        let _ = writeln!(
            text,
            "{i},{nanoseconds},{},{},{},{},{},{},0,0,0,{},{},{},{},{},{},{},{},{},{},{}",
            g.x, g.y, g.z, a.x, a.y, a.z, p.x, p.y, p.z, q.w, q.i, q.j, q.k, r.w, r.i, r.j, r.k
        );
    }
    crate::fsio::atomic::write_atomic(&path, text.as_bytes()).map_err(std::io::Error::other)
}

/// The RIDI layout (see `data::formats`).
pub const FORMAT: RidiLayout = RidiLayout;

/// RIDI: one folder per sequence with `processed/data.csv`.
pub struct RidiLayout;

impl FileFormat for RidiLayout {
    fn facts(&self) -> LayoutFacts {
        LayoutFacts {
            format: DatasetFormat::Ridi,
            layout: "sub-folders with processed/data.csv",
            ground_truth: "pos_x..z in processed/data.csv (Tango)",
            // RIDI names sequences `<subject>_<placement><n>`.
            default_subject_pattern: "^([^_]+)_",
        }
    }

    fn is_sequence_folder(&self, folder: &Path) -> bool {
        data_file(folder).is_file()
    }

    fn recordings(&self, root: &Path) -> Result<Vec<Recording>, DataError> {
        let folders = sequence_folders(root, |folder| self.is_sequence_folder(folder))?;
        // RIDI's lists name each sequence's placement (`huayi_lopata1,body`), which its name
        // does not always spell.
        let placements = listed_placements(root);
        Ok(folders
            .iter()
            .map(|folder| {
                let recording = named_after_file(folder);
                Recording {
                    attachment: placements.get(&recording.name).cloned(),
                    ..recording
                }
            })
            .collect())
    }

    fn load(
        &self,
        recording: &Recording,
        subject: &str,
        _rules: SegmentRules,
    ) -> Result<Vec<Sequence>, DataError> {
        let mut sequence = load(&recording.path, &recording.name, subject)?;
        if let Some(placement) = &recording.attachment {
            sequence.attachment = placement.clone();
        }
        Ok(vec![sequence])
    }

    /// RIDI's lists give the placements.
    fn dataset_files(&self, root: &Path) -> Vec<PathBuf> {
        list_files(root)
    }
}
