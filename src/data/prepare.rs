//! A run's data as its network reads it: the dataset (through the cache), split into train /
//! validation / test by the dataset's rule, each sequence checked to hold a window and rotated
//! into the navigation frame. The trainer, the baselines and the plan's estimate share it.

use super::cache::DatasetCache;
use super::split::{SplitError, SplitRule, split_by_lists, split_by_oxiod_lists, split_by_subject};
use super::summary::DatasetSummary;
use super::windows::{self, NoDeviceOrientation, PreparedSequence};
use super::{DataError, DatasetSplits, Sequence};
use crate::spec::RunSpec;
use std::path::Path;

/// Why a run's data could not be made ready; every case is the dataset's or the config's.
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    #[error(transparent)]
    Load(#[from] DataError),
    #[error(transparent)]
    Split(#[from] SplitError),
    #[error(
        "sequence {sequence} has {samples} samples, fewer than preprocess.window ({window}); drop \
         it or use a smaller window"
    )]
    TooShort {
        sequence: String,
        samples: usize,
        window: usize,
    },
    #[error(transparent)]
    Orientation(#[from] NoDeviceOrientation),
}

/// The dataset of a run, split and rotated into the navigation frame.
pub struct PreparedData {
    pub train: Vec<PreparedSequence>,
    pub val: Vec<PreparedSequence>,
    pub test: Vec<PreparedSequence>,
    /// What the splits held (Table 1 of the report).
    pub summary: DatasetSummary,
}

/// The run's dataset (through the cache), split into train / val / test.
pub fn split_data(spec: &RunSpec, cache: &DatasetCache) -> Result<DatasetSplits, PrepareError> {
    let (dataset, _) = cache.load(&spec.dataset)?;
    let sequences = dataset.sequences.clone();
    // The split is a property of the dataset, not of the run: every seed of every variant is
    // tested on the same sequences.
    Ok(match SplitRule::of(&spec.dataset) {
        SplitRule::Lists { folder, partial } => {
            split_by_lists(sequences, Path::new(folder), partial)?
        }
        SplitRule::OxiodLists { root } => split_by_oxiod_lists(
            sequences,
            Path::new(root),
            &dataset.seen_subjects,
            spec.dataset.seed,
        )?,
        SplitRule::BySubject => {
            split_by_subject(sequences, &dataset.seen_subjects, spec.dataset.seed)
        }
    })
}

/// The splits a run trains, validates and is tested on: the training dataset's train and
/// validation splits, and the test splits of the dataset it is tested on (`test_on`, else its
/// own) with the test-time perturbations (`eval.perturb`) applied.
pub fn evaluation_splits(
    spec: &RunSpec,
    cache: &DatasetCache,
) -> Result<DatasetSplits, PrepareError> {
    let mut splits = split_data(spec, cache)?;
    if let Some(test) = &spec.test_on {
        let tested_on = RunSpec {
            dataset: test.dataset.clone(),
            test_on: None,
            ..spec.clone()
        };
        splits.test = split_data(&tested_on, cache)?.test;
    }
    crate::data::perturb::perturb_tests(&spec.eval.perturb, spec.seed, &mut splits.test);
    Ok(splits)
}

/// The splits as the network reads them (checked to hold a window each, rotated, normalised).
pub fn prepare_splits(spec: &RunSpec, splits: DatasetSplits) -> Result<PreparedData, PrepareError> {
    let summary = DatasetSummary::of_splits(spec, &splits);
    let DatasetSplits { train, val, test } = splits;
    let p = &spec.preprocess;
    // Every sequence must hold at least one window: evaluation covers a test sequence with
    // windows, and a shorter one would have no prediction at all.
    if let Some(short) = train
        .iter()
        .chain(&val)
        .chain(test.iter().map(|(_, s)| s))
        .find(|s| s.len() < p.window)
    {
        return Err(PrepareError::TooShort {
            sequence: short.name.clone(),
            samples: short.len(),
            window: p.window,
        });
    }
    let prepare = |s: &Sequence, source, group| {
        windows::prepare(s, source, p.device_max_error_deg, p.frame_rotation, group)
    };
    Ok(PreparedData {
        train: train
            .iter()
            .map(|s| prepare(s, p.orientation_train, None))
            .collect::<Result<_, _>>()?,
        val: val
            .iter()
            .map(|s| prepare(s, p.orientation_train, None))
            .collect::<Result<_, _>>()?,
        test: test
            .iter()
            .map(|(g, s)| prepare(s, p.orientation_test, Some(*g)))
            .collect::<Result<_, _>>()?,
        summary,
    })
}
