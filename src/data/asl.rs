//! The ASL layout of TUM-VI and EuRoC: `mav0/imu0/data.csv` (ns, gyro xyz rad/s, acc xyz m/s²)
//! and ground truth in `mav0/mocap0/data.csv` (TUM-VI) or
//! `mav0/state_groundtruth_estimate0/data.csv` (EuRoC): ns, position xyz, quaternion w x y z.
//!
//! Ground truth is interpolated to the IMU timestamps (position linearly, orientation by slerp),
//! but never across a gap longer than `max_gap_s` (motion-capture occlusions): a recording is
//! split at such gaps into segments `<name>_seg<k>`, and segments shorter than `min_segment_s`
//! are dropped. The layout has no device orientation estimate.

use super::Sequence;
use super::formats::{FileFormat, LayoutFacts, Recording};
use super::validate::{
    DataError, OrientationOrigin, check_quaternions, check_sequence, check_times, quaternion_wxyz,
};
use crate::spec::DatasetFormat;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// Rules for turning one recording into sequences.
#[derive(Debug, Clone, Copy)]
pub struct SegmentRules {
    pub max_gap_s: f64,
    pub min_segment_s: f64,
}

/// The ground-truth file of a recording folder, whichever of the two layouts it uses.
pub fn ground_truth_file(folder: &Path) -> Option<PathBuf> {
    [
        "mav0/mocap0/data.csv",
        "mav0/state_groundtruth_estimate0/data.csv",
    ]
    .iter()
    .map(|p| folder.join(p))
    .find(|p| p.is_file())
}

/// True for a folder in this layout.
pub fn is_recording(folder: &Path) -> bool {
    folder.join("mav0/imu0/data.csv").is_file() && ground_truth_file(folder).is_some()
}

/// Reads numeric CSV rows with at least `columns` columns (header lines start with `#` or are
/// not numeric); `what` names the columns in errors.
fn read_rows(file: &Path, columns: usize, what: &str) -> Result<Vec<(i64, Vec<f64>)>, DataError> {
    let mut reader = super::files::headerless_csv(file, Some(b'#'), what)?;
    let mut rows = Vec::new();
    for (index, record) in reader.records().enumerate() {
        let line = index + 2; // after the header line
        let record = record.map_err(|e| DataError::new(file, what, format!("line {line}: {e}")))?;
        if record.len() < columns {
            return Err(DataError::new(
                file,
                what,
                format!(
                    "line {line}: {} columns; expected {columns} ({what})",
                    record.len()
                ),
            ));
        }
        let stamp: i64 = record[0].parse().map_err(|_| {
            DataError::new(
                file,
                "timestamp",
                format!(
                    "line {line}: {:?} is not an integer nanosecond timestamp",
                    &record[0]
                ),
            )
        })?;
        let mut values = Vec::with_capacity(columns - 1);
        for c in 1..columns {
            let value: f64 = record[c].parse().map_err(|_| {
                DataError::new(
                    file,
                    what,
                    format!(
                        "line {line}, column {}: {:?} is not a number",
                        c + 1,
                        &record[c]
                    ),
                )
            })?;
            values.push(value);
        }
        rows.push((stamp, values));
    }
    if rows.is_empty() {
        return Err(DataError::new(
            file,
            what,
            "no data rows; expected a header and one row per sample",
        ));
    }
    Ok(rows)
}

/// Loads one recording folder into its segments. `name` names the sequences, `subject` their
/// carrier.
///
/// (Long: reads the recording's CSV files one by one, each with its checks and the error that
/// names it, then segments at gaps.)
pub fn load(
    folder: &Path,
    name: &str,
    subject: &str,
    rules: SegmentRules,
) -> Result<Vec<Sequence>, DataError> {
    let imu_file = folder.join("mav0/imu0/data.csv");
    let gt_file = ground_truth_file(folder).ok_or_else(|| {
        DataError::new(
            folder,
            "ground truth",
            "expected mav0/mocap0/data.csv or mav0/state_groundtruth_estimate0/data.csv",
        )
    })?;
    let imu = read_rows(&imu_file, 7, "timestamp, gyro xyz, acc xyz")?;
    let gt = read_rows(&gt_file, 8, "timestamp, position xyz, quaternion wxyz")?;

    let stamps = |rows: &[(i64, Vec<f64>)]| -> Vec<i64> { rows.iter().map(|(s, _)| *s).collect() };
    check_times(&imu_file, "timestamp", &stamps(&imu))?;
    check_times(&gt_file, "timestamp", &stamps(&gt))?;
    // Seconds relative to the first IMU sample: nanosecond epochs do not fit an f64 exactly.
    let t0 = imu[0].0;
    let seconds = |stamp: i64| (stamp - t0) as f64 * 1e-9;
    let imu_times: Vec<f64> = imu.iter().map(|(s, _)| seconds(*s)).collect();
    let gt_times: Vec<f64> = gt.iter().map(|(s, _)| seconds(*s)).collect();
    let quaternions: Vec<[f64; 4]> = gt.iter().map(|(_, v)| [v[3], v[4], v[5], v[6]]).collect();
    check_quaternions(&gt_file, "quaternion", "w, x, y, z", &quaternions)?;
    let gt_position: Vec<Vector3<f64>> = gt
        .iter()
        .map(|(_, v)| Vector3::new(v[0], v[1], v[2]))
        .collect();
    let gt_orientation: Vec<UnitQuaternion<f64>> =
        quaternions.iter().map(|q| quaternion_wxyz(*q)).collect();

    // For each IMU sample, the interpolated ground truth, or None inside a gap / outside coverage.
    let mut k = 0usize;
    let interpolated: Vec<Option<(Vector3<f64>, UnitQuaternion<f64>)>> = imu_times
        .iter()
        .map(|&t| {
            while k + 1 < gt_times.len() && gt_times[k + 1] <= t {
                k += 1;
            }
            if t < gt_times[0] || k + 1 >= gt_times.len() {
                return None;
            }
            let (a, b) = (gt_times[k], gt_times[k + 1]);
            if b - a > rules.max_gap_s {
                return None;
            }
            let f = (t - a) / (b - a);
            let position = gt_position[k].lerp(&gt_position[k + 1], f);
            let orientation = gt_orientation[k].slerp(&gt_orientation[k + 1], f);
            Some((position, orientation))
        })
        .collect();

    let mut sequences = Vec::new();
    let mut start = 0;
    while start < imu_times.len() {
        if interpolated[start].is_none() {
            start += 1;
            continue;
        }
        let mut end = start;
        while end < imu_times.len() && interpolated[end].is_some() {
            end += 1;
        }
        if imu_times[end - 1] - imu_times[start] >= rules.min_segment_s {
            let range = start..end;
            let (position, orientation): (Vec<_>, Vec<_>) = interpolated[range.clone()]
                .iter()
                .map(|x| x.expect("valid"))
                .unzip();
            let sequence = Sequence {
                name: format!("{name}_seg{}", sequences.len()),
                subject: subject.to_string(),
                attachment: "unknown".into(),
                times: imu_times[range.clone()].to_vec(),
                gyro: imu[range.clone()]
                    .iter()
                    .map(|(_, v)| Vector3::new(v[0], v[1], v[2]))
                    .collect(),
                acc: imu[range]
                    .iter()
                    .map(|(_, v)| Vector3::new(v[3], v[4], v[5]))
                    .collect(),
                orientation_truth: orientation,
                orientation_device: None,
                position,
            };
            let origin = OrientationOrigin {
                file: &gt_file,
                truth: "quaternion",
                device: "",
                order: "w, x, y, z",
            };
            check_sequence(&imu_file, &sequence, origin)?;
            sequences.push(sequence);
        }
        start = end;
    }
    if sequences.is_empty() {
        return Err(DataError::new(
            &gt_file,
            "timestamp",
            format!(
                "no stretch of at least {} s with ground truth (gaps over {} s split a recording)",
                rules.min_segment_s, rules.max_gap_s
            ),
        ));
    }
    Ok(sequences)
}

/// The ASL layout (see `data::formats`).
pub const FORMAT: Asl = Asl;

/// ASL (TUM-VI, EuRoC): one folder per recording with `mav0/imu0/data.csv` and
/// `mav0/mocap0/data.csv` or `mav0/state_groundtruth_estimate0/data.csv`.
pub struct Asl;

impl FileFormat for Asl {
    fn facts(&self) -> LayoutFacts {
        LayoutFacts {
            format: DatasetFormat::Asl,
            layout: "sub-folders with mav0/imu0/data.csv and mav0/mocap0/data.csv",
            ground_truth: "mav0 motion capture / state estimate",
            // ASL folders are named `dataset-<subject>_...`.
            default_subject_pattern: "^(?:dataset-)?([^_]+)",
        }
    }

    fn is_sequence_folder(&self, folder: &Path) -> bool {
        is_recording(folder)
    }

    fn load(
        &self,
        recording: &Recording,
        subject: &str,
        rules: SegmentRules,
    ) -> Result<Vec<Sequence>, DataError> {
        load(&recording.path, &recording.name, subject, rules)
    }
}
