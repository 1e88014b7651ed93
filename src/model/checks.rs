//! The checks of a run config that need the networks' resolved widths: how the knobs fit
//! together (heads dividing the width, …) and `global_pos`'s receptive field. The spec layer
//! (its schema) checks what each value says on its own; these run at plan time
//! (`plan::expand`), which blames the grid line that set the value, as for every other refusal.

use crate::spec::{GlobalPosMode, LossKind, ModelKind, RangeError, RunSpec};

/// The `global_pos` mode a run uses, resolved: `Some(h)` compares displacements over h samples.
/// `auto` is RoNIN's pairing, `part` over the receptive field for R-TCN and `full` otherwise,
/// except where R-TCN's receptive field leaves nothing to compare in the window (RoNIN trains
/// on 400-sample windows; at the paper's 200, a six-block TCN's 253 samples do not fit): `full`.
pub fn global_pos_history(spec: &RunSpec) -> Option<usize> {
    let receptive = || super::tcn::TcnConfig::from_spec(&spec.model).receptive_field();
    match (spec.train.global_pos, spec.model.name) {
        (GlobalPosMode::Full, _) => None,
        (GlobalPosMode::Part, ModelKind::RTcn) => Some(receptive()),
        (GlobalPosMode::Auto, ModelKind::RTcn) => {
            Some(receptive()).filter(|h| h + 2 <= spec.preprocess.window)
        }
        (GlobalPosMode::Auto, _) => None,
        // Refused at plan time (`RunSpec::validate`): only R-TCN has a receptive field.
        (GlobalPosMode::Part, _) => None,
    }
}

/// The model-dependent checks of a resolved run config, with the key path that is wrong.
pub fn check_spec(spec: &RunSpec) -> Result<(), RangeError> {
    let fail = |path: &str, message: String| {
        Err(RangeError {
            path: path.into(),
            message,
        })
    };
    if let Some(architecture) = super::registry::architecture(spec.model.name) {
        (architecture.check_knobs)(&spec.model, spec.preprocess.window)?;
    }
    // After the knob checks: the receptive field is computed from the widths.
    if spec.loss == LossKind::GlobalPos {
        let history = global_pos_history(spec);
        if spec.train.global_pos == GlobalPosMode::Part && spec.model.name != ModelKind::RTcn {
            return fail(
                "train.global_pos",
                format!(
                    "`part` compares displacements over a receptive field, which only r_tcn \
                         has: expected `full` or `auto` with {}",
                    spec.model.name.name()
                ),
            );
        }
        if let Some(h) = history
            && h + 2 > spec.preprocess.window
        {
            return fail(
                "train.global_pos",
                format!(
                    "`part` over R-TCN's receptive field of {h} samples leaves nothing to \
                         compare in a window of {}: expected a window of at least {} samples, a \
                         shallower R-TCN, or `full`",
                    spec.preprocess.window,
                    h + 2
                ),
            );
        }
    }
    Ok(())
}
