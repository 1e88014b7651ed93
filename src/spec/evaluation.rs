//! Which settings are evaluation settings: what a trained model is tested with, not what it is
//! trained with. Runs that differ only in these share one training (see `train::shared`): the
//! training's id ([`training_view`]) leaves them out, each evaluation's RunId keeps them.
//!
//! The evaluation keys are `eval.*` (metric convention, T-RTE / D-RTE windows, test-IMU
//! perturbations), `test_on` (another dataset's test splits), `preprocess.orientation_test`
//! (the orientation source at test time) and `preprocess.eval_step` (the stride of the test
//! windows). Training reads none of them: validation uses the training orientation and the
//! training step, and the test splits are read only after training.

use super::{OrientationSource, PerturbSpec, RunSpec};

/// The evaluation keys as a grid spells them (a key equal to one, or under `eval`).
pub const EVALUATION_KEYS: [&str; 4] = [
    "eval",
    "test_on",
    "preprocess.orientation_test",
    "preprocess.eval_step",
];

/// True for a dotted key that only evaluation reads (`eval.rte_seconds`, `test_on`, ...).
pub fn is_evaluation_key(key: &str) -> bool {
    EVALUATION_KEYS.iter().any(|evaluation| {
        key == *evaluation
            || key
                .strip_prefix(evaluation)
                .is_some_and(|rest| rest.starts_with('.'))
    })
}

/// The run spec as training sees it: every evaluation key set to one fixed value, so that two
/// specs that differ only in evaluation keys have the same view (and one training id).
pub fn training_view(spec: &RunSpec) -> RunSpec {
    let mut view = spec.clone();
    view.eval.convention = crate::spec::metrics::MetricConvention::Rmse;
    view.eval.rte_seconds = 1.0;
    view.eval.drte_metres = 1.0;
    view.eval.perturb = PerturbSpec::default();
    view.test_on = None;
    view.preprocess.orientation_test = OrientationSource::GroundTruth;
    view.preprocess.eval_step = 1;
    view
}
