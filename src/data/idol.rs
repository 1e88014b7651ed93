//! The IDOL layout: Feather (Arrow IPC) files, one sequence each, under
//! `building<N>/<subset>/*.feather`, with columns `timestamp` (s), `iphoneAccX..Z` (g, Core Motion
//! sign: −1 g on Z lying flat), `iphoneGyroX..Z` (rad/s), `iphoneMagX..Z`, `orientW..Z` (ground
//! truth, body → world) and `processedPosX..Z` (m). Columns are found by name; others are ignored.
//!
//! IDOL's world frame is not gravity-aligned. The loader levels it: the mean direction of the
//! specific force rotated into the world frame is "up", and one rotation (about a horizontal axis)
//! turns it onto +Z for orientations and positions alike. Before that it checks that the rotated
//! specific force points one consistent way (it does not if the quaternion order is wrong).

use super::Sequence;
use super::asl::SegmentRules;
use super::formats::{FileFormat, LayoutFacts, Recording};
use super::oxiod::STANDARD_GRAVITY;
use super::validate::{
    DataError, OrientationOrigin, check_quaternions, check_sequence, check_times, quaternion_wxyz,
};
use crate::spec::DatasetFormat;
use nalgebra::{UnitQuaternion, Vector3};
use polars::prelude::*;
use std::path::{Path, PathBuf};

const COLUMNS: [&str; 14] = [
    "timestamp",
    "iphoneAccX",
    "iphoneAccY",
    "iphoneAccZ",
    "iphoneGyroX",
    "iphoneGyroY",
    "iphoneGyroZ",
    "orientW",
    "orientX",
    "orientY",
    "orientZ",
    "processedPosX",
    "processedPosY",
    "processedPosZ",
];

/// Every `*.feather` file under `root` (any depth), sorted.
pub fn recordings(root: &Path) -> Vec<PathBuf> {
    super::files::files_under(root)
        .into_iter()
        .filter(|path| path.extension().is_some_and(|e| e == "feather"))
        .collect()
}

/// The sequence name of a Feather file: its path under `root` without the extension, folders
/// joined by `-` (`building1/known/walk3.feather` → `building1-known-walk3`).
pub fn sequence_name(root: &Path, file: &Path) -> String {
    let relative = file.strip_prefix(root).unwrap_or(file).with_extension("");
    relative
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("-")
}

/// Reads the named columns as f64, refusing a file Arrow cannot decode.
fn read_columns(file: &Path) -> Result<Vec<Vec<f64>>, DataError> {
    let handle = std::fs::File::open(file)
        .map_err(|e| DataError::new(file, "feather", format!("failed to open: {e}")))?;
    // A corrupt file may make the decoder panic rather than return an error; either way it is a
    // refusal of this file, not a crash of the sweep.
    let decoded = super::decoder_panic::catch_quietly(|| IpcReader::new(handle).finish());
    let frame = match decoded {
        Ok(Ok(frame)) => frame,
        Ok(Err(e)) => {
            return Err(DataError::new(
                file,
                "feather",
                format!("not a readable Feather/Arrow IPC file: {e}"),
            ));
        }
        Err(_) => {
            return Err(DataError::new(
                file,
                "feather",
                "corrupt Feather/Arrow IPC file (the decoder failed)",
            ));
        }
    };
    COLUMNS
        .iter()
        .map(|&name| {
            let column = frame.column(name).map_err(|_| {
                DataError::new(
                    file,
                    name,
                    format!("missing column; expected {}", COLUMNS.join(", ")),
                )
            })?;
            let as_f64 = column
                .cast(&DataType::Float64)
                .map_err(|e| DataError::new(file, name, format!("expected numbers ({e})")))?;
            let values = as_f64
                .f64()
                .map_err(|e| DataError::new(file, name, e.to_string()))?;
            values
                .iter()
                .enumerate()
                .map(|(row, v)| {
                    v.ok_or_else(|| {
                        DataError::new(file, name, format!("row {}: missing value", row + 1))
                    })
                })
                .collect()
        })
        .collect()
}

/// Loads one IDOL Feather file.
pub fn load(file: &Path, name: &str, subject: &str) -> Result<Sequence, DataError> {
    let c = read_columns(file)?;
    let n = c[0].len();
    check_times(file, "timestamp", &c[0])?;
    let t0 = c[0].first().copied().unwrap_or(0.0);
    let times: Vec<f64> = c[0].iter().map(|t| t - t0).collect();
    let quaternions: Vec<[f64; 4]> = (0..n)
        .map(|i| [c[7][i], c[8][i], c[9][i], c[10][i]])
        .collect();
    check_quaternions(file, "orientW..orientZ", "w, x, y, z", &quaternions)?;
    let acc: Vec<Vector3<f64>> = (0..n)
        .map(|i| -STANDARD_GRAVITY * Vector3::new(c[1][i], c[2][i], c[3][i]))
        .collect();
    let orientation: Vec<UnitQuaternion<f64>> =
        quaternions.iter().map(|q| quaternion_wxyz(*q)).collect();

    // Level the world frame: the mean rotated specific force is "up".
    let unit_up: Vec<Vector3<f64>> = orientation
        .iter()
        .zip(&acc)
        .map(|(q, a)| (q * a) / a.norm().max(1e-9))
        .collect();
    let mean_up = unit_up.iter().sum::<Vector3<f64>>() / n.max(1) as f64;
    // `is_nan` too: a NaN resultant (NaN in the file) is refused, not let through.
    if mean_up.norm().is_nan() || mean_up.norm() < 0.8 {
        return Err(DataError::new(
            file,
            "orientW..orientZ",
            format!(
                "the accelerometer rotated by these orientations does not point one consistent way \
                 (mean resultant {:.2}); expected body-to-world quaternions in w, x, y, z order",
                mean_up.norm()
            ),
        ));
    }
    let level = UnitQuaternion::rotation_between(&mean_up, &Vector3::z()).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let sequence = Sequence {
        name: name.to_string(),
        subject: subject.to_string(),
        attachment: "handheld".into(),
        times,
        gyro: (0..n)
            .map(|i| Vector3::new(c[4][i], c[5][i], c[6][i]))
            .collect(),
        acc,
        orientation_truth: orientation.iter().map(|q| level * q).collect(),
        orientation_device: None,
        position: (0..n)
            .map(|i| level * Vector3::new(c[11][i], c[12][i], c[13][i]))
            .collect(),
    };
    let origin = OrientationOrigin {
        file,
        truth: "orientW..orientZ",
        device: "",
        order: "w, x, y, z",
    };
    check_sequence(file, &sequence, origin)?;
    Ok(sequence)
}

/// Writes `sequence` as an IDOL Feather file (for fixtures and examples), its world frame turned
/// by `tilt` so that it is not gravity-aligned, as IDOL's is not; the magnetometer as zeros.
pub fn write(
    file: &Path,
    sequence: &Sequence,
    tilt: UnitQuaternion<f64>,
) -> Result<(), WriteError> {
    let n = sequence.len();
    let orientation: Vec<UnitQuaternion<f64>> = sequence
        .orientation_truth
        .iter()
        .map(|q| tilt * q)
        .collect();
    let position: Vec<Vector3<f64>> = sequence.position.iter().map(|p| tilt * p).collect();
    let acc_g = |axis: usize| -> Vec<f64> {
        sequence
            .acc
            .iter()
            .map(|a| -a[axis] / STANDARD_GRAVITY)
            .collect()
    };
    let mut columns: Vec<Column> = vec![
        Column::new("timestamp".into(), sequence.times.clone()),
        Column::new("iphoneAccX".into(), acc_g(0)),
        Column::new("iphoneAccY".into(), acc_g(1)),
        Column::new("iphoneAccZ".into(), acc_g(2)),
    ];
    for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
        let gyro: Vec<f64> = sequence.gyro.iter().map(|w| w[k]).collect();
        columns.push(Column::new(format!("iphoneGyro{axis}").into(), gyro));
    }
    for axis in ["X", "Y", "Z"] {
        columns.push(Column::new(format!("iphoneMag{axis}").into(), vec![0.0; n]));
    }
    for (k, axis) in ["W", "X", "Y", "Z"].iter().enumerate() {
        let values: Vec<f64> = orientation
            .iter()
            .map(|q| [q.w, q.i, q.j, q.k][k])
            .collect();
        columns.push(Column::new(format!("orient{axis}").into(), values));
    }
    for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
        let values: Vec<f64> = position.iter().map(|p| p[k]).collect();
        columns.push(Column::new(format!("processedPos{axis}").into(), values));
    }
    let mut frame = DataFrame::new_infer_height(columns)?;
    if let Some(parent) = file.parent() {
        crate::fsio::modes::create_dir_all(parent)
            .map_err(crate::fsio::io_error("create", parent))?;
    }
    let mut bytes = Vec::new();
    IpcWriter::new(&mut bytes).finish(&mut frame)?;
    Ok(crate::fsio::atomic::write_atomic(file, &bytes)?)
}

/// An IDOL file that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("failed to encode the Feather file: {0}")]
    Encode(#[from] polars::prelude::PolarsError),
    #[error(transparent)]
    File(#[from] crate::fsio::FileError),
}

/// The IDOL layout (see `data::formats`).
pub const FORMAT: Idol = Idol;

/// IDOL: one Feather (Arrow IPC) file per sequence.
pub struct Idol;

impl FileFormat for Idol {
    fn facts(&self) -> LayoutFacts {
        LayoutFacts {
            format: DatasetFormat::Idol,
            layout: "*.feather files (building<N>/<subset>/...)",
            ground_truth: "processedPos (LiDAR SLAM)",
            // IDOL sequences are named `<building>-<subset>-<file>` (the building).
            default_subject_pattern: "^([^-]+)",
        }
    }

    fn recordings(&self, root: &Path) -> Result<Vec<Recording>, DataError> {
        Ok(recordings(root)
            .into_iter()
            .map(|path| Recording {
                name: sequence_name(root, &path),
                attachment: None,
                path,
            })
            .collect())
    }

    fn single_recording(&self, path: &Path) -> Option<Recording> {
        (path.is_file() && path.extension().is_some_and(|e| e == "feather")).then(|| Recording {
            name: sequence_name(path, path),
            attachment: None,
            path: path.to_path_buf(),
        })
    }

    fn load(
        &self,
        recording: &Recording,
        subject: &str,
        _rules: SegmentRules,
    ) -> Result<Vec<Sequence>, DataError> {
        load(&recording.path, &recording.name, subject).map(|s| vec![s])
    }

    fn files(&self, recording: &Recording) -> Vec<PathBuf> {
        vec![recording.path.clone()]
    }
}
