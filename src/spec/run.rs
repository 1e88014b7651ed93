//! The resolved configuration of one run: the typed result of layering defaults, the grid's base,
//! one value per axis and a seed.
//!
//! The wire shape equals the domain shape because the embedded defaults fill every key before
//! deserialisation, so there are no optional fields to resolve later; range checks that serde
//! cannot express live in [`RunSpec::validate`]. Field order here is the order of the canonical
//! JSON that the RunId hashes, but the hash sorts keys, so reordering fields changes no RunId.

use super::metrics::{MetricConvention, MetricsSpec};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    pub dataset: DatasetSpec,
    pub preprocess: PreprocessSpec,
    pub model: ModelSpec,
    pub loss: LossKind,
    pub train: TrainSpec,
    pub eval: EvalSpec,
    pub baseline: BaselineSpec,
    /// Another dataset to test on (an evaluation key): its test splits replace the training
    /// dataset's. Absent (`null`) for the training dataset's own, and then not serialised, so a
    /// run without it keeps the RunId it had before the key existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_on: Option<TestDataset>,
    pub seed: u64,
    pub threads: usize,
}

/// The dataset a run is tested on when it is not the one it trained on (`test_on: NAME`):
/// the manifest as written and the dataset it resolves to (the manifest over the defaults,
/// split with the run's own `dataset.seed`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestDataset {
    pub manifest: String,
    pub dataset: DatasetSpec,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetFormat {
    /// Generated from `seed`; no files.
    Synthetic,
    /// RoNIN layout: one folder per sequence with `data.hdf5` and `info.json`.
    Ronin,
    /// RIDI layout: one folder per sequence with `processed/data.csv`.
    Ridi,
    /// ASL layout (TUM-VI, EuRoC): one folder per recording with `mav0/imu0/data.csv` and
    /// `mav0/mocap0/data.csv` or `mav0/state_groundtruth_estimate0/data.csv`.
    Asl,
    /// OxIOD layout: `<group>/<dataN>/syn/imuK.csv` + `viK.csv`, one sequence per K.
    Oxiod,
    /// IDOL layout: one Feather (Arrow IPC) file per sequence.
    Idol,
}

impl DatasetFormat {
    pub fn name(self) -> &'static str {
        match self {
            DatasetFormat::Synthetic => "synthetic",
            DatasetFormat::Ronin => "ronin",
            DatasetFormat::Ridi => "ridi",
            DatasetFormat::Asl => "asl",
            DatasetFormat::Oxiod => "oxiod",
            DatasetFormat::Idol => "idol",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    pub manifest: Option<String>,
    pub format: DatasetFormat,
    pub root: Option<String>,
    pub subject_pattern: Option<String>,
    pub unseen_subjects: Vec<String>,
    pub split_lists: Option<String>,
    pub split_lists_partial: bool,
    pub official_split: bool,
    pub max_gap_s: f64,
    pub min_segment_s: f64,
    pub expected_rate_hz: Option<f64>,
    pub expected_subjects: Option<Vec<String>>,
    pub subjects: usize,
    pub seen_subjects: usize,
    pub sequences_per_subject: usize,
    pub duration_s: f64,
    pub rate_hz: f64,
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrientationSource {
    GroundTruth,
    Device,
    /// RoNIN's rule for train/val: the device estimate where its heading error at the end of the
    /// sequence is below `preprocess.device_max_error_deg`, else the ground truth.
    DeviceIfAccurate,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameRotation {
    /// Every sample rotated by its own orientation (RoNIN).
    PerSample,
    /// Every sample of a window rotated by the orientation at the window's start (the paper).
    WindowStart,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessSpec {
    pub window: usize,
    pub train_step: usize,
    pub random_shift: bool,
    pub random_yaw: bool,
    pub orientation_train: OrientationSource,
    pub orientation_test: OrientationSource,
    pub device_max_error_deg: f64,
    pub frame_rotation: FrameRotation,
    pub bias_acc: f64,
    pub bias_gyro: f64,
    pub eval_step: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// RoNIN's ResNet18-1D (one velocity per window).
    RResnet,
    /// R-ResNet with CTIN's local and global self-attention in place of the second convolution
    /// of every basic block (the attention ablation).
    RResnetAtts,
    RTcn,
    RLstm,
    /// CTIN with its encoder's local and global self-attention.
    Ctin,
    /// CTIN with the encoder's attention replaced by ordinary convolutions (the ablation).
    CtinConv,
    /// Strap-down integration (no learning).
    Sins,
    /// Pedestrian dead reckoning: steps × stride along the device heading (no learning).
    Pdr,
    /// RIDI: regression of heading-frame velocity from IMU windows, then integration.
    Ridi,
    /// A null model: no motion at all (the trajectory stays at its start). The floor every
    /// learned model must beat for a metric to say it learned something.
    Still,
    /// A null model: the training split's mean navigation-frame velocity, integrated.
    MeanVelocity,
}

/// Which kind of thing a model is: what runs it and what the null models are judged against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFamily {
    /// A neural network trained by gradient descent (`model::registry` builds it).
    Network,
    /// A baseline fitted to the training split without gradients (RIDI).
    FittedBaseline,
    /// A baseline that neither learns nor fits (SINS, PDR).
    Baseline,
    /// A null model (`still`, `mean_velocity`), run beside every learned model.
    Null,
}

/// What the crate needs to know of a model before building it, written once per model in
/// [`ModelKind::facts`]. Building, FLOPs and knob checks of the networks are in
/// `model::registry`; running the baselines in `baselines::registry`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelFacts {
    /// The grid's spelling (serde's; a test holds the two equal).
    pub name: &'static str,
    /// The name the paper's tables use.
    pub display_name: &'static str,
    pub family: ModelFamily,
    /// A network that predicts one velocity per window rather than per sample (the losses and
    /// selection rules that integrate per-sample velocities refuse it). False for the
    /// baselines, which track whole sequences.
    pub per_window: bool,
    /// An uncertainty head (what the likelihood losses need).
    pub uncertainty: bool,
}

impl ModelKind {
    /// Every model, in the order of the enum.
    pub const ALL: [ModelKind; 11] = [
        ModelKind::RResnet,
        ModelKind::RResnetAtts,
        ModelKind::RTcn,
        ModelKind::RLstm,
        ModelKind::Ctin,
        ModelKind::CtinConv,
        ModelKind::Sins,
        ModelKind::Pdr,
        ModelKind::Ridi,
        ModelKind::Still,
        ModelKind::MeanVelocity,
    ];

    /// The null models, run beside every learned model (see `baselines::null`).
    pub const NULL_MODELS: [ModelKind; 2] = [ModelKind::Still, ModelKind::MeanVelocity];

    /// The one table of the models' facts.
    pub const fn facts(self) -> ModelFacts {
        use ModelFamily::*;
        let (name, display_name, family, per_window, uncertainty) = match self {
            ModelKind::RResnet => ("r_resnet", "R-ResNet", Network, true, false),
            ModelKind::RResnetAtts => ("r_resnet_atts", "R-ResNet-Atts", Network, true, false),
            ModelKind::RTcn => ("r_tcn", "R-TCN", Network, false, false),
            ModelKind::RLstm => ("r_lstm", "R-LSTM", Network, false, false),
            ModelKind::Ctin => ("ctin", "CTIN", Network, false, true),
            ModelKind::CtinConv => ("ctin_conv", "CTIN-Conv", Network, false, true),
            ModelKind::Sins => ("sins", "SINS", Baseline, false, false),
            ModelKind::Pdr => ("pdr", "PDR", Baseline, false, false),
            ModelKind::Ridi => ("ridi", "RIDI", FittedBaseline, false, false),
            ModelKind::Still => ("still", "Still", Null, false, false),
            ModelKind::MeanVelocity => ("mean_velocity", "Mean velocity", Null, false, false),
        };
        ModelFacts {
            name,
            display_name,
            family,
            per_window,
            uncertainty,
        }
    }

    /// The grid's spelling.
    pub fn name(self) -> &'static str {
        self.facts().name
    }

    /// The name the paper's tables use.
    pub fn display_name(self) -> &'static str {
        self.facts().display_name
    }

    /// True for the neural networks trained by gradient descent; false for the baselines of
    /// `baseline.*`, which have no weights, loss or epochs.
    pub fn is_network(self) -> bool {
        self.facts().family == ModelFamily::Network
    }

    /// True for the models that learn from the training split (the networks and RIDI): the
    /// ones the null models are run beside and must be beaten by.
    pub fn is_learned(self) -> bool {
        matches!(
            self.facts().family,
            ModelFamily::Network | ModelFamily::FittedBaseline
        )
    }

    /// True for `still` and `mean_velocity`.
    pub fn is_null(self) -> bool {
        self.facts().family == ModelFamily::Null
    }

    /// True for the models with an uncertainty head (the ones the likelihood losses need).
    pub fn has_uncertainty(self) -> bool {
        self.facts().uncertainty
    }

    /// True for the networks that predict one velocity per window rather than per sample.
    pub fn predicts_per_window(self) -> bool {
        self.facts().per_window
    }
}

/// Knobs of the non-learned baselines (`model.name: sins | pdr | ridi`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineSpec {
    pub sins: SinsSpec,
    pub pdr: PdrSpec,
    pub ridi: RidiSpec,
}

/// Which orientation SINS rotates the specific force with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SinsAttitude {
    /// The orientation `preprocess.orientation_test` selects, sample by sample.
    Selected,
    /// Integrated from the gyro, starting at the selected orientation's first sample.
    Gyro,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SinsSpec {
    pub attitude: SinsAttitude,
    pub gravity: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdrSpec {
    pub stride_m: f64,
    pub lowpass_hz: f64,
    pub min_step_s: f64,
    pub max_step_s: f64,
    pub min_jerk: f64,
    pub history: usize,
    pub align_seconds: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RidiSpec {
    pub features: usize,
    pub bandwidth: f64,
    pub ridge: f64,
    pub max_train_windows: usize,
    pub per_attachment: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SizePreset {
    Tiny,
    Cpu,
    Paper,
}

impl SizePreset {
    pub fn name(self) -> &'static str {
        match self {
            SizePreset::Tiny => "tiny",
            SizePreset::Cpu => "cpu",
            SizePreset::Paper => "paper",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    pub name: ModelKind,
    pub preset: SizePreset,
    pub dropout: Option<f64>,
    pub ctin: CtinKnobs,
    pub r_resnet: ResnetKnobs,
    pub r_tcn: TcnKnobs,
    pub r_lstm: LstmKnobs,
}

impl ModelSpec {
    /// A model at a preset's widths, default dropout, no knob set (what tests and tools build
    /// without a grid).
    pub fn new(name: ModelKind, preset: SizePreset) -> Self {
        ModelSpec {
            name,
            preset,
            dropout: None,
            ctin: CtinKnobs::default(),
            r_resnet: ResnetKnobs::default(),
            r_tcn: TcnKnobs::default(),
            r_lstm: LstmKnobs::default(),
        }
    }
}

/// CTIN's and CTIN-Conv's widths the paper leaves open; `None` = the preset's value.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CtinKnobs {
    pub width: Option<usize>,
    pub heads: Option<usize>,
    pub feed_forward: Option<usize>,
    pub bottleneck: Option<usize>,
    pub encoder_blocks: Option<usize>,
    pub decoder_layers: Option<usize>,
    pub kernel: Option<usize>,
    pub groups: Option<usize>,
    pub decoder_dropout: Option<f64>,
    pub covariance: CovarianceParam,
    pub temporal_input: TemporalInput,
    pub local_weights: LocalWeights,
    pub feed_forward_activation: FeedForwardActivation,
}

/// What CTIN's temporal (BiLSTM) embedding reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TemporalInput {
    /// The IMU window itself, beside the spatial embedding (the paper: both embeddings compute
    /// representations of the IMU samples).
    #[default]
    Imu,
    /// The spatial embedding's output (ctin-exp before 0.2).
    Embedding,
}

/// How the local self-attention turns its projections of [Q, K] into weights over neighbours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocalWeights {
    /// γ = ReLU(W_γ[Q, K]), unnormalised (the paper's concatenation form).
    #[default]
    Relu,
    /// A softmax over the k neighbours (ctin-exp before 0.2).
    Softmax,
}

/// The activation inside the decoder's position-wise feed-forward network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedForwardActivation {
    /// The vanilla Transformer decoder's (the paper inherits its settings).
    #[default]
    Relu,
    /// GELU (ctin-exp before 0.2).
    Gelu,
}

/// What CTIN's uncertainty head outputs, before it becomes log σ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CovarianceParam {
    /// log σ, clamped below at ln(1e-3).
    #[default]
    LogSigma,
    /// log σ², clamped below at ln(1e-6); log σ = ½ log σ².
    LogVariance,
}

/// R-ResNet's and R-ResNet-Atts' widths; `None` = the preset's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResnetKnobs {
    pub base_planes: Option<usize>,
    pub fc_width: Option<usize>,
    pub heads: Option<usize>,
    pub local_weights: LocalWeights,
}

impl Default for ResnetKnobs {
    /// As `defaults.yaml`: the preset's widths; R-ResNet-Atts' local attention normalised by a
    /// softmax (the paper's unnormalised ReLU weights diverge in its eight stacked blocks).
    fn default() -> Self {
        ResnetKnobs {
            base_planes: None,
            fc_width: None,
            heads: None,
            local_weights: LocalWeights::Softmax,
        }
    }
}

/// R-TCN's widths; `None` = the preset's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcnKnobs {
    pub channels: Option<Vec<usize>>,
    pub kernel: Option<usize>,
    pub weight_norm: bool,
}

impl Default for TcnKnobs {
    /// As `defaults.yaml`: the preset's widths, weight-normalised as RoNIN's.
    fn default() -> Self {
        TcnKnobs {
            channels: None,
            kernel: None,
            weight_norm: true,
        }
    }
}

/// R-LSTM's widths; `None` = the preset's value.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LstmKnobs {
    pub hidden: Option<usize>,
    pub layers: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    Mse,
    /// Integral velocity loss; needs a model that predicts one velocity per sample.
    Ivl,
    /// Covariance negative log-likelihood; needs a model with an uncertainty head (CTIN).
    Cnl,
    /// IVL + CNL with learned uncertainty weights; needs per-sample velocity and uncertainty.
    IvlCnl,
    /// RoNIN's global position loss (R-LSTM `full`, R-TCN `part`); needs per-sample velocity.
    GlobalPos,
}

impl LossKind {
    pub fn name(self) -> &'static str {
        match self {
            LossKind::Mse => "mse",
            LossKind::Ivl => "ivl",
            LossKind::Cnl => "cnl",
            LossKind::IvlCnl => "ivl_cnl",
            LossKind::GlobalPos => "global_pos",
        }
    }

    /// True for the losses with a likelihood term (the ones `train.nll_warmup_epochs` delays).
    pub fn has_likelihood(self) -> bool {
        match self {
            LossKind::Mse | LossKind::Ivl | LossKind::GlobalPos => false,
            LossKind::Cnl | LossKind::IvlCnl => true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSpec {
    pub epochs: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub adam_epsilon: f64,
    pub patience: usize,
    pub min_delta: f64,
    pub max_windows_per_epoch: Option<usize>,
    pub nll_warmup_epochs: usize,
    pub min_epochs: usize,
    pub lr_schedule: LrScheduleKind,
    pub lr_factor: f64,
    pub lr_patience: usize,
    pub lr_min: f64,
    pub checkpoint_every: usize,
    pub max_wall_s: Option<f64>,
    pub select_on: SelectOn,
    pub global_pos: GlobalPosMode,
    /// A warm start (`plan::warm_start`): as written, which run's best weights this run starts
    /// from; once planned, the id of that run's training (so the parent's identity is part of
    /// this run's RunId).
    /// Absent (not serialised) for a run trained from its initialisation, so older runs keep
    /// their RunIds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<String>,
}

/// What early stopping, the plateau schedule and the best epoch are judged on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectOn {
    /// The validation velocity MSE, unweighted: no learned loss weight can move it.
    VelocityMse,
    /// The unweighted validation IVL (per-sample models only).
    Ivl,
    /// The training objective on the validation windows (moves with `ivl_cnl`'s learned weights).
    Objective,
}

impl SelectOn {
    pub fn name(self) -> &'static str {
        match self {
            SelectOn::VelocityMse => "velocity_mse",
            SelectOn::Ivl => "ivl",
            SelectOn::Objective => "objective",
        }
    }
}

/// The span `global_pos` compares positions over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GlobalPosMode {
    /// RoNIN's pairing: `part` for R-TCN, `full` for the others.
    Auto,
    /// Positions over the whole window (RoNIN's R-LSTM).
    Full,
    /// Displacements over the receptive field (RoNIN's R-TCN).
    Part,
}

/// How the learning rate changes over epochs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrScheduleKind {
    Constant,
    /// Multiplied by `lr_factor` after `lr_patience` epochs without improvement (RoNIN).
    Plateau,
    /// Cosine annealing from `lr` to `lr_min` over `epochs`.
    Cosine,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSpec {
    pub convention: MetricConvention,
    pub rte_seconds: f64,
    pub drte_metres: f64,
    /// Perturbations of the test IMU (robustness curves). None at all is not serialised, so an
    /// unperturbed run keeps the RunId it had before the key existed.
    #[serde(default, skip_serializing_if = "PerturbSpec::is_none")]
    pub perturb: PerturbSpec,
}

/// What is done to the test sequences' IMU samples before a model reads them (the training
/// data is never touched): the device-frame readings a worse sensor would give.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbSpec {
    /// A constant bias added to every gyro axis (rad/s).
    pub gyro_bias_rad_s: f64,
    /// A constant bias added to every accelerometer axis (m/s²).
    pub acc_bias_m_s2: f64,
    /// White noise added to every gyro axis: its standard deviation per sample (rad/s).
    pub gyro_noise_rad_s: f64,
    /// White noise added to every accelerometer axis: its standard deviation per sample (m/s²).
    pub acc_noise_m_s2: f64,
    /// The share of IMU samples dropped, each replaced by the last one received (a logger
    /// that holds its last reading when a packet is lost); timestamps and ground truth stay.
    pub dropped_share: f64,
}

impl PerturbSpec {
    /// True when nothing is perturbed.
    pub fn is_none(&self) -> bool {
        *self == PerturbSpec::default()
    }
}

impl EvalSpec {
    pub fn metrics(&self) -> MetricsSpec {
        MetricsSpec {
            convention: self.convention,
            rte_seconds: self.rte_seconds,
            drte_metres: self.drte_metres,
        }
    }
}

/// A value that deserialised but is out of range: the key path and what was expected.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeError {
    pub path: String,
    pub message: String,
}

/// A range check's refusal at `path`.
fn fail(path: &str, message: String) -> Result<(), RangeError> {
    Err(RangeError {
        path: path.into(),
        message,
    })
}

impl RunSpec {
    /// Range checks serde cannot express. Returns the first violation, naming its key path:
    /// every key against its range in the one schema (`spec::schema`), then the settings that
    /// each are valid and together are not.
    pub fn validate(&self) -> Result<(), RangeError> {
        super::schema::check(super::schema::RUN_KEYS, self, "")?;
        self.check_combinations()?;
        self.check_dataset()?;
        self.check_windows_and_steps()
    }

    /// Settings that each are valid and together are not: a source and its root, a loss and the
    /// model it needs.
    fn check_combinations(&self) -> Result<(), RangeError> {
        let d = &self.dataset;
        match (d.format, &d.root) {
            (DatasetFormat::Synthetic, Some(_)) => {
                return fail(
                    "dataset.root",
                    "the synthetic source reads no files: expected null".into(),
                );
            }
            (DatasetFormat::Synthetic, None) if !d.unseen_subjects.is_empty() => {
                return fail(
                    "dataset.unseen_subjects",
                    "the synthetic source makes subjects after `seen_subjects` unseen: expected []"
                        .into(),
                );
            }
            (format, None) if format != DatasetFormat::Synthetic => {
                return fail(
                    "dataset.root",
                    format!(
                        "format {} reads files: expected the dataset's folder",
                        format.name()
                    ),
                );
            }
            _ => {}
        }
        if self.loss.has_likelihood() && !self.model.name.has_uncertainty() {
            return fail(
                "loss",
                format!(
                    "`{}` needs a predicted covariance, and {} has no uncertainty head: expected \
                     `mse` or `ivl` with it, or ctin / ctin_conv with `{}`",
                    self.loss.name(),
                    self.model.name.name(),
                    self.loss.name()
                ),
            );
        }
        if self.loss == LossKind::Ivl && self.model.name.predicts_per_window() {
            return fail(
                "loss",
                format!(
                    "`ivl` integrates one velocity per sample, and {0} predicts one per window: \
                     expected `mse` with {0}, or a per-sample model (r_tcn, r_lstm, ctin) with `ivl`",
                    self.model.name.name()
                ),
            );
        }
        if self.loss == LossKind::GlobalPos && self.model.name.predicts_per_window() {
            return fail(
                "loss",
                format!(
                    "`global_pos` integrates one velocity per sample, and {0} predicts one per \
                     window: expected `mse` with {0}, or a per-sample model (r_tcn, r_lstm, ctin)",
                    self.model.name.name()
                ),
            );
        }
        if self.train.select_on == SelectOn::Ivl && self.model.name.predicts_per_window() {
            return fail(
                "train.select_on",
                format!(
                    "`ivl` needs one velocity per sample, and {} predicts one per window: \
                     expected `velocity_mse` or `objective`",
                    self.model.name.name()
                ),
            );
        }
        Ok(())
    }

    /// The dataset's settings against one another.
    fn check_dataset(&self) -> Result<(), RangeError> {
        let d = &self.dataset;
        if d.official_split && d.format != DatasetFormat::Oxiod {
            return fail(
                "dataset.official_split",
                format!(
                    "format {} has no split files of its own (OxIOD's Train.txt / Test.txt): \
                     expected false, or dataset.split_lists",
                    d.format.name()
                ),
            );
        }
        if d.split_lists.is_some() && d.format == DatasetFormat::Synthetic {
            return fail(
                "dataset.split_lists",
                "the synthetic source splits by subject: expected null".into(),
            );
        }
        if d.seen_subjects > d.subjects {
            return fail(
                "dataset.seen_subjects",
                format!(
                    "expected between 1 and dataset.subjects ({}), got {}",
                    d.subjects, d.seen_subjects
                ),
            );
        }
        // 8:1:1 by sequence needs at least one sequence in each of train, val and test.
        if d.seen_subjects * d.sequences_per_subject < 3 {
            return fail(
                "dataset.sequences_per_subject",
                "expected seen_subjects × sequences_per_subject ≥ 3 (train, val and test need one each)".into(),
            );
        }
        Ok(())
    }

    /// The windows against the synthetic source's length and one another; PDR's step bounds.
    fn check_windows_and_steps(&self) -> Result<(), RangeError> {
        let d = &self.dataset;
        let p = &self.preprocess;
        let window_s = p.window as f64 / d.rate_hz;
        if d.duration_s < 2.0 * window_s {
            return fail(
                "dataset.duration_s",
                format!(
                    "expected at least two windows ({:.1} s), got {}",
                    2.0 * window_s,
                    d.duration_s
                ),
            );
        }
        if p.eval_step > p.window {
            return fail(
                "preprocess.eval_step",
                format!(
                    "expected between 1 and the window ({}), got {}",
                    p.window, p.eval_step
                ),
            );
        }
        let pdr = &self.baseline.pdr;
        if pdr.max_step_s <= pdr.min_step_s {
            return fail(
                "baseline.pdr.max_step_s",
                format!(
                    "expected more than baseline.pdr.min_step_s ({} s), got {}",
                    pdr.min_step_s, pdr.max_step_s
                ),
            );
        }
        Ok(())
    }
}
