//! What a run's dataset held, as Table 1 of the report describes it: recorded in every
//! `result.json` from the splits the run actually used, so the report needs neither the files
//! nor a second decoding.

use super::{DatasetSplits, Sequence, TestGroup};
use crate::spec::{DatasetFormat, DatasetSpec, OrientationSource, RunSpec};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// Table 1's columns for the data of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSummary {
    /// The manifest's name (`ronin`, `tumvi`, …), else the format's.
    pub name: String,
    pub format: String,
    /// Median sampling rate over the sequences (Hz).
    pub rate_hz: f64,
    pub subjects: usize,
    pub unseen_subjects: usize,
    pub train_sequences: usize,
    pub val_sequences: usize,
    pub test_seen_sequences: usize,
    pub test_unseen_sequences: usize,
    /// Total duration of every sequence of every split (s).
    pub duration_s: f64,
    /// How the devices were carried, sorted.
    pub attachments: Vec<String>,
    /// Where the ground-truth positions come from.
    pub ground_truth: String,
    /// Orientation used to rotate the IMU (train/val, test).
    pub orientation_train: OrientationSource,
    pub orientation_test: OrientationSource,
}

impl DatasetSummary {
    pub fn sequences(&self) -> usize {
        self.train_sequences
            + self.val_sequences
            + self.test_seen_sequences
            + self.test_unseen_sequences
    }

    /// The summary of the splits a run loaded as `run` describes.
    pub fn of_splits(run: &RunSpec, splits: &DatasetSplits) -> DatasetSummary {
        let spec = &run.dataset;
        let all: Vec<&Sequence> = splits
            .train
            .iter()
            .chain(&splits.val)
            .chain(splits.test.iter().map(|(_, s)| s))
            .collect();
        let subjects: BTreeSet<&str> = all.iter().map(|s| s.subject.as_str()).collect();
        let unseen: BTreeSet<&str> = splits
            .test
            .iter()
            .filter(|(g, _)| *g == TestGroup::Unseen)
            .map(|(_, s)| s.subject.as_str())
            .collect();
        let mut rates: Vec<f64> = all.iter().map(|s| s.rate_hz()).collect();
        rates.sort_by(f64::total_cmp);
        let count = |group| splits.test.iter().filter(|(g, _)| *g == group).count();
        DatasetSummary {
            name: dataset_name(spec),
            format: spec.format.name().to_string(),
            rate_hz: rates.get(rates.len() / 2).copied().unwrap_or(f64::NAN),
            subjects: subjects.len(),
            unseen_subjects: unseen.len(),
            train_sequences: splits.train.len(),
            val_sequences: splits.val.len(),
            test_seen_sequences: count(TestGroup::Seen),
            test_unseen_sequences: count(TestGroup::Unseen),
            duration_s: all.iter().map(|s| s.duration_s()).sum(),
            attachments: all
                .iter()
                .map(|s| s.attachment.clone())
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect(),
            ground_truth: ground_truth_source(spec.format).to_string(),
            orientation_train: run.preprocess.orientation_train,
            orientation_test: run.preprocess.orientation_test,
        }
    }
}

/// The name a dataset goes by in reports: its manifest's, else its format's.
pub fn dataset_name(spec: &DatasetSpec) -> String {
    spec.manifest
        .as_deref()
        .map(|m| {
            // A manifest may be named by path (`datasets/ronin.yaml`): its file stem.
            std::path::Path::new(m)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or(m)
                .to_string()
        })
        .unwrap_or_else(|| spec.format.name().to_string())
}

/// Where each layout's ground-truth positions come from.
pub fn ground_truth_source(format: DatasetFormat) -> &'static str {
    match super::formats::source(format) {
        super::formats::Source::Synthetic => "simulated walk (exact)",
        super::formats::Source::Files(file_format) => file_format.facts().ground_truth,
    }
}
