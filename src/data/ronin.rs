//! The RoNIN layout: one folder per sequence with `data.hdf5` and `info.json`
//! (REFERENCE.md §6), read with a pure-Rust HDF5 reader (gzip-compressed datasets included).
//!
//! As RoNIN's own loader does: gyro = `synced/gyro_uncalib` − `imu_init_gyro_bias`;
//! acc = `imu_acce_scale` ∘ (`synced/acce` − `imu_acce_bias`); samples before `start_frame` are
//! dropped; the game rotation vector is aligned to the ground truth at the first sample
//! (its heading starts at an arbitrary zero). Quaternions are stored w, x, y, z.

use super::Sequence;
use super::asl::SegmentRules;
use super::formats::{FileFormat, LayoutFacts, Recording};
use super::sequence::align_to_truth;
use super::validate::{
    DataError, OrientationOrigin, check_quaternions, check_sequence, check_times, quaternion_wxyz,
};
use crate::spec::DatasetFormat;
use nalgebra::Vector3;
use serde::Deserialize;
use std::path::Path;

/// The keys of `info.json` this loader uses (others are ignored: the files carry many more).
#[derive(Debug, Deserialize)]
struct Info {
    imu_init_gyro_bias: [f64; 3],
    imu_acce_bias: [f64; 3],
    imu_acce_scale: [f64; 3],
    #[serde(default)]
    start_frame: usize,
    #[serde(default)]
    device: Option<String>,
}

/// Reads a dataset of `columns` columns (1 for a vector) as rows.
fn read_matrix(
    file: &hdf5_pure::File,
    path: &Path,
    name: &str,
    columns: usize,
) -> Result<Vec<Vec<f64>>, DataError> {
    let dataset = file
        .dataset(name)
        .map_err(|e| DataError::new(path, name, format!("failed to open the dataset: {e}")))?;
    let shape = dataset
        .shape()
        .map_err(|e| DataError::new(path, name, format!("failed to read the shape: {e}")))?;
    let expected_shape = if columns == 1 {
        shape.len() == 1
    } else {
        shape.len() == 2 && shape[1] == columns as u64
    };
    if !expected_shape {
        let expected = if columns == 1 {
            "(N,)".to_string()
        } else {
            format!("(N, {columns})")
        };
        return Err(DataError::new(
            path,
            name,
            format!("shape {shape:?}; expected {expected}"),
        ));
    }
    let values = dataset.read_f64().map_err(|e| {
        DataError::new(
            path,
            name,
            format!("failed to read (truncated or corrupt file?): {e}"),
        )
    })?;
    Ok(values.chunks(columns).map(<[f64]>::to_vec).collect())
}

/// Loads one sequence folder.
///
/// (Long: reads RoNIN's info.json and HDF5 datasets one by one, each with its checks and the error
/// that names it.)
pub fn load(folder: &Path, name: &str, subject: &str) -> Result<Sequence, DataError> {
    let info_path = folder.join("info.json");
    let text = std::fs::read_to_string(&info_path)
        .map_err(|e| DataError::new(&info_path, "info.json", format!("failed to read: {e}")))?;
    let info: Info = serde_json::from_str(&text)
        .map_err(|e| DataError::new(&info_path, "info.json", e.to_string()))?;

    let path = folder.join("data.hdf5");
    let file = hdf5_pure::File::open(&path).map_err(|e| {
        DataError::new(&path, "data.hdf5", format!("not a readable HDF5 file: {e}"))
    })?;
    let time = read_matrix(&file, &path, "synced/time", 1)?;
    let gyro_name = if file.dataset("synced/gyro_uncalib").is_ok() {
        "synced/gyro_uncalib"
    } else {
        "synced/gyro"
    };
    let gyro = read_matrix(&file, &path, gyro_name, 3)?;
    let acce = read_matrix(&file, &path, "synced/acce", 3)?;
    let game_rv = read_matrix(&file, &path, "synced/game_rv", 4)?;
    let position = read_matrix(&file, &path, "pose/tango_pos", 3)?;
    let orientation = read_matrix(&file, &path, "pose/tango_ori", 4)?;

    let n = time.len();
    for (field, len) in [
        (gyro_name, gyro.len()),
        ("synced/acce", acce.len()),
        ("synced/game_rv", game_rv.len()),
        ("pose/tango_pos", position.len()),
        ("pose/tango_ori", orientation.len()),
    ] {
        if len != n {
            return Err(DataError::new(
                &path,
                field,
                format!("{len} rows but synced/time has {n}; expected one row per timestamp"),
            ));
        }
    }
    if info.start_frame + 2 > n {
        return Err(DataError::new(
            &info_path,
            "start_frame",
            format!("{} leaves fewer than 2 of {n} samples", info.start_frame),
        ));
    }
    let keep = info.start_frame..n;
    let quaternions = |rows: &[Vec<f64>]| -> Vec<[f64; 4]> {
        rows[keep.clone()]
            .iter()
            .map(|r| [r[0], r[1], r[2], r[3]])
            .collect()
    };
    let (grv, truth) = (quaternions(&game_rv), quaternions(&orientation));
    check_quaternions(&path, "synced/game_rv", "w, x, y, z", &grv)?;
    check_quaternions(&path, "pose/tango_ori", "w, x, y, z", &truth)?;

    let raw: Vec<f64> = time[keep.clone()].iter().map(|r| r[0]).collect();
    check_times(&path, "synced/time", &raw)?;
    let t0 = time[info.start_frame][0];
    let times: Vec<f64> = raw.iter().map(|t| t - t0).collect();
    let vector = |r: &Vec<f64>| Vector3::new(r[0], r[1], r[2]);
    let gyro_bias = Vector3::from(info.imu_init_gyro_bias);
    let acce_bias = Vector3::from(info.imu_acce_bias);
    let acce_scale = Vector3::from(info.imu_acce_scale);
    let orientation_truth: Vec<_> = truth.iter().map(|q| quaternion_wxyz(*q)).collect();
    let device = align_to_truth(
        orientation_truth[0],
        grv.iter().map(|q| quaternion_wxyz(*q)).collect(),
    );
    let sequence = Sequence {
        name: name.to_string(),
        subject: subject.to_string(),
        attachment: info.device.unwrap_or_else(|| "unknown".into()),
        times,
        gyro: gyro[keep.clone()]
            .iter()
            .map(|r| vector(r) - gyro_bias)
            .collect(),
        acc: acce[keep.clone()]
            .iter()
            .map(|r| acce_scale.component_mul(&(vector(r) - acce_bias)))
            .collect(),
        orientation_truth,
        orientation_device: Some(device),
        position: position[keep].iter().map(vector).collect(),
    };
    let origin = OrientationOrigin {
        file: &path,
        truth: "pose/tango_ori",
        device: "synced/game_rv",
        order: "w, x, y, z",
    };
    check_sequence(&path, &sequence, origin)?;
    Ok(sequence)
}

/// Writes a sequence in the RoNIN layout (`folder/data.hdf5` with gzip-compressed datasets and
/// `folder/info.json` with neutral calibration), as `ctin-exp data synth` does.
pub fn write(folder: &Path, sequence: &Sequence) -> Result<(), DataError> {
    use hdf5_pure::FileBuilder;
    crate::fsio::modes::create_dir_all(folder)
        .map_err(|e| DataError::new(folder, "folder", format!("failed to create: {e}")))?;
    let n = sequence.len() as u64;
    let flat3 = |v: &[Vector3<f64>]| v.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<f64>>();
    let flat4 = |v: &[nalgebra::UnitQuaternion<f64>]| {
        v.iter()
            .flat_map(|q| [q.w, q.i, q.j, q.k])
            .collect::<Vec<f64>>()
    };
    let chunk = n.clamp(1, 1024);
    let mut builder = FileBuilder::new();
    let mut synced = builder.create_group("synced");
    synced
        .create_dataset("time")
        .with_f64_data(&sequence.times)
        .with_shape(&[n])
        .with_chunks(&[chunk])
        .with_deflate(4);
    for (name, values) in [
        ("gyro", flat3(&sequence.gyro)),
        ("gyro_uncalib", flat3(&sequence.gyro)),
        ("acce", flat3(&sequence.acc)),
    ] {
        synced
            .create_dataset(name)
            .with_f64_data(&values)
            .with_shape(&[n, 3])
            .with_chunks(&[chunk, 3])
            .with_deflate(4);
    }
    let device = sequence
        .orientation_device
        .as_deref()
        .unwrap_or(&sequence.orientation_truth);
    synced
        .create_dataset("game_rv")
        .with_f64_data(&flat4(device))
        .with_shape(&[n, 4])
        .with_chunks(&[chunk, 4])
        .with_deflate(4);
    builder.add_group(synced.finish());
    let mut pose = builder.create_group("pose");
    pose.create_dataset("tango_pos")
        .with_f64_data(&flat3(&sequence.position))
        .with_shape(&[n, 3])
        .with_chunks(&[chunk, 3])
        .with_deflate(4);
    pose.create_dataset("tango_ori")
        .with_f64_data(&flat4(&sequence.orientation_truth))
        .with_shape(&[n, 4])
        .with_chunks(&[chunk, 4])
        .with_deflate(4);
    builder.add_group(pose.finish());
    let path = folder.join("data.hdf5");
    let bytes = builder
        .finish()
        .map_err(|e| DataError::new(&path, "data.hdf5", format!("failed to encode: {e}")))?;
    crate::fsio::atomic::write_atomic(&path, &bytes)
        .map_err(|e| DataError::new(&path, "data.hdf5", e.to_string()))?;
    let info = serde_json::json!({
        "source": "ctin-exp synthetic pedestrian source",
        "device": sequence.attachment,
        "imu_init_gyro_bias": [0.0, 0.0, 0.0],
        "imu_acce_bias": [0.0, 0.0, 0.0],
        "imu_acce_scale": [1.0, 1.0, 1.0],
        "start_frame": 0,
        "length": sequence.duration_s(),
    });
    let info_path = folder.join("info.json");
    let text = serde_json::to_vec_pretty(&info).expect("JSON always serialises");
    crate::fsio::atomic::write_atomic(&info_path, &text)
        .map_err(|e| DataError::new(&info_path, "info.json", e.to_string()))
}

/// The RoNIN layout (see `data::formats`).
pub const FORMAT: Ronin = Ronin;

/// RoNIN: one folder per sequence with `data.hdf5` and `info.json`.
pub struct Ronin;

impl FileFormat for Ronin {
    fn facts(&self) -> LayoutFacts {
        LayoutFacts {
            format: DatasetFormat::Ronin,
            layout: "sub-folders with data.hdf5 and info.json",
            ground_truth: "pose/tango_pos in data.hdf5 (Tango / AR device)",
            // RoNIN names sequences `<subject>_<n>`.
            default_subject_pattern: "^(.+)_[^_]+$",
        }
    }

    fn is_sequence_folder(&self, folder: &Path) -> bool {
        folder.join("data.hdf5").is_file()
    }

    fn load(
        &self,
        recording: &Recording,
        subject: &str,
        _rules: SegmentRules,
    ) -> Result<Vec<Sequence>, DataError> {
        load(&recording.path, &recording.name, subject).map(|s| vec![s])
    }
}
