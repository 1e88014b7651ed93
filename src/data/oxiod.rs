//! The OxIOD layout: `<group>/<dataN>/syn/imuK.csv` + `viK.csv`, one sequence per K, synchronised
//! row by row, no header.
//!
//! - `imuK.csv`: time (s), roll, pitch, yaw (rad; Core Motion attitude), rotation rate xyz
//!   (rad/s), gravity xyz (g), user acceleration xyz (g), magnetic field xyz (µT).
//! - `viK.csv`: time, header, translation xyz (m), rotation quaternion **x, y, z, w** (Vicon).
//!
//! Core Motion reports accelerations with the opposite sign of a specific force (a phone lying
//! flat reads gravity = (0, 0, −1) g), so the specific force is −(gravity + user acceleration)·g₀.
//! Its attitude is the rotation Rz(yaw)·Rx(pitch)·Ry(roll) of a gravity-aligned reference frame
//! with an arbitrary heading; it is the device orientation estimate, aligned to the Vicon at the
//! first sample like every device estimate.

use super::Sequence;
use super::asl::SegmentRules;
use super::formats::{FileFormat, LayoutFacts, Recording, named_after_file};
use super::sequence::align_to_truth;
use super::validate::{
    DataError, OrientationOrigin, check_quaternions, check_sequence, check_times, quaternion_wxyz,
};
use crate::spec::DatasetFormat;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// Standard gravity: OxIOD and IDOL store accelerations in g.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Columns of `imuK.csv`.
pub const IMU_COLUMNS: usize = 16;
/// Columns of `viK.csv`.
pub const VI_COLUMNS: usize = 9;

/// The `viK.csv` beside an `imuK.csv`, or `None` if the name is not `imu<K>.csv`.
pub fn vicon_file(imu_file: &Path) -> Option<PathBuf> {
    let name = imu_file.file_name()?.to_str()?;
    let k = name.strip_prefix("imu")?.strip_suffix(".csv")?;
    if k.is_empty() || !k.chars().all(|c| c.is_ascii_digit()) {
        return None;
    }
    Some(imu_file.with_file_name(format!("vi{k}.csv")))
}

/// Every `imuK.csv` under `root` (any depth) whose `viK.csv` exists, sorted.
pub fn recordings(root: &Path) -> Vec<PathBuf> {
    super::files::files_under(root)
        .into_iter()
        .filter(|path| {
            let in_syn = path
                .parent()
                .and_then(Path::file_name)
                .is_some_and(|n| n == "syn");
            in_syn && vicon_file(path).is_some_and(|vi| vi.is_file())
        })
        .collect()
}

/// The sequence name of an `imuK.csv`: the folders between `root` and `syn`, joined by `-`, then
/// `_imuK` (`handheld/data1/syn/imu2.csv` → `handheld-data1_imu2`).
pub fn sequence_name(root: &Path, imu_file: &Path) -> String {
    let relative = imu_file.strip_prefix(root).unwrap_or(imu_file);
    let folders: Vec<String> = relative
        .parent()
        .and_then(Path::parent) // drop `syn`
        .map(|p| {
            p.components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    let stem = imu_file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if folders.is_empty() {
        stem
    } else {
        format!("{}_{stem}", folders.join("-"))
    }
}

/// Reads a header-less CSV of numbers, `columns` per row; `what` names the columns in errors.
fn read_number_rows(file: &Path, columns: usize, what: &str) -> Result<Vec<Vec<f64>>, DataError> {
    let mut reader = super::files::headerless_csv(file, None, what)?;
    let mut rows = Vec::new();
    for (index, record) in reader.records().enumerate() {
        let line = index + 1;
        let record = record.map_err(|e| DataError::new(file, what, format!("line {line}: {e}")))?;
        if record.len() != columns {
            return Err(DataError::new(
                file,
                what,
                format!(
                    "line {line}: {} columns; expected {columns} ({what})",
                    record.len()
                ),
            ));
        }
        let row = record
            .iter()
            .enumerate()
            .map(|(c, text)| {
                text.parse::<f64>().map_err(|_| {
                    DataError::new(
                        file,
                        what,
                        format!("line {line}, column {}: {text:?} is not a number", c + 1),
                    )
                })
            })
            .collect::<Result<Vec<f64>, _>>()?;
        rows.push(row);
    }
    if rows.len() < 2 {
        return Err(DataError::new(
            file,
            what,
            format!(
                "{} data rows; expected one row per sample (no header)",
                rows.len()
            ),
        ));
    }
    Ok(rows)
}

/// Core Motion attitude angles as a body → reference rotation: Rz(yaw)·Rx(pitch)·Ry(roll).
pub fn attitude(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), pitch);
    let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), roll);
    UnitQuaternion::from_rotation_matrix(&(rz * rx * ry))
}

/// The inverse of [`attitude`]: (roll, pitch, yaw).
pub fn attitude_angles(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    let r: Matrix3<f64> = *q.to_rotation_matrix().matrix();
    let pitch = r[(2, 1)].clamp(-1.0, 1.0).asin();
    let roll = (-r[(2, 0)]).atan2(r[(2, 2)]);
    let yaw = (-r[(0, 1)]).atan2(r[(1, 1)]);
    (roll, pitch, yaw)
}

/// Loads the sequence of one `imuK.csv` (and its `viK.csv`).
pub fn load(
    imu_file: &Path,
    name: &str,
    subject: &str,
    attachment: &str,
) -> Result<Sequence, DataError> {
    let vi_file = vicon_file(imu_file).ok_or_else(|| {
        DataError::new(
            imu_file,
            "file name",
            "expected imu<K>.csv beside vi<K>.csv",
        )
    })?;
    let imu = read_number_rows(
        imu_file,
        IMU_COLUMNS,
        "time, roll, pitch, yaw, rotation rate xyz, gravity xyz, user acc xyz, magnetic field xyz",
    )?;
    let vi = read_number_rows(
        &vi_file,
        VI_COLUMNS,
        "time, header, translation xyz, rotation xyzw",
    )?;
    if imu.len() != vi.len() {
        return Err(DataError::new(
            &vi_file,
            "rows",
            format!(
                "{} rows but {} has {}; expected the synchronised (syn/) files, one row per sample in both",
                vi.len(),
                imu_file.display(),
                imu.len()
            ),
        ));
    }
    let raw: Vec<f64> = imu.iter().map(|r| r[0]).collect();
    check_times(imu_file, "time", &raw)?;
    let t0 = imu[0][0];
    let times: Vec<f64> = imu.iter().map(|r| r[0] - t0).collect();
    let quaternions: Vec<[f64; 4]> = vi.iter().map(|r| [r[8], r[5], r[6], r[7]]).collect();
    check_quaternions(&vi_file, "rotation", "x, y, z, w", &quaternions)?;
    let orientation_truth: Vec<UnitQuaternion<f64>> =
        quaternions.iter().map(|q| quaternion_wxyz(*q)).collect();
    let device = imu.iter().map(|r| attitude(r[1], r[2], r[3])).collect();
    let sequence = Sequence {
        name: name.to_string(),
        subject: subject.to_string(),
        attachment: attachment.to_string(),
        times,
        gyro: imu.iter().map(|r| Vector3::new(r[4], r[5], r[6])).collect(),
        acc: imu
            .iter()
            .map(|r| -STANDARD_GRAVITY * Vector3::new(r[7] + r[10], r[8] + r[11], r[9] + r[12]))
            .collect(),
        orientation_device: Some(align_to_truth(orientation_truth[0], device)),
        orientation_truth,
        position: vi.iter().map(|r| Vector3::new(r[2], r[3], r[4])).collect(),
    };
    let origin = OrientationOrigin {
        file: &vi_file,
        truth: "rotation",
        device: "roll, pitch, yaw",
        order: "x, y, z, w",
    };
    check_sequence(imu_file, &sequence, origin)?;
    Ok(sequence)
}

/// Writes `sequence` as `folder/syn/imu1.csv` + `vi1.csv` (for fixtures and examples): the device
/// estimate as attitude angles, the specific force split into gravity and user acceleration in g
/// with Core Motion's sign, the magnetometer as zeros.
pub fn write(folder: &Path, sequence: &Sequence) -> std::io::Result<()> {
    use std::fmt::Write as _;
    let syn = folder.join("syn");
    crate::fsio::modes::create_dir_all(&syn)?;
    let device = sequence
        .orientation_device
        .as_ref()
        .unwrap_or(&sequence.orientation_truth);
    let (mut imu, mut vi) = (String::new(), String::new());
    for (i, attitude) in device.iter().enumerate() {
        let (roll, pitch, yaw) = attitude_angles(attitude);
        // Gravity in the body frame (down, in g) and the rest of the specific force.
        let down = attitude.inverse_transform_vector(&Vector3::new(0.0, 0.0, -1.0));
        let user = -sequence.acc[i] / STANDARD_GRAVITY - down;
        let w = sequence.gyro[i];
        let _ = writeln!(
            imu,
            "{:.6},{roll:.9},{pitch:.9},{yaw:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0",
            sequence.times[i], w.x, w.y, w.z, down.x, down.y, down.z, user.x, user.y, user.z
        );
        let p = sequence.position[i];
        let q = sequence.orientation_truth[i];
        let _ = writeln!(
            vi,
            "{:.6},{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
            sequence.times[i], i, p.x, p.y, p.z, q.i, q.j, q.k, q.w
        );
    }
    let write = |name: &str, text: &str| {
        crate::fsio::atomic::write_atomic(&syn.join(name), text.as_bytes())
            .map_err(std::io::Error::other)
    };
    write("imu1.csv", &imu)?;
    write("vi1.csv", &vi)
}

/// The OxIOD layout (see `data::formats`).
pub const FORMAT: Oxiod = Oxiod;

/// OxIOD: `<group>/<dataN>/syn/imuK.csv` + `viK.csv`, one sequence per K.
pub struct Oxiod;

impl FileFormat for Oxiod {
    fn facts(&self) -> LayoutFacts {
        LayoutFacts {
            format: DatasetFormat::Oxiod,
            layout: "<group>/<dataN>/syn/imuK.csv with viK.csv beside it",
            ground_truth: "vi*.csv (Vicon)",
            // OxIOD sequences are named `<group>-<dataN>_imuK` (the group, or `userN` under `multi
            // users`).
            default_subject_pattern: "^(?:multi users-)?([^-_]+)",
        }
    }

    fn recordings(&self, root: &Path) -> Result<Vec<Recording>, DataError> {
        Ok(recordings(root)
            .into_iter()
            .map(|path| Recording {
                name: sequence_name(root, &path),
                // The top folder says how the device was carried, where the recording is
                // nested under one (`handheld/data1/syn/imu1.csv`).
                attachment: path
                    .strip_prefix(root)
                    .ok()
                    .and_then(|p| p.components().next())
                    .filter(|_| path.parent().and_then(Path::parent) != Some(root))
                    .map(|c| c.as_os_str().to_string_lossy().into_owned()),
                path,
            })
            .collect())
    }

    fn single_recording(&self, path: &Path) -> Option<Recording> {
        (path.is_file() && vicon_file(path).is_some_and(|vi| vi.is_file())).then(|| Recording {
            name: named_after_file(path).name.replace(".csv", ""),
            ..named_after_file(path)
        })
    }

    fn load(
        &self,
        recording: &Recording,
        subject: &str,
        _rules: SegmentRules,
    ) -> Result<Vec<Sequence>, DataError> {
        let attachment = recording.attachment.as_deref().unwrap_or("unknown");
        load(&recording.path, &recording.name, subject, attachment).map(|s| vec![s])
    }

    fn files(&self, recording: &Recording) -> Vec<PathBuf> {
        vec![
            recording.path.clone(),
            vicon_file(&recording.path).unwrap_or_default(),
        ]
    }

    /// OxIOD's own split lists are part of the dataset (`dataset.official_split` reads them).
    fn dataset_files(&self, root: &Path) -> Vec<PathBuf> {
        super::split::oxiod_list_files(root)
            .into_iter()
            .map(|(.., path)| path)
            .collect()
    }
}
