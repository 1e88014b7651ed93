//! Where a run departs from the CTIN paper's protocol, and what ground truth each method sees:
//! the one list the report's conventions box prints and the user guide's "Departures from the
//! paper" section describes. Each departure is a named option; the `paper` preset and the
//! paper grids pick the paper's reading wherever the paper is clear.

use crate::spec::{
    FeedForwardActivation, FrameRotation, LocalWeights, LossKind, ModelKind, RunSpec, SelectOn,
    SizePreset, TemporalInput,
};

/// The loss the paper's Table 2 trains `model` with (its authors' own: RoNIN's for its
/// baselines), or `None` for the non-learned baselines.
pub fn table_2_loss(model: ModelKind) -> Option<LossKind> {
    match model {
        ModelKind::Ctin | ModelKind::CtinConv => Some(LossKind::IvlCnl),
        ModelKind::RLstm | ModelKind::RTcn => Some(LossKind::GlobalPos),
        ModelKind::RResnet | ModelKind::RResnetAtts => Some(LossKind::Mse),
        ModelKind::Sins
        | ModelKind::Pdr
        | ModelKind::Ridi
        | ModelKind::Still
        | ModelKind::MeanVelocity => None,
    }
}

/// What ground truth of the test sequences a method sees beyond what every method sees (the
/// start position, from which every trajectory is integrated), and which orientation rotates
/// its test IMU.
pub fn ground_truth_seen(spec: &RunSpec) -> String {
    let orientation = match spec.preprocess.orientation_test {
        crate::spec::OrientationSource::GroundTruth => "the ground-truth orientation",
        crate::spec::OrientationSource::Device => "the device's orientation estimate",
        crate::spec::OrientationSource::DeviceIfAccurate => {
            "the device estimate where accurate, else the ground-truth orientation"
        }
    };
    let seen = match spec.model.name {
        ModelKind::Sins => "start position and start velocity".to_string(),
        ModelKind::Pdr if spec.baseline.pdr.align_seconds > 0.0 => format!(
            "start position, and the ground-truth walking direction over the first {} s \
             (heading alignment)",
            spec.baseline.pdr.align_seconds
        ),
        ModelKind::Pdr => "start position only".to_string(),
        ModelKind::Still => "start position only (it never moves)".to_string(),
        ModelKind::MeanVelocity => {
            "start position; the training split's mean ground-truth velocity".to_string()
        }
        ModelKind::Ridi => {
            "start position; fitted to the training split's ground-truth velocities".to_string()
        }
        _ => "start position; trained on the training split's ground-truth velocities".to_string(),
    };
    format!(
        "{}: {seen}; test IMU rotated by {orientation}",
        spec.model.name.display_name()
    )
}

/// A network's loss (with `global_pos`'s resolved mode) and selection criterion, in words; the
/// non-learned baselines have none.
pub fn loss_and_selection(spec: &RunSpec) -> String {
    if !spec.model.name.is_network() {
        return "non-learned baselines: no loss".into();
    }
    let loss = match spec.loss {
        LossKind::GlobalPos => match crate::train::losses::global_pos_history(spec) {
            Some(h) => format!("global_pos (part, over {h} samples)"),
            None => "global_pos (full)".into(),
        },
        other => other.name().to_string(),
    };
    format!(
        "{} with {loss}; best epoch on validation {}",
        spec.model.name.display_name(),
        spec.train.select_on.name()
    )
}

/// Every departure of a set of runs (a sweep's), with how many runs make it. A model trained
/// with several losses is a loss ablation (Fig. 4): for it, a loss other than Table 2's is the
/// experiment, not a departure.
pub fn departures_of_runs(specs: &[&RunSpec]) -> std::collections::BTreeMap<String, usize> {
    let mut losses: std::collections::BTreeMap<ModelKind, std::collections::HashSet<LossKind>> =
        Default::default();
    for spec in specs {
        losses.entry(spec.model.name).or_default().insert(spec.loss);
    }
    let mut found = std::collections::BTreeMap::new();
    for spec in specs {
        let loss_is_ablated = losses[&spec.model.name].len() > 1;
        for departure in departures(spec, loss_is_ablated) {
            *found.entry(departure).or_default() += 1;
        }
    }
    found
}

/// The departures from the paper of one run, in words (empty where it follows the paper as far
/// as the paper says). `loss_is_ablated`: the grid varies the loss on purpose (Fig. 4), so a
/// loss other than Table 2's is the experiment, not a departure.
///
/// (Long: one check per documented departure from the paper, in the order of REFERENCE.md, each a
/// few lines.)
pub fn departures(spec: &RunSpec, loss_is_ablated: bool) -> Vec<String> {
    let mut found = Vec::new();
    let model = spec.model.name;
    if spec.preprocess.frame_rotation == FrameRotation::PerSample {
        found.push(
            "preprocess.frame_rotation: per_sample (RoNIN's); the paper rotates each window by \
             its first orientation (window_start)"
                .to_string(),
        );
    }
    if spec.eval.convention != crate::analysis::paper::PAPER_CONVENTION {
        found.push(format!(
            "eval.convention: {}; the paper's errors are RoNIN's (ronin), so its metres are not \
             shown beside these",
            spec.eval.convention.name()
        ));
    }
    if model.is_network() && spec.model.preset != SizePreset::Paper {
        found.push(format!(
            "model.preset: {} widths; the paper's Table 3 widths are `paper`",
            spec.model.preset.name()
        ));
    }
    if let Some(paper_loss) = table_2_loss(model)
        && paper_loss != spec.loss
        && !loss_is_ablated
    {
        found.push(format!(
            "{} trains with `{}`; the paper's Table 2 uses `{}`",
            model.display_name(),
            spec.loss.name(),
            paper_loss.name()
        ));
    }
    if spec.loss == LossKind::IvlCnl {
        found.push(
            "ivl_cnl is bounded below: CNL shifted by its floor (≥ 0) and the learned \
             log-variances squashed into (−6, 6) (the paper's form has no minimum)"
                .to_string(),
        );
    }
    if model.is_network() && spec.train.select_on != SelectOn::Objective {
        found.push(format!(
            "early stopping and the best epoch on the validation {} (train.select_on), not on \
             the training objective",
            match spec.train.select_on {
                SelectOn::VelocityMse => "velocity MSE",
                SelectOn::Ivl => "IVL",
                SelectOn::Objective => "objective",
            }
        ));
    }
    // The counts hold for the preset's own widths (a knob that changes one changes them).
    if model == ModelKind::Ctin
        && spec.model.preset == SizePreset::Paper
        && spec.model.ctin == crate::spec::CtinKnobs::default()
    {
        found.push(
            "CTIN's widths (d 64, 8 heads, feed-forward 512, BiLSTM 32) are not given by the \
             paper: 467,794 parameters against its 557,100 (model::ctin explains the difference)"
                .to_string(),
        );
    }
    if model == ModelKind::RTcn
        && spec.model.preset == SizePreset::Paper
        && spec.model.r_tcn.channels.is_none()
    {
        found.push(
            "R-TCN's widths are RoNIN's × 1.94, to Table 3's count (2,028,356 against 2.03 M \
             parameters): the paper gives the count, not the widths"
                .to_string(),
        );
    }
    if matches!(model, ModelKind::Ctin | ModelKind::CtinConv) {
        let c = &spec.model.ctin;
        if c.temporal_input == TemporalInput::Embedding {
            found.push(
                "model.ctin.temporal_input: embedding; the paper's BiLSTM reads the IMU samples"
                    .to_string(),
            );
        }
        if c.feed_forward_activation == FeedForwardActivation::Gelu {
            found.push(
                "model.ctin.feed_forward_activation: gelu; the vanilla Transformer decoder the \
                 paper inherits uses ReLU"
                    .to_string(),
            );
        }
        found.push(
            "CTIN's heads normalise before their linear layer (the paper's linear + layer norm \
             over 2 outputs would fix every output to ±γ + β), and its encoder keeps full \
             resolution (the paper's downsampling is not specified for a per-sample decoder)"
                .to_string(),
        );
    }
    let local_weights = match model {
        ModelKind::Ctin => Some(("model.ctin.local_weights", spec.model.ctin.local_weights)),
        ModelKind::RResnetAtts => Some((
            "model.r_resnet.local_weights",
            spec.model.r_resnet.local_weights,
        )),
        _ => None,
    };
    if let Some((key, LocalWeights::Softmax)) = local_weights {
        found.push(format!(
            "{key}: softmax; the paper's local attention weights are ReLU(W[Q, K]), \
             unnormalised"
        ));
    }
    if model == ModelKind::Pdr && spec.baseline.pdr.align_seconds > 0.0 {
        found.push(format!(
            "PDR aligns its heading to the ground truth over the first {} s \
             (baseline.pdr.align_seconds); the paper's PDR has no such help",
            spec.baseline.pdr.align_seconds
        ));
    }
    let dataset = crate::data::summary::dataset_name(&spec.dataset);
    if matches!(dataset.as_str(), "ridi" | "oxiod") && !spec.dataset.unseen_subjects.is_empty() {
        found.push(format!(
            "{dataset}'s unseen subjects ({}) are our choice (dataset.unseen_subjects): the paper \
             names none",
            spec.dataset.unseen_subjects.join(", ")
        ));
    }
    if model.is_network() && spec.model.preset == SizePreset::Paper {
        found.push(format!(
            "train.epochs: {}, a cap of ours (the paper gives none; early stopping with patience \
             {} ends runs sooner)",
            spec.train.epochs, spec.train.patience
        ));
    }
    if model == ModelKind::Ridi {
        found.push(
            "RIDI regresses velocity by kernel ridge regression on random Fourier features, \
             not RIDI's exact support-vector regression"
                .to_string(),
        );
    }
    if model == ModelKind::RTcn
        && spec.loss == LossKind::GlobalPos
        && crate::train::losses::global_pos_history(spec).is_none()
    {
        let receptive = crate::model::tcn::TcnConfig::from_spec(&spec.model).receptive_field();
        found.push(format!(
            "R-TCN's global_pos compares positions over the whole window: its receptive field \
             ({receptive} samples) leaves nothing of a {}-sample window to RoNIN's `part` mode \
             (RoNIN trains on 400-sample windows)",
            spec.preprocess.window
        ));
    }
    if model == ModelKind::RTcn && !spec.model.r_tcn.weight_norm {
        found.push(
            "model.r_tcn.weight_norm: false; RoNIN's TCN normalises its convolutions' weights"
                .to_string(),
        );
    }
    found
}
