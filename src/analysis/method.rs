//! What a row of the tables is: a method, typed. Its label (`CTIN loss=ivl`) is for people; the
//! analysis compares the key (the model, and the settings that tell its runs from another
//! method's), never a label split back into settings.

use crate::spec::ModelKind;
use crate::store::RunRecord;
use std::collections::BTreeMap;

/// A method: the model and its settings (axis key → value as written), typed.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct MethodKey {
    pub model: ModelKind,
    /// Every axis value of its runs that is not the model's name or about the dataset (the
    /// training's, `dataset.*`, or the test's, `test_on`).
    pub settings: BTreeMap<String, String>,
}

impl MethodKey {
    /// The method of a run: its model, and every axis value that is not the model's name or
    /// the dataset's (runs that differ only by seed share it).
    pub fn of(record: &RunRecord) -> MethodKey {
        MethodKey {
            model: record.spec.model.name,
            settings: record
                .axes
                .iter()
                .filter(|(key, _)| {
                    *key != "model.name" && !key.starts_with("dataset.") && *key != "test_on"
                })
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        }
    }

    /// A null model run beside a learned run: of its settings only those [`null_model_has`]
    /// (the evaluation's; the dataset's name the dataset, not the method).
    pub fn null(record: &RunRecord, model: ModelKind) -> MethodKey {
        MethodKey {
            model,
            settings: record
                .axes
                .iter()
                .filter(|(key, _)| {
                    null_model_has(key) && !key.starts_with("dataset.") && *key != "test_on"
                })
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        }
    }

    /// The label the tables print: the display name, then each setting as `key=value`.
    pub fn label(&self) -> String {
        let mut parts = vec![self.model.display_name().to_string()];
        parts.extend(self.settings.iter().map(|(k, v)| format!("{k}={v}")));
        parts.join(" ")
    }
}

/// Whether a null model run beside a learned run has the run's setting `key` (a dotted key of
/// the grid language): the dataset's and the evaluation's change what it scores; the model's,
/// training's, preprocessing's and the baselines' are the learned run's alone. The one rule the
/// method keys, the results table's axis columns and the claims' selectors follow.
pub fn null_model_has(key: &str) -> bool {
    key.starts_with("dataset.") || key.starts_with("eval.") || key == "test_on"
}

/// The key of every method label the records give (their own, and their null models'), to
/// turn a table's label back into what it stands for without parsing it.
pub fn method_keys(records: &[RunRecord]) -> BTreeMap<String, MethodKey> {
    let mut keys = BTreeMap::new();
    for record in records {
        let own = MethodKey::of(record);
        keys.entry(own.label()).or_insert(own);
        for beside in &record.null_models {
            let null = MethodKey::null(record, beside.model);
            keys.entry(null.label()).or_insert(null);
        }
    }
    keys
}

/// Like with like: of the candidate pairs of methods, those `alike` accepts (the same settings
/// on every axis the comparison does not vary) where there are any; otherwise every pair, as
/// the paper compares CTIN trained with its own loss against RoNIN's models with theirs. The
/// claims and Table 3's improvements both pair methods by this one rule.
pub fn like_with_like<P: Copy>(candidates: Vec<P>, alike: impl Fn(&P) -> bool) -> Vec<P> {
    let alike: Vec<P> = candidates.iter().copied().filter(|p| alike(p)).collect();
    if alike.is_empty() { candidates } else { alike }
}
