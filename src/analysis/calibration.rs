//! The calibration table: how each method's predicted σ describes its velocity errors, per
//! dataset and test group, every seed's test sequences pooled (see `eval::uncertainty` for the
//! statistics and their conventions).

use crate::eval::Calibration;
use crate::store::{RunRecord, RunStatus};
use std::collections::BTreeMap;

/// One method's calibration on one dataset's test group.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationRow {
    pub dataset: String,
    pub group: String,
    pub method: String,
    /// Runs (seeds) and test sequences pooled.
    pub runs: usize,
    pub sequences: usize,
    pub calibration: Calibration,
}

/// The calibration rows of the runs that have one (a loss that trains the covariance head),
/// sorted by dataset, group and method label: runs that completed, or ran out of their time
/// budget and were evaluated at their best epoch (as in the other tables).
pub fn calibration_rows(records: &[RunRecord]) -> Vec<CalibrationRow> {
    // (dataset, group, method) → the runs and the calibrations of their sequences.
    let mut cells: BTreeMap<(String, String, String), (usize, Vec<&Calibration>)> = BTreeMap::new();
    for record in super::cross_dataset::each_evaluation_once(records)
        .into_iter()
        .filter(|r| matches!(r.status, RunStatus::Completed | RunStatus::TimedOut))
        .filter(|r| !super::cross_dataset::is_cross_dataset(r))
    {
        let mut counted = std::collections::BTreeSet::new();
        for sequence in &record.sequences {
            let Some(calibration) = &sequence.calibration else {
                continue;
            };
            let key = (
                super::dataset_label(record),
                sequence.group.name().to_string(),
                super::method_label(record),
            );
            let cell = cells.entry(key.clone()).or_default();
            if counted.insert(key) {
                cell.0 += 1;
            }
            cell.1.push(calibration);
        }
    }
    cells
        .into_iter()
        .filter_map(|((dataset, group, method), (runs, parts))| {
            let sequences = parts.len();
            Some(CalibrationRow {
                dataset,
                group,
                method,
                runs,
                sequences,
                calibration: Calibration::pooled(parts)?,
            })
        })
        .collect()
}
