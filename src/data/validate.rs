//! Checks every loaded sequence must pass before it is used; each refusal names the file, the
//! field and what was expected.

use super::Sequence;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// A dataset file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {field}: {message}", file.display())]
pub struct DataError {
    pub file: PathBuf,
    /// The column, dataset or key concerned (e.g. `synced/acce`, `timestamp`).
    pub field: String,
    pub message: String,
}

impl DataError {
    pub fn new(file: &Path, field: impl Into<String>, message: impl Into<String>) -> Self {
        DataError {
            file: file.to_path_buf(),
            field: field.into(),
            message: message.into(),
        }
    }
}

/// A timestamp as a file holds it: integer nanoseconds (TUM-VI / ASL) or a float.
pub trait Stamp: Copy + PartialOrd + std::fmt::Display {
    fn is_finite(self) -> bool;
}

impl Stamp for f64 {
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

impl Stamp for i64 {
    fn is_finite(self) -> bool {
        true
    }
}

/// Timestamps strictly increasing and finite; `field` names the column in errors. The loaders
/// check the values as the file wrote them, before any shift to the first sample or change of
/// unit, so an error quotes the file's own numbers (`1403715276262142976`, not the
/// `2.5029860000000004` of their difference in seconds).
pub fn check_times<T: Stamp>(file: &Path, field: &str, times: &[T]) -> Result<(), DataError> {
    if times.len() < 2 {
        return Err(DataError::new(
            file,
            field,
            format!("expected at least 2 samples, found {}", times.len()),
        ));
    }
    for (i, pair) in times.windows(2).enumerate() {
        if !pair[0].is_finite() || !pair[1].is_finite() {
            return Err(DataError::new(
                file,
                field,
                format!("row {}: timestamp is not finite", i + 1),
            ));
        }
        if pair[1] <= pair[0] {
            let kind = if pair[1] == pair[0] {
                "duplicate"
            } else {
                "decreasing"
            };
            return Err(DataError::new(
                file,
                field,
                format!(
                    "row {}: {kind} timestamp ({} after {}); expected strictly increasing times",
                    i + 2,
                    pair[1],
                    pair[0]
                ),
            ));
        }
    }
    Ok(())
}

/// All components finite.
pub fn check_finite(file: &Path, field: &str, values: &[Vector3<f64>]) -> Result<(), DataError> {
    match values.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
        Some(row) => Err(DataError::new(
            file,
            field,
            format!("row {}: value is NaN or infinite", row + 1),
        )),
        None => Ok(()),
    }
}

/// No phone or body IMU measures more than this specific force (their ranges end at ±16 g).
pub const MAX_ACCELERATION: f64 = 1000.0;
/// Nor this angular rate (gyro ranges end at ±2000 °/s ≈ 35 rad/s).
pub const MAX_ANGULAR_RATE: f64 = 100.0;

/// Each sample's components at most `max` in size (a corrupt or mis-scaled value otherwise).
pub fn check_magnitude(
    file: &Path,
    field: &str,
    values: &[Vector3<f64>],
    max: f64,
    unit: &str,
) -> Result<(), DataError> {
    // The largest component, not the norm: the norm of a 1e300 reading overflows to inf.
    match values.iter().position(|v| v.amax() > max) {
        Some(row) => Err(DataError::new(
            file,
            field,
            format!(
                "row {}: a component of {:e} {unit}; expected at most {max} {unit} (a sensor's range)",
                row + 1,
                values[row].amax()
            ),
        )),
        None => Ok(()),
    }
}

/// Specific force in m/s²: its mean magnitude must be near gravity, not near 1 (data in g).
pub fn check_acceleration_units(
    file: &Path,
    field: &str,
    acc: &[Vector3<f64>],
) -> Result<(), DataError> {
    check_finite(file, field, acc)?;
    check_magnitude(file, field, acc, MAX_ACCELERATION, "m/s²")?;
    let mean = acc.iter().map(|a| a.norm()).sum::<f64>() / acc.len().max(1) as f64;
    if (0.5..2.0).contains(&mean) {
        return Err(DataError::new(
            file,
            field,
            format!(
                "mean |a| is {mean:.3}: the acceleration looks like it is in g; expected m/s² (≈ 9.8 at rest)"
            ),
        ));
    }
    if !(5.0..20.0).contains(&mean) {
        return Err(DataError::new(
            file,
            field,
            format!(
                "mean |a| is {mean:.3} m/s²; expected specific force including gravity (≈ 9.8 m/s²)"
            ),
        ));
    }
    Ok(())
}

/// Quaternion rows `[a, b, c, d]` of unit norm; `order` names the expected component order.
pub fn check_quaternions(
    file: &Path,
    field: &str,
    order: &str,
    rows: &[[f64; 4]],
) -> Result<(), DataError> {
    for (i, q) in rows.iter().enumerate() {
        let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-2 {
            return Err(DataError::new(
                file,
                field,
                format!(
                    "row {}: quaternion norm is {norm:.4}; expected unit quaternions ({order})",
                    i + 1
                ),
            ));
        }
    }
    Ok(())
}

/// Rotating the specific force into the navigation frame must put gravity along +Z on average:
/// if it does not, the quaternions are in another component order (or rotate the other way).
pub fn check_gravity_alignment(
    file: &Path,
    field: &str,
    order: &str,
    orientation: &[UnitQuaternion<f64>],
    acc: &[Vector3<f64>],
) -> Result<(), DataError> {
    let mean = orientation
        .iter()
        .zip(acc)
        .map(|(q, a)| (q * a).z / a.norm().max(1e-9))
        .sum::<f64>()
        / acc.len().max(1) as f64;
    if mean < 0.8 {
        return Err(DataError::new(
            file,
            field,
            format!(
                "rotating the accelerometer by this orientation puts gravity at cos = {mean:.2} from +Z; \
                 expected body-to-world quaternions in {order} order"
            ),
        ));
    }
    Ok(())
}

/// A full sequence: lengths agree, IMU finite, positions finite, orientations consistent with
/// gravity.
/// Where a sequence's orientations were read from, so that errors name that file and field.
#[derive(Debug, Clone, Copy)]
pub struct OrientationOrigin<'a> {
    pub file: &'a Path,
    /// Field of the ground-truth orientation, e.g. `pose/tango_ori`.
    pub truth: &'a str,
    /// Field of the device estimate, e.g. `synced/game_rv` (unused where there is none).
    pub device: &'a str,
    /// The quaternion component order the file stores, for the message if the check fails.
    pub order: &'a str,
}

pub fn check_sequence(
    file: &Path,
    sequence: &Sequence,
    origin: OrientationOrigin,
) -> Result<(), DataError> {
    let n = sequence.len();
    let lengths = [
        ("gyro", sequence.gyro.len()),
        ("acc", sequence.acc.len()),
        ("orientation", sequence.orientation_truth.len()),
        ("position", sequence.position.len()),
    ];
    for (field, len) in lengths {
        if len != n {
            return Err(DataError::new(
                file,
                field,
                format!("{len} rows but {n} timestamps; expected one per timestamp"),
            ));
        }
    }
    check_times(file, "time", &sequence.times)?;
    check_finite(file, "gyro", &sequence.gyro)?;
    check_magnitude(file, "gyro", &sequence.gyro, MAX_ANGULAR_RATE, "rad/s")?;
    check_acceleration_units(file, "acc", &sequence.acc)?;
    check_finite(file, "position", &sequence.position)?;
    let order = origin.order;
    check_gravity_alignment(
        origin.file,
        origin.truth,
        order,
        &sequence.orientation_truth,
        &sequence.acc,
    )?;
    if let Some(device) = &sequence.orientation_device {
        check_gravity_alignment(origin.file, origin.device, order, device, &sequence.acc)?;
    }
    Ok(())
}

/// `[w, x, y, z]` as a unit quaternion (normalised: the files store 6–10 digits).
pub fn quaternion_wxyz(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}
