//! One schema for every key: each key of `defaults.yaml` (and of a grid's `policy:`) declares
//! here, once, its kind and range. Every run config is checked against it wherever its values
//! came from (the defaults, a manifest, a preset, a grid's base or axes, the command line), by
//! [`check`] from `RunSpec::validate`; the policy from `Policy::validate`. Checks that relate
//! two keys (seen subjects at most the subjects, a loss and the model it needs) stay with
//! `RunSpec::validate`: they are about combinations, not about one key.
//!
//! `tests/schema.rs` holds the schema to the defaults (a key without an entry fails it) and
//! tries out-of-range, wrong-type, non-finite, huge and empty values for every key, generated
//! from its kind.

use super::policy::Policy;
use super::run::{RangeError, RunSpec};

/// One end of a range of reals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    Unbounded,
    /// The value must be past this one.
    Open(f64),
    /// The value may be this one.
    Closed(f64),
}

/// What a key holds, and the range it must be in. Serde refuses a value of the wrong type;
/// the schema refuses one of the right type out of its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A finite number between `low` and `high`, in `unit` (may be empty).
    Real {
        low: Bound,
        high: Bound,
        unit: &'static str,
    },
    /// A whole number from `min` to `max` (none: no upper end), counting `unit`.
    Count {
        min: u64,
        max: Option<u64>,
        unit: &'static str,
    },
    /// A non-empty list of whole numbers ≥ 1, at most `max_len` long (R-TCN's widths).
    Counts { max_len: usize },
    /// `true` or `false`.
    Flag,
    /// One of the names serde knows for it (refused by serde otherwise).
    Choice,
    /// Non-empty text (a manifest's name or path).
    Text,
    /// A non-empty path (its folder or file is looked at when the plan reads the data).
    Path,
    /// A list of non-empty entries (subject names, sbatch arguments).
    Names,
    /// A regular expression with exactly one capture group.
    Pattern,
}

/// A key's value as the schema reads it.
#[derive(Debug, Clone, Copy)]
pub enum Value<'a> {
    Real(Option<f64>),
    Count(Option<u64>),
    Counts(Option<&'a [usize]>),
    Text(Option<&'a str>),
    Names(Option<&'a [String]>),
    /// A flag or a choice: serde has checked it.
    Checked,
}

/// One key: its dotted path, its kind, whether null is allowed, and how to read it.
pub struct Key<T: 'static> {
    pub path: &'static str,
    pub kind: Kind,
    pub nullable: bool,
    pub get: fn(&T) -> Value<'_>,
}

impl<T> Key<T> {
    /// Why the key's value in `config` is out of its range, if it is.
    pub fn refusal(&self, config: &T) -> Option<String> {
        let value = (self.get)(config);
        let expected = self.expected();
        let got = |shown: String| Some(format!("expected {expected}, got {shown}"));
        match (self.kind, value) {
            (_, Value::Real(None) | Value::Count(None) | Value::Text(None))
            | (_, Value::Counts(None) | Value::Names(None))
                if self.nullable =>
            {
                None
            }
            (Kind::Real { low, high, .. }, Value::Real(Some(x))) => {
                let above = match low {
                    Bound::Unbounded => true,
                    Bound::Open(a) => x > a,
                    Bound::Closed(a) => x >= a,
                };
                let below = match high {
                    Bound::Unbounded => true,
                    Bound::Open(b) => x < b,
                    Bound::Closed(b) => x <= b,
                };
                (!(x.is_finite() && above && below))
                    .then(|| got(x.to_string()))
                    .flatten()
            }
            (Kind::Count { min, max, .. }, Value::Count(Some(n))) => (n < min
                || max.is_some_and(|max| n > max))
            .then(|| got(n.to_string()))
            .flatten(),
            (Kind::Counts { max_len }, Value::Counts(Some(list))) => {
                (list.is_empty() || list.len() > max_len || list.contains(&0))
                    .then(|| got(format!("{list:?}")))
                    .flatten()
            }
            (Kind::Text | Kind::Path, Value::Text(Some(text))) => text
                .trim()
                .is_empty()
                .then(|| got(format!("{text:?}")))
                .flatten(),
            (Kind::Names, Value::Names(Some(names))) => names
                .iter()
                .position(|n| n.trim().is_empty())
                .and_then(|i| got(format!("{:?} as entry {}", names[i], i + 1))),
            (Kind::Pattern, Value::Text(Some(pattern))) => match regex::Regex::new(pattern) {
                Ok(re) if re.captures_len() == 2 => None,
                Ok(_) => got(format!("{pattern:?}")),
                Err(e) => Some(format!("not a regular expression: {e}")),
            },
            (Kind::Flag | Kind::Choice, Value::Checked) => None,
            (kind, value) => Some(format!(
                "the schema reads this key as {kind:?}, its value as {value:?}"
            )),
        }
    }

    /// What the key accepts, in words.
    pub fn expected(&self) -> String {
        let null = if self.nullable { "null or " } else { "" };
        let with_unit = |text: String, unit: &str| {
            if unit.is_empty() {
                text
            } else {
                format!("{text} {unit}")
            }
        };
        let what = match self.kind {
            Kind::Real { low, high, unit } => {
                let range = match (low, high) {
                    (Bound::Unbounded, Bound::Unbounded) => "a finite number".to_string(),
                    (Bound::Open(a), Bound::Unbounded) => format!("a finite number > {a}"),
                    (Bound::Closed(a), Bound::Unbounded) => format!("a finite number ≥ {a}"),
                    (Bound::Unbounded, Bound::Open(b)) => format!("a number < {b}"),
                    (Bound::Unbounded, Bound::Closed(b)) => format!("a number ≤ {b}"),
                    (low, high) => {
                        let (open, a) = match low {
                            Bound::Open(a) => ('(', a),
                            Bound::Closed(a) => ('[', a),
                            Bound::Unbounded => ('(', f64::NEG_INFINITY),
                        };
                        let (close, b) = match high {
                            Bound::Open(b) => (')', b),
                            Bound::Closed(b) => (']', b),
                            Bound::Unbounded => (')', f64::INFINITY),
                        };
                        format!("a number in {open}{a}, {b}{close}")
                    }
                };
                with_unit(range, unit)
            }
            Kind::Count { min, max, unit } => match max {
                Some(max) => with_unit(format!("a whole number from {min} to {max}"), unit),
                None => with_unit(format!("a whole number ≥ {min}"), unit),
            },
            Kind::Counts { max_len } => {
                format!("a list of 1 to {max_len} whole numbers, each ≥ 1")
            }
            Kind::Flag => "true or false".into(),
            Kind::Choice => "one of its names".into(),
            Kind::Text => "a non-empty name".into(),
            Kind::Path => "a non-empty path".into(),
            Kind::Names => "a list of non-empty entries".into(),
            Kind::Pattern => "a regular expression with exactly one capture group".into(),
        };
        format!("{null}{what}")
    }
}

/// The first key of `keys` whose value in `config` is out of range, as a [`RangeError`] at
/// `prefix` + its path.
pub fn check<T>(keys: &[Key<T>], config: &T, prefix: &str) -> Result<(), RangeError> {
    for key in keys {
        if let Some(message) = key.refusal(config) {
            return Err(RangeError {
                path: format!("{prefix}{}", key.path),
                message,
            });
        }
    }
    Ok(())
}

const fn real<T>(
    path: &'static str,
    low: Bound,
    high: Bound,
    unit: &'static str,
    get: fn(&T) -> Value<'_>,
) -> Key<T> {
    Key {
        path,
        kind: Kind::Real { low, high, unit },
        nullable: false,
        get,
    }
}

const fn count<T>(
    path: &'static str,
    min: u64,
    max: Option<u64>,
    unit: &'static str,
    get: fn(&T) -> Value<'_>,
) -> Key<T> {
    Key {
        path,
        kind: Kind::Count { min, max, unit },
        nullable: false,
        get,
    }
}

const fn other<T>(path: &'static str, kind: Kind, get: fn(&T) -> Value<'_>) -> Key<T> {
    Key {
        path,
        kind,
        nullable: false,
        get,
    }
}

const fn nullable<T>(key: Key<T>) -> Key<T> {
    Key {
        nullable: true,
        ..key
    }
}

fn whole(n: usize) -> Value<'static> {
    Value::Count(Some(n as u64))
}

fn maybe_whole(n: Option<usize>) -> Value<'static> {
    Value::Count(n.map(|n| n as u64))
}

const CHECKED: fn(&RunSpec) -> Value<'_> = |_| Value::Checked;

use Bound::{Closed, Open, Unbounded};

/// A positive real (`> 0`) in `unit`.
const fn positive<T>(path: &'static str, unit: &'static str, get: fn(&T) -> Value<'_>) -> Key<T> {
    real(path, Open(0.0), Unbounded, unit, get)
}

/// A real `≥ 0` in `unit`.
const fn non_negative<T>(
    path: &'static str,
    unit: &'static str,
    get: fn(&T) -> Value<'_>,
) -> Key<T> {
    real(path, Closed(0.0), Unbounded, unit, get)
}

/// A probability of dropping a unit: in [0, 1).
const fn dropout<T>(path: &'static str, get: fn(&T) -> Value<'_>) -> Key<T> {
    real(path, Closed(0.0), Open(1.0), "", get)
}

/// A network width, depth or kernel: null (the preset's) or at least 1.
const fn knob(path: &'static str, get: fn(&RunSpec) -> Value<'_>) -> Key<RunSpec> {
    nullable(count(path, 1, None, "", get))
}

/// Every key of a run config (`defaults.yaml`), in its order. `preset` is the grid's: it
/// selects layers and is gone before a run config is read (`spec::grid` checks its names).
pub const RUN_KEYS: &[Key<RunSpec>] = &[
    nullable(other("dataset.manifest", Kind::Text, |s| {
        Value::Text(s.dataset.manifest.as_deref())
    })),
    other("dataset.format", Kind::Choice, CHECKED),
    nullable(other("dataset.root", Kind::Path, |s| {
        Value::Text(s.dataset.root.as_deref())
    })),
    nullable(other("dataset.subject_pattern", Kind::Pattern, |s| {
        Value::Text(s.dataset.subject_pattern.as_deref())
    })),
    other("dataset.unseen_subjects", Kind::Names, |s| {
        Value::Names(Some(&s.dataset.unseen_subjects))
    }),
    nullable(other("dataset.split_lists", Kind::Path, |s| {
        Value::Text(s.dataset.split_lists.as_deref())
    })),
    other("dataset.split_lists_partial", Kind::Flag, CHECKED),
    other("dataset.official_split", Kind::Flag, CHECKED),
    positive("dataset.max_gap_s", "s", |s| {
        Value::Real(Some(s.dataset.max_gap_s))
    }),
    positive("dataset.min_segment_s", "s", |s| {
        Value::Real(Some(s.dataset.min_segment_s))
    }),
    nullable(positive("dataset.expected_rate_hz", "Hz", |s| {
        Value::Real(s.dataset.expected_rate_hz)
    })),
    nullable(other("dataset.expected_subjects", Kind::Names, |s| {
        Value::Names(s.dataset.expected_subjects.as_deref())
    })),
    count("dataset.subjects", 1, None, "subject(s)", |s| {
        whole(s.dataset.subjects)
    }),
    count("dataset.seen_subjects", 1, None, "subject(s)", |s| {
        whole(s.dataset.seen_subjects)
    }),
    count("dataset.sequences_per_subject", 1, None, "", |s| {
        whole(s.dataset.sequences_per_subject)
    }),
    positive("dataset.duration_s", "s", |s| {
        Value::Real(Some(s.dataset.duration_s))
    }),
    real("dataset.rate_hz", Closed(10.0), Closed(2000.0), "Hz", |s| {
        Value::Real(Some(s.dataset.rate_hz))
    }),
    count("dataset.seed", 0, None, "", |s| {
        Value::Count(Some(s.dataset.seed))
    }),
    count("preprocess.window", 16, None, "samples", |s| {
        whole(s.preprocess.window)
    }),
    count("preprocess.train_step", 1, None, "samples", |s| {
        whole(s.preprocess.train_step)
    }),
    other("preprocess.random_shift", Kind::Flag, CHECKED),
    other("preprocess.random_yaw", Kind::Flag, CHECKED),
    other("preprocess.orientation_train", Kind::Choice, CHECKED),
    other("preprocess.orientation_test", Kind::Choice, CHECKED),
    real(
        "preprocess.device_max_error_deg",
        Closed(0.0),
        Closed(180.0),
        "°",
        |s| Value::Real(Some(s.preprocess.device_max_error_deg)),
    ),
    other("preprocess.frame_rotation", Kind::Choice, CHECKED),
    non_negative("preprocess.bias_acc", "m/s² (0 disables)", |s| {
        Value::Real(Some(s.preprocess.bias_acc))
    }),
    non_negative("preprocess.bias_gyro", "rad/s (0 disables)", |s| {
        Value::Real(Some(s.preprocess.bias_gyro))
    }),
    count("preprocess.eval_step", 1, None, "samples", |s| {
        whole(s.preprocess.eval_step)
    }),
    other("model.name", Kind::Choice, CHECKED),
    other("model.preset", Kind::Choice, CHECKED),
    nullable(dropout("model.dropout", |s| Value::Real(s.model.dropout))),
    knob("model.ctin.width", |s| maybe_whole(s.model.ctin.width)),
    knob("model.ctin.heads", |s| maybe_whole(s.model.ctin.heads)),
    knob("model.ctin.feed_forward", |s| {
        maybe_whole(s.model.ctin.feed_forward)
    }),
    knob("model.ctin.bottleneck", |s| {
        maybe_whole(s.model.ctin.bottleneck)
    }),
    knob("model.ctin.encoder_blocks", |s| {
        maybe_whole(s.model.ctin.encoder_blocks)
    }),
    knob("model.ctin.decoder_layers", |s| {
        maybe_whole(s.model.ctin.decoder_layers)
    }),
    knob("model.ctin.kernel", |s| maybe_whole(s.model.ctin.kernel)),
    knob("model.ctin.groups", |s| maybe_whole(s.model.ctin.groups)),
    nullable(dropout("model.ctin.decoder_dropout", |s| {
        Value::Real(s.model.ctin.decoder_dropout)
    })),
    other("model.ctin.covariance", Kind::Choice, CHECKED),
    other("model.ctin.temporal_input", Kind::Choice, CHECKED),
    other("model.ctin.local_weights", Kind::Choice, CHECKED),
    other("model.ctin.feed_forward_activation", Kind::Choice, CHECKED),
    knob("model.r_resnet.base_planes", |s| {
        maybe_whole(s.model.r_resnet.base_planes)
    }),
    knob("model.r_resnet.fc_width", |s| {
        maybe_whole(s.model.r_resnet.fc_width)
    }),
    knob("model.r_resnet.heads", |s| {
        maybe_whole(s.model.r_resnet.heads)
    }),
    other("model.r_resnet.local_weights", Kind::Choice, CHECKED),
    nullable(other(
        "model.r_tcn.channels",
        Kind::Counts { max_len: 16 },
        |s| Value::Counts(s.model.r_tcn.channels.as_deref()),
    )),
    knob("model.r_tcn.kernel", |s| maybe_whole(s.model.r_tcn.kernel)),
    other("model.r_tcn.weight_norm", Kind::Flag, CHECKED),
    knob("model.r_lstm.hidden", |s| {
        maybe_whole(s.model.r_lstm.hidden)
    }),
    knob("model.r_lstm.layers", |s| {
        maybe_whole(s.model.r_lstm.layers)
    }),
    other("loss", Kind::Choice, CHECKED),
    count("train.epochs", 1, None, "epoch(s)", |s| {
        whole(s.train.epochs)
    }),
    count("train.batch_size", 1, None, "window(s)", |s| {
        whole(s.train.batch_size)
    }),
    positive("train.lr", "", |s| Value::Real(Some(s.train.lr))),
    non_negative("train.weight_decay", "", |s| {
        Value::Real(Some(s.train.weight_decay))
    }),
    positive("train.adam_epsilon", "", |s| {
        Value::Real(Some(s.train.adam_epsilon))
    }),
    count("train.patience", 0, None, "epoch(s)", |s| {
        whole(s.train.patience)
    }),
    non_negative("train.min_delta", "", |s| {
        Value::Real(Some(s.train.min_delta))
    }),
    nullable(count("train.max_windows_per_epoch", 1, None, "", |s| {
        maybe_whole(s.train.max_windows_per_epoch)
    })),
    count("train.nll_warmup_epochs", 0, None, "epoch(s)", |s| {
        whole(s.train.nll_warmup_epochs)
    }),
    count("train.min_epochs", 0, None, "epoch(s)", |s| {
        whole(s.train.min_epochs)
    }),
    other("train.lr_schedule", Kind::Choice, CHECKED),
    real("train.lr_factor", Open(0.0), Open(1.0), "", |s| {
        Value::Real(Some(s.train.lr_factor))
    }),
    count("train.lr_patience", 0, None, "epoch(s)", |s| {
        whole(s.train.lr_patience)
    }),
    non_negative("train.lr_min", "", |s| Value::Real(Some(s.train.lr_min))),
    count(
        "train.checkpoint_every",
        0,
        None,
        "epoch(s) (0: never)",
        |s| whole(s.train.checkpoint_every),
    ),
    nullable(other("train.init_from", Kind::Text, |s| {
        Value::Text(s.train.init_from.as_deref())
    })),
    nullable(positive("train.max_wall_s", "s", |s| {
        Value::Real(s.train.max_wall_s)
    })),
    other("train.select_on", Kind::Choice, CHECKED),
    other("train.global_pos", Kind::Choice, CHECKED),
    other("eval.convention", Kind::Choice, CHECKED),
    positive("eval.rte_seconds", "s", |s| {
        Value::Real(Some(s.eval.rte_seconds))
    }),
    positive("eval.drte_metres", "m", |s| {
        Value::Real(Some(s.eval.drte_metres))
    }),
    non_negative("eval.perturb.gyro_bias_rad_s", "rad/s", |s| {
        Value::Real(Some(s.eval.perturb.gyro_bias_rad_s))
    }),
    non_negative("eval.perturb.acc_bias_m_s2", "m/s²", |s| {
        Value::Real(Some(s.eval.perturb.acc_bias_m_s2))
    }),
    non_negative("eval.perturb.gyro_noise_rad_s", "rad/s", |s| {
        Value::Real(Some(s.eval.perturb.gyro_noise_rad_s))
    }),
    non_negative("eval.perturb.acc_noise_m_s2", "m/s²", |s| {
        Value::Real(Some(s.eval.perturb.acc_noise_m_s2))
    }),
    // At least one sample in ten kept: past that there is nothing left to navigate with.
    real(
        "eval.perturb.dropped_share",
        Closed(0.0),
        Closed(0.9),
        "",
        |s| Value::Real(Some(s.eval.perturb.dropped_share)),
    ),
    other("baseline.sins.attitude", Kind::Choice, CHECKED),
    positive("baseline.sins.gravity", "m/s²", |s| {
        Value::Real(Some(s.baseline.sins.gravity))
    }),
    positive("baseline.pdr.stride_m", "m", |s| {
        Value::Real(Some(s.baseline.pdr.stride_m))
    }),
    positive("baseline.pdr.lowpass_hz", "Hz", |s| {
        Value::Real(Some(s.baseline.pdr.lowpass_hz))
    }),
    positive("baseline.pdr.min_step_s", "s", |s| {
        Value::Real(Some(s.baseline.pdr.min_step_s))
    }),
    positive("baseline.pdr.max_step_s", "s", |s| {
        Value::Real(Some(s.baseline.pdr.max_step_s))
    }),
    non_negative("baseline.pdr.min_jerk", "", |s| {
        Value::Real(Some(s.baseline.pdr.min_jerk))
    }),
    count("baseline.pdr.history", 1, None, "step(s)", |s| {
        whole(s.baseline.pdr.history)
    }),
    non_negative("baseline.pdr.align_seconds", "s", |s| {
        Value::Real(Some(s.baseline.pdr.align_seconds))
    }),
    count("baseline.ridi.features", 1, None, "", |s| {
        whole(s.baseline.ridi.features)
    }),
    positive("baseline.ridi.bandwidth", "", |s| {
        Value::Real(Some(s.baseline.ridi.bandwidth))
    }),
    non_negative("baseline.ridi.ridge", "", |s| {
        Value::Real(Some(s.baseline.ridi.ridge))
    }),
    count("baseline.ridi.max_train_windows", 1, None, "", |s| {
        whole(s.baseline.ridi.max_train_windows)
    }),
    other("baseline.ridi.per_attachment", Kind::Flag, CHECKED),
    nullable(other("test_on", Kind::Text, |s| {
        Value::Text(s.test_on.as_ref().map(|t| t.manifest.as_str()))
    })),
    other("preset", Kind::Choice, CHECKED),
    count("seed", 0, None, "", |s| Value::Count(Some(s.seed))),
    count("threads", 1, Some(256), "", |s| whole(s.threads)),
];

const POLICY_CHECKED: fn(&Policy) -> Value<'_> = |_| Value::Checked;

/// Every key of a grid's `policy:` (and of the command line's policy options).
pub const POLICY_KEYS: &[Key<Policy>] = &[
    nullable(count("cores", 1, None, "core(s)", |p| maybe_whole(p.cores))),
    other("executor", Kind::Choice, POLICY_CHECKED),
    nullable(positive("timeout_s", "s", |p| Value::Real(p.timeout_s))),
    count("retries", 0, None, "", |p| whole(p.retries)),
    other("fail_fast", Kind::Flag, POLICY_CHECKED),
    other("order", Kind::Choice, POLICY_CHECKED),
    other("sbatch_args", Kind::Names, |p| {
        Value::Names(Some(&p.sbatch_args))
    }),
    // Slurm checks time limits about every 30 s: a shorter warning may come with the kill
    // itself. Its `--signal` takes at most 65535 s.
    count("slurm_warning_s", 30, Some(65535), "s", |p| {
        Value::Count(Some(p.slurm_warning_s))
    }),
];
