//! The paper's protocol: a bounded IVL+CNL with selection on a criterion the learned weights
//! cannot move, RoNIN's own losses and widths for its baselines, seen and unseen groups for
//! every paper dataset, the paper's rotation and metric convention in its grids, baselines that
//! see no more ground truth than the paper's, code versions in results, and the cost of a paper
//! grid known before it runs.

use crate::common::{ctin_exp, stderr, stdout, write};
use burn::tensor::{Device, Tensor, TensorData};
use ctin_exp::data::synthetic;
use ctin_exp::data::{Sequence, TestGroup};
use ctin_exp::spec::{Grid, ModelKind, ModelSpec, SizePreset};
use std::path::{Path, PathBuf};

fn value(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

/// One Adam update of a scalar parameter (PyTorch's defaults), in f64.
struct Adam {
    m: f64,
    v: f64,
    t: i32,
}

impl Adam {
    fn step(&mut self, parameter: &mut f64, gradient: f64, lr: f64) {
        self.t += 1;
        self.m = 0.9 * self.m + 0.1 * gradient;
        self.v = 0.999 * self.v + 0.001 * gradient * gradient;
        let m = self.m / (1.0 - 0.9f64.powi(self.t));
        let v = self.v / (1.0 - 0.999f64.powi(self.t));
        *parameter -= lr * m / (v.sqrt() + 1e-8);
    }
}

/// The learned weights s = [s_v, s_c] of `ivl_cnl` trained alone by Adam for `steps` steps on
/// a batch with small errors (σ at the error's size: the unshifted CNL is negative there, as it
/// is at walking speeds), by the library's objective and by the paper's form.
#[test]
fn the_uncertainty_weighted_objective_is_bounded_below_where_the_papers_form_runs_away() {
    use ctin_exp::train::losses::{IVL_CNL_LOWER_BOUND, cnl, ivl, ivl_cnl};
    let device = Device::flex().autodiff();
    let error = 0.2f32;
    let prediction =
        Tensor::<3>::from_data(TensorData::new(vec![error; 2 * 50], [1, 2, 50]), &device);
    let target = Tensor::<3>::zeros([1, 2, 50], &device);
    let log_sigma = Tensor::<3>::ones([1, 2, 50], &device) * (error as f64).ln();
    let l_v = value(ivl(prediction.clone(), target.clone()));
    let l_c = value(cnl(prediction.clone(), log_sigma.clone(), target.clone()));
    // The paper's CNL, ½r²/σ² + ln σ, is negative here; ours is shifted by the clamp's floor.
    let paper_l_c = 0.5 + (error as f64).ln();
    assert!(paper_l_c < 0.0);
    assert!(
        (l_c - (paper_l_c - ctin_exp::model::ctin::MIN_LOG_SIGMA)).abs() < 1e-4,
        "{l_c}"
    );
    assert!(l_c > 0.0);

    let steps = 4000;
    let lr = 5e-3;
    // The library's objective, its gradient from burn's autodiff.
    let mut s = [0.0f64; 2];
    let mut adam = [
        Adam {
            m: 0.0,
            v: 0.0,
            t: 0,
        },
        Adam {
            m: 0.0,
            v: 0.0,
            t: 0,
        },
    ];
    let mut objective = Vec::new();
    for _ in 0..steps {
        let weights = Tensor::<1>::from_data(
            TensorData::new(vec![s[0] as f32, s[1] as f32], [2]),
            &device,
        )
        .require_grad();
        let total = ivl_cnl(
            prediction.clone(),
            log_sigma.clone(),
            target.clone(),
            weights.clone(),
        );
        objective.push(value(total.clone()));
        let gradients = total.backward();
        let grad = weights
            .grad(&gradients)
            .unwrap()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        for k in 0..2 {
            adam[k].step(&mut s[k], grad[k] as f64, lr);
        }
    }
    assert!(
        objective
            .iter()
            .all(|&o| o.is_finite() && o >= IVL_CNL_LOWER_BOUND),
        "bounded below by {IVL_CNL_LOWER_BOUND}: min {:?}",
        objective.iter().copied().fold(f64::INFINITY, f64::min)
    );
    // Each weight settles at its optimum s = ln L (finite, as L > 0), and the objective stops
    // falling: over the last quarter it moves by less than a hundredth.
    // (As the objective reads them: squashed, 6·tanh(s/6).)
    let effective = |s: f64| 6.0 * (s / 6.0).tanh();
    let (s_v, s_c) = (effective(s[0]), effective(s[1]));
    assert!(
        (s_v - l_v.ln()).abs() < 0.05,
        "s_v {s_v} vs ln L_v {}",
        l_v.ln()
    );
    assert!(
        (s_c - l_c.ln()).abs() < 0.05,
        "s_c {s_c} vs ln L_c {}",
        l_c.ln()
    );
    let late = &objective[3 * steps / 4..];
    assert!(
        late[0] - late[late.len() - 1] < 0.01,
        "{:?}",
        (late[0], late.last())
    );

    // The paper's form on the same batch: ∂/∂s_c = ½(1 − e^(−s_c) L_c) > 0 for every s_c, so
    // Adam lowers s_c by about the learning rate every step and the objective has no floor.
    let (mut s_c, mut adam_c) = (
        0.0f64,
        Adam {
            m: 0.0,
            v: 0.0,
            t: 0,
        },
    );
    for _ in 0..steps {
        let gradient = 0.5 * (1.0 - (-s_c).exp() * paper_l_c);
        adam_c.step(&mut s_c, gradient, lr);
    }
    let paper_objective = 0.5 * (-s_c).exp() * paper_l_c + 0.5 * s_c;
    assert!(
        s_c < -15.0 && paper_objective < -1e5,
        "the paper's form runs away: s_c {s_c}, objective {paper_objective}"
    );
}

/// CTIN trained with IVL+CNL for thousands of steps on the synthetic source at a learning rate
/// that would have run the paper's form away: the objective and the learned weights stay finite
/// and bounded, every term is logged per epoch, and the best epoch is the one with the lowest
/// validation velocity MSE (the default `train.select_on`), not the last one because the
/// objective fell.
#[test]
fn ctin_with_ivl_cnl_trains_thousands_of_steps_bounded_and_selects_on_velocity_mse() {
    use ctin_exp::train::losses::{IVL_CNL_LOWER_BOUND, LOG_WEIGHT_MAX, LOG_WEIGHT_MIN};
    let (record, history) = crate::train::train_tiny_with(
        "ctin",
        &[
            ("base:\n", "base:\n  loss: ivl_cnl\n"),
            (
                "train: { epochs: 4, batch_size: 32, patience: 2 }",
                "train: { epochs: 60, batch_size: 8, patience: 60, lr: 0.005, max_windows_per_epoch: 320 }",
            ),
            (
                "preprocess: { train_step: 20, eval_step: 50 }",
                "preprocess: { window: 32, train_step: 16, eval_step: 16 }",
            ),
        ],
    );
    assert_eq!(
        record.status,
        ctin_exp::store::RunStatus::Completed,
        "{:?}",
        record.message
    );
    let steps = history.len() * 320 / 8;
    assert!(steps >= 2000, "{steps} steps");
    let field = |line: &serde_json::Value, key: &str| -> f64 {
        line[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} in {line}"))
    };
    for line in &history {
        for key in ["train_loss", "val_objective"] {
            let v = field(line, key);
            assert!(
                v.is_finite() && v >= IVL_CNL_LOWER_BOUND,
                "{key} {v}: {line}"
            );
        }
        for key in ["s_v", "s_c"] {
            let v = field(line, key);
            assert!((LOG_WEIGHT_MIN..=LOG_WEIGHT_MAX).contains(&v), "{key} {v}");
        }
        for key in ["val_velocity_mse", "val_ivl", "val_cnl"] {
            assert!(field(line, key) >= 0.0, "{key}: {line}");
        }
        assert_eq!(field(line, "val_loss"), field(line, "val_velocity_mse"));
    }
    // The best epoch is the lowest validation velocity MSE's.
    let best = history
        .iter()
        .min_by(|a, b| field(a, "val_velocity_mse").total_cmp(&field(b, "val_velocity_mse")))
        .unwrap();
    assert_eq!(record.best_epoch, Some(field(best, "epoch") as usize));
    assert_eq!(record.best_val_loss, Some(field(best, "val_velocity_mse")));
    // The objective settles: over the last third it falls by less than it did in the first.
    let objective: Vec<f64> = history.iter().map(|l| field(l, "train_loss")).collect();
    let third = objective.len() / 3;
    let early_fall = objective[0] - objective[third];
    let late_fall = objective[2 * third] - objective[objective.len() - 1];
    assert!(
        late_fall < early_fall.max(0.1),
        "still falling: {objective:?}"
    );
}

#[test]
fn the_global_position_loss_is_ronins() {
    use ctin_exp::train::losses::global_pos;
    let device = Device::flex();
    // One window of 4 samples: x errors 1, 2, 3, 4 (y 0). RoNIN drops the first sample and
    // sums the rest: positions 2, 5, 9.
    let prediction = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0], [1, 2, 4]),
        &device,
    );
    let target = Tensor::<3>::zeros([1, 2, 4], &device);
    // full: mean over 2 × 3 of the squared positions.
    let full = value(global_pos(prediction.clone(), target.clone(), None));
    assert!((full - (4.0 + 25.0 + 81.0) / 6.0).abs() < 1e-5, "{full}");
    // part, history 1: displacements over 1 sample, 5 − 2 and 9 − 5, over 2 × 2.
    let part = value(global_pos(prediction, target, Some(1)));
    assert!((part - (9.0 + 16.0) / 4.0).abs() < 1e-5, "{part}");
}

/// RoNIN's pairing of its losses with its models, resolved in the plan: R-LSTM compares whole
/// windows; R-TCN the displacements past its receptive field where the window leaves any, else
/// whole windows; `part` for a model without a receptive field is refused.
#[test]
fn global_pos_modes_follow_ronin_and_impossible_ones_are_refused() {
    use ctin_exp::train::losses::global_pos_history;
    let grid = |model: &str, extra: &str| {
        format!(
            "name: g\nbase:\n  loss: global_pos\n  model: {{ name: {model}, preset: cpu }}\n{extra}"
        )
    };
    let spec = |text: String| {
        Grid::parse(Path::new("g.yaml"), text)
            .unwrap()
            .resolve(&[], 0)
            .unwrap()
    };
    assert_eq!(global_pos_history(&spec(grid("r_lstm", ""))), None);
    // The cpu R-TCN's six blocks see 253 samples: more than the default 200-sample window.
    assert_eq!(global_pos_history(&spec(grid("r_tcn", ""))), None);
    let wide = spec(grid("r_tcn", "  preprocess: { window: 400 }\n"));
    assert_eq!(global_pos_history(&wide), Some(253));
    let refuse = |text: String| {
        ctin_exp::plan::expand(&Grid::parse(Path::new("g.yaml"), text).unwrap())
            .unwrap_err()
            .to_string()
    };
    let error = refuse(grid("r_lstm", "  train: { global_pos: part }\n"));
    assert!(
        error.contains("g.yaml:") && error.contains("only r_tcn"),
        "{error}"
    );
    let error = refuse(grid("r_tcn", "  train: { global_pos: part }\n"));
    assert!(error.contains("receptive field of 253 samples"), "{error}");
    let error = refuse(grid("r_resnet", ""));
    assert!(error.contains("`global_pos` integrates"), "{error}");
}

fn params(kind: ModelKind, edit: impl Fn(&mut ModelSpec)) -> usize {
    let mut spec = ModelSpec::new(kind, SizePreset::Paper);
    edit(&mut spec);
    let network =
        ctin_exp::model::Network::init(&spec, 200, 0, &Device::flex().autodiff()).unwrap();
    ctin_exp::model::trainable_params(&network)
}

/// R-TCN at the paper's width: Table 3's 2.03 M parameters, weight-normalised as RoNIN's; at
/// RoNIN's own widths, exactly the 540,488 parameters of RoNIN's TCN.
#[test]
fn r_tcn_has_table_3s_width_and_ronins_weight_normalised_blocks() {
    assert_eq!(params(ModelKind::RTcn, |_| {}), 2_028_356);
    let ronin = params(ModelKind::RTcn, |s| {
        s.r_tcn.channels = Some(vec![32, 64, 128, 256, 72, 36]);
    });
    assert_eq!(ronin, 540_488);
    // Weight normalisation adds one length per output channel of the two causal convolutions.
    let plain = params(ModelKind::RTcn, |s| {
        s.r_tcn.channels = Some(vec![32, 64, 128, 256, 72, 36]);
        s.r_tcn.weight_norm = false;
    });
    assert_eq!(ronin - plain, 2 * (32 + 64 + 128 + 256 + 72 + 36));
}

/// CTIN at the paper's reading of its text, and its count beside the paper's 557,100 (the
/// remaining difference is explained layer by layer in `model::ctin`'s documentation).
#[test]
fn ctin_follows_the_papers_text_and_its_parameter_count_is_pinned() {
    use ctin_exp::spec::{FeedForwardActivation, LocalWeights, TemporalInput};
    let paper = params(ModelKind::Ctin, |_| {});
    assert_eq!(paper, 467_794);
    // The BiLSTM reads the 6 IMU channels, not the 64-wide embedding: 4·2·32·(64 − 6) fewer.
    let from_embedding = params(ModelKind::Ctin, |s| {
        s.ctin.temporal_input = TemporalInput::Embedding;
    });
    assert_eq!(from_embedding - paper, 4 * 2 * 32 * (64 - 6));
    // The earlier readings (softmax local weights, GELU) change no parameter count: 482,642
    // is the count before this change.
    let earlier = params(ModelKind::Ctin, |s| {
        s.ctin.temporal_input = TemporalInput::Embedding;
        s.ctin.local_weights = LocalWeights::Softmax;
        s.ctin.feed_forward_activation = FeedForwardActivation::Gelu;
    });
    assert_eq!(earlier, 482_642);
}

/// The weight-normalised convolution computes burn's convolution with the weight g·v/‖v‖, and
/// starts as the plain convolution it wraps (g = ‖v‖), values and gradients.
#[test]
fn the_weight_normalised_convolution_is_a_convolution_with_the_normalised_weight() {
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::Conv1dConfig;
    use ctin_exp::model::weight_norm::WeightNormConv1d;
    let device = Device::flex().autodiff();
    let conv = Conv1dConfig::new(3, 4, 3)
        .with_dilation(2)
        .with_padding(PaddingConfig1d::Explicit(4, 0))
        .init(&device);
    let plain = conv.clone();
    let normed = WeightNormConv1d::new(conv);
    let x = Tensor::<3>::from_data(
        TensorData::new(
            (0..2 * 3 * 10)
                .map(|i| ((i * 37 % 11) as f32 - 5.0) / 7.0)
                .collect(),
            [2, 3, 10],
        ),
        &device,
    )
    .require_grad();
    let flat = |t: Tensor<3>| t.into_data().try_into_vec::<f32>().unwrap();
    let a = flat(normed.forward(x.clone()));
    let b = flat(plain.forward(x.clone()));
    assert_eq!(a.len(), b.len());
    for (u, w) in a.iter().zip(&b) {
        assert!((u - w).abs() < 1e-5, "{u} vs {w}");
    }
    let weight = flat(normed.weight());
    let v = flat(plain.weight.val());
    for (u, w) in weight.iter().zip(&v) {
        assert!((u - w).abs() < 1e-6);
    }
    // The input's gradient passes through the normalised weight as through the plain one.
    let ga = flat(x.grad(&normed.forward(x.clone()).sum().backward()).unwrap());
    let gb = flat(x.grad(&plain.forward(x.clone()).sum().backward()).unwrap());
    for (u, w) in ga.iter().zip(&gb) {
        assert!((u - w).abs() < 1e-4, "{u} vs {w}");
    }
}

/// A walk of the synthetic source at `rate_hz`, `seconds` long.
fn walk(index: u64, seconds: f64, rate_hz: f64) -> Sequence {
    let text = "name: d\nbase:\n  dataset: { subjects: 4, seen_subjects: 4 }\n";
    let spec = Grid::parse(Path::new("d.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let mut subject = synthetic::subjects(&spec).remove((index % 4) as usize);
    subject.sensor = synthetic::SensorModel::ideal();
    synthetic::walk(&subject, "w", seconds, rate_hz, index)
}

/// RoNIN's info.json with neutral calibration.
const RONIN_INFO: &str = r#"{"imu_init_gyro_bias": [0, 0, 0], "imu_acce_bias": [0, 0, 0], "imu_acce_scale": [1, 1, 1], "start_frame": 0, "device": "synthetic"}"#;

fn write_ronin(root: &Path, name: &str, index: u64) {
    let folder = root.join(name);
    ctin_exp::data::ronin::write(&folder, &walk(index, 12.0, 200.0)).unwrap();
    std::fs::write(folder.join("info.json"), RONIN_INFO).unwrap();
}

/// Small trees of the five paper datasets' layouts under `dir`, shaped as their distributions
/// are (RoNIN's listed sequence names, OxIOD's group folders with Train.txt / Test.txt and its
/// multi users, IDOL's building/subset folders, RIDI's subject_attachment names), and the
/// `roots.NAME=PATH` overrides that point the manifests at them.
pub fn paper_dataset_fixtures(dir: &Path) -> Vec<String> {
    let mut k = 0u64;
    let mut next = || {
        k += 1;
        k
    };
    // RIDI: two seen subjects, and RIDI's cross-subject pair.
    let ridi = dir.join("RIDI");
    for name in [
        "dan_bag1",
        "dan_leg1",
        "hang_handheld1",
        "hang_body1",
        "shali_bag1",
        "ruixuan_leg1",
    ] {
        ctin_exp::data::ridi::write(&ridi.join(name), &walk(next(), 12.0, 200.0)).unwrap();
    }
    // OxIOD: handheld with its own lists, pocket without, the four other users.
    let oxiod = dir.join("OxIOD");
    for folder in [
        "handheld/data1",
        "handheld/data2",
        "handheld/data3",
        "handheld/data4",
        "pocket/data1",
        "pocket/data2",
        "pocket/data3",
        "multi users/user2",
        "multi users/user3",
        "multi users/user4",
        "multi users/user5",
    ] {
        ctin_exp::data::oxiod::write(&oxiod.join(folder), &walk(next(), 12.0, 100.0)).unwrap();
    }
    std::fs::write(
        oxiod.join("handheld/Train.txt"),
        "data1\ndata2/syn/imu1.csv\ndata3\n",
    )
    .unwrap();
    std::fs::write(oxiod.join("handheld/Test.txt"), "data4\n").unwrap();
    // RoNIN: a few of the official lists' names (a partial copy).
    let ronin = dir.join("RoNIN");
    for name in ["a001_1", "a001_3", "a002_1", "a000_6", "a001_2", "a006_2"] {
        write_ronin(&ronin, name, next());
    }
    // IDOL: the train and known pools of building 1, its unknown users.
    let idol = dir.join("IDOL");
    let tilt = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.1);
    for file in [
        "building1/train/0.feather",
        "building1/train/1.feather",
        "building1/known/0.feather",
        "building1/known/1.feather",
        "building1/unknown/0.feather",
    ] {
        ctin_exp::data::idol::write(&idol.join(file), &walk(next(), 12.0, 100.0), tilt).unwrap();
    }
    // The CTIN dataset, in the RoNIN layout: seen subjects only.
    let ctin = dir.join("CTIN");
    for name in ["s1_1", "s1_2", "s2_1", "s2_2"] {
        write_ronin(&ctin, name, next());
    }
    [
        ("ridi", ridi),
        ("oxiod", oxiod),
        ("ronin", ronin),
        ("idol", idol),
        ("ctin", ctin),
    ]
    .into_iter()
    .map(|(name, root)| format!("roots.{name}={}", root.display()))
    .chain(["dataset.split_lists_partial=true".to_string()])
    .collect()
}

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments")
}

/// Table 2 planned against the fixture trees: every paper dataset but CTIN's has both test
/// groups, from its own split rule, with the paper's losses, rotation and convention.
#[test]
fn table_2_plans_seen_and_unseen_groups_for_every_paper_dataset_but_ctins() {
    use ctin_exp::data::cache::DatasetCache;
    let dir = tempfile::tempdir().unwrap();
    let overrides = paper_dataset_fixtures(dir.path());
    let plan =
        ctin_exp::commands::load_plan(&experiments().join("table2.yaml"), &overrides).unwrap();
    assert_eq!(plan.runs.len(), 35);
    assert!(plan.runs.iter().all(|r| !r.data_missing()));
    let cache = DatasetCache::new(None);
    let mut groups: std::collections::BTreeMap<String, std::collections::BTreeSet<TestGroup>> =
        Default::default();
    let mut splits_of = std::collections::BTreeMap::new();
    for run in &plan.runs {
        let name = ctin_exp::data::summary::dataset_name(&run.spec.dataset);
        let splits = ctin_exp::data::prepare::split_data(&run.spec, &cache)
            .unwrap_or_else(|e| panic!("{}: {e}", run.label));
        let test: Vec<(TestGroup, String)> = splits
            .test
            .iter()
            .map(|(g, s)| (*g, s.name.clone()))
            .collect();
        groups
            .entry(name.clone())
            .or_default()
            .extend(test.iter().map(|(g, _)| *g));
        splits_of.insert(
            name,
            (
                splits
                    .train
                    .iter()
                    .map(|s| s.name.clone())
                    .collect::<Vec<_>>(),
                splits
                    .val
                    .iter()
                    .map(|s| s.name.clone())
                    .collect::<Vec<_>>(),
                test,
            ),
        );
    }
    let both: std::collections::BTreeSet<TestGroup> = [TestGroup::Seen, TestGroup::Unseen].into();
    for dataset in ["ridi", "oxiod", "ronin", "idol"] {
        assert_eq!(groups[dataset], both, "{dataset}");
    }
    assert_eq!(groups["ctin"], [TestGroup::Seen].into());
    // Each by its own rule: RoNIN's lists, OxIOD's Train.txt / Test.txt and its other users,
    // IDOL's unknown pool, RIDI's cross-subject pair.
    let unseen = |dataset: &str| -> Vec<String> {
        splits_of[dataset]
            .2
            .iter()
            .filter(|(g, _)| *g == TestGroup::Unseen)
            .map(|(_, n)| n.clone())
            .collect()
    };
    assert_eq!(unseen("ronin"), ["a006_2"]);
    let (ronin_train, ronin_val, _) = &splits_of["ronin"];
    assert_eq!(ronin_train, &["a001_1", "a001_3", "a002_1"]);
    assert_eq!(ronin_val, &["a000_6"]);
    assert_eq!(unseen("ridi"), ["ruixuan_leg1", "shali_bag1"]);
    assert_eq!(unseen("idol"), ["building1-unknown-0"]);
    assert_eq!(
        unseen("oxiod"),
        [
            "multi users-user2_imu1",
            "multi users-user3_imu1",
            "multi users-user4_imu1",
            "multi users-user5_imu1"
        ]
    );
    let (oxiod_train, oxiod_val, oxiod_test) = &splits_of["oxiod"];
    let seen_test: Vec<&String> = oxiod_test
        .iter()
        .filter(|(g, _)| *g == TestGroup::Seen)
        .map(|(_, n)| n)
        .collect();
    assert!(seen_test.contains(&&"handheld-data4_imu1".to_string()));
    let listed_train = [
        "handheld-data1_imu1",
        "handheld-data2_imu1",
        "handheld-data3_imu1",
    ];
    for name in listed_train {
        assert!(
            oxiod_train.contains(&name.to_string()) || oxiod_val.contains(&name.to_string()),
            "{name}: listed for training"
        );
    }
    assert!(
        !oxiod_train.contains(&"handheld-data4_imu1".to_string()),
        "Test.txt's recording is never trained on"
    );

    // `ctin-exp plan` says so before anything trains (the tiny widths measure quickly).
    let mut args = vec![
        "plan".to_string(),
        experiments().join("table2.yaml").display().to_string(),
        "model.preset=tiny".into(),
    ];
    args.extend(overrides);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = ctin_exp(dir.path(), &args);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", stderr(&out));
    for line in [
        "ridi: 2 train, 1 validation, 1 seen-test and 2 unseen-test sequences (8:1:1 by sequence, unseen subjects shali, ruixuan)",
        "oxiod: ",
        "ronin: 3 train, 1 validation, 1 seen-test and 1 unseen-test sequences (the lists in ",
        "idol: ",
        "ctin: ",
    ] {
        assert!(text.contains(line), "{line:?} in {text}");
    }
    let split = |dataset: &str| -> String {
        text.lines()
            .find(|l| l.trim_start().starts_with(&format!("{dataset}: ")))
            .unwrap()
            .to_string()
    };
    for dataset in ["ridi", "oxiod", "ronin", "idol"] {
        assert!(
            !split(dataset).contains(" 0 unseen-test"),
            "{}",
            split(dataset)
        );
    }
    assert!(
        split("ctin").contains(" 0 unseen-test"),
        "{}",
        split("ctin")
    );
    assert!(split("oxiod").contains("OxIOD's Train.txt / Test.txt"));
}

/// A listed recording the copy lacks is refused with the list's file and line (unless the
/// copy is declared partial), and OxIOD's lists name recordings by folder or by file.
#[test]
fn split_lists_refuse_recordings_the_copy_lacks() {
    let dir = tempfile::tempdir().unwrap();
    let overrides = paper_dataset_fixtures(dir.path());
    let strict: Vec<String> = overrides
        .iter()
        .filter(|o| !o.starts_with("dataset.split_lists_partial"))
        .cloned()
        .chain([
            "dataset.manifest=ronin".to_string(),
            "model.name=r_resnet".into(),
        ])
        .collect();
    let plan =
        ctin_exp::commands::load_plan(&experiments().join("paper_datasets.yaml"), &strict).unwrap();
    let cache = ctin_exp::data::cache::DatasetCache::new(None);
    let error = ctin_exp::data::prepare::split_data(&plan.runs[0].spec, &cache)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("splits/ronin/list_train.txt:")
            && error.contains("no sequence")
            && error.contains("split_lists_partial"),
        "{error}"
    );
    // An OxIOD list entry that names nothing.
    std::fs::write(
        dir.path().join("OxIOD/handheld/Test.txt"),
        "data4\ndata9/syn/imu1.csv\n",
    )
    .unwrap();
    let oxiod: Vec<String> = overrides
        .iter()
        .cloned()
        .chain(["dataset.manifest=oxiod".to_string()])
        .collect();
    let plan =
        ctin_exp::commands::load_plan(&experiments().join("paper_datasets.yaml"), &oxiod).unwrap();
    let error = ctin_exp::data::prepare::split_data(&plan.runs[0].spec, &cache)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("handheld/Test.txt:2:") && error.contains("data9/syn/imu1.csv"),
        "{error}"
    );
    // A root with no lists at all (the zip's wrapper folder, say) is refused, not split 8:1:1
    // while the plan says OxIOD's lists.
    for file in ["Train.txt", "Test.txt"] {
        std::fs::remove_file(dir.path().join("OxIOD/handheld").join(file)).unwrap();
    }
    let error = ctin_exp::data::prepare::split_data(&plan.runs[0].spec, &cache)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("found no group folder with Train.txt"),
        "{error}"
    );

    // A partial copy passes over names it lacks, never a name listed twice.
    let lists = tempfile::tempdir().unwrap();
    let named = |name: &str| {
        let mut s = walk(1, 12.0, 200.0);
        s.name = name.into();
        s
    };
    write(lists.path(), "list_train.txt", "a\nmissing\na\n");
    write(lists.path(), "list_val.txt", "b\n");
    let error =
        ctin_exp::data::split::split_by_lists(vec![named("a"), named("b")], lists.path(), true)
            .err()
            .unwrap()
            .to_string();
    assert!(
        error.contains("list_train.txt:3:") && error.contains("\"a\""),
        "{error}"
    );
}

fn context(report: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(report.join("context.json")).unwrap()).unwrap()
}

/// The conventions box's value for `key`.
fn convention(context: &serde_json::Value, key: &str) -> String {
    context["conventions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c[0] == key)
        .unwrap_or_else(|| panic!("no {key:?} in the conventions"))[1]
        .as_str()
        .unwrap()
        .to_string()
}

/// Table 2 swept with the mock executor on the fixture trees: the report has all 27 of the
/// paper's rows (9 dataset × group tables × 3 errors) with the paper's value beside each model,
/// in the paper's convention, and says what remains different from the paper.
#[test]
fn a_table_2_sweep_reports_all_27_rows_beside_the_papers_and_every_departure() {
    let dir = tempfile::tempdir().unwrap();
    let mut args: Vec<String> = vec![
        "run".into(),
        experiments().join("table2.yaml").display().to_string(),
        "--executor".into(),
        "mock".into(),
        "--results".into(),
        "results/table2".into(),
    ];
    args.extend(paper_dataset_fixtures(dir.path()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = ctin_exp(dir.path(), &args);
    assert!(run.status.success(), "{}", stderr(&run));
    let context = context(&dir.path().join("reports/table2"));
    let mut rows = 0;
    for paper_row in &ctin_exp::analysis::paper::TABLE_2 {
        let accuracy = context["accuracy"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["dataset"] == paper_row.dataset)
            .unwrap_or_else(|| panic!("no table for {}", paper_row.dataset));
        let group = accuracy["groups"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g["group"] == paper_row.group)
            .unwrap_or_else(|| panic!("{} has no {} group", paper_row.dataset, paper_row.group));
        for (k, model) in ctin_exp::analysis::paper::TABLE_2_MODELS.iter().enumerate() {
            let display = serde_json::from_value::<ModelKind>(serde_json::json!(model))
                .unwrap()
                .display_name();
            let row = group["rows"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| {
                    let method = r["method"].as_str().unwrap();
                    method == display || method.starts_with(&format!("{display} "))
                })
                .unwrap_or_else(|| {
                    panic!("{} {}: no {display}", paper_row.dataset, paper_row.group)
                });
            assert_eq!(
                row["paper"][paper_row.metric],
                format!("{:.2}", paper_row.values[k]),
                "{} {} {display}",
                paper_row.dataset,
                paper_row.group
            );
        }
        rows += 1;
    }
    assert_eq!(rows, 27);
    let groups: usize = context["accuracy"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["groups"].as_array().unwrap().len())
        .sum();
    assert_eq!(groups, 9, "CTIN's dataset has seen subjects only");

    let departures = convention(&context, "departures from the paper");
    for expected in [
        "ivl_cnl is bounded below",
        "early stopping and the best epoch on the validation velocity MSE",
        "CTIN's heads normalise before their linear layer",
        "RIDI regresses velocity by kernel ridge regression",
        "R-TCN's global_pos compares positions over the whole window",
        "ridi's unseen subjects (shali, ruixuan) are our choice",
        "oxiod's unseen subjects (user2, user3, user4, user5) are our choice",
        "train.epochs: 300, a cap of ours",
    ] {
        assert!(
            departures.contains(expected),
            "{expected:?} in {departures}"
        );
    }
    for absent in [
        "per_sample",
        "eval.convention",
        "PDR aligns",
        "model.preset",
    ] {
        assert!(!departures.contains(absent), "{absent:?} in {departures}");
    }
    let truth = convention(&context, "ground truth seen at test");
    assert!(truth.contains("PDR: start position only"), "{truth}");
    assert!(
        truth.contains("SINS: start position and start velocity"),
        "{truth}"
    );
    let paper_columns = convention(&context, "paper's columns");
    assert!(paper_columns.contains("`ronin`"), "{paper_columns}");
    let losses = convention(&context, "loss and selection");
    assert!(
        losses.contains("R-LSTM with global_pos (full)")
            && losses.contains("CTIN with ivl_cnl")
            && losses.contains("R-ResNet with mse"),
        "{losses}"
    );
}

/// A sweep outside the paper's datasets, or in another metric convention, shows none of the
/// paper's figures beside its own: no Table 2 metres, no headline mean improvements, no Table 3
/// times or errors (its parameters and FLOPs, properties of the model, stay).
#[test]
fn the_papers_figures_stand_only_beside_its_datasets_in_its_convention() {
    let dir = tempfile::tempdir().unwrap();
    let synth = ctin_exp(
        dir.path(),
        &[
            "data",
            "synth",
            "datasets/ronin",
            "--grid",
            write(
                dir.path(),
                "small.yaml",
                "name: small\nbase:\n  dataset: { subjects: 3, seen_subjects: 2, sequences_per_subject: 2, duration_s: 20.0 }\n",
            )
            .to_str()
            .unwrap(),
        ],
    );
    assert!(synth.status.success(), "{}", stderr(&synth));
    std::fs::rename(
        dir.path().join("datasets/ronin"),
        dir.path().join("datasets/rooms"),
    )
    .unwrap();
    for (name, convention) in [("rooms", "ronin"), ("ronin", "rmse")] {
        if name == "ronin" {
            std::fs::rename(
                dir.path().join("datasets/rooms"),
                dir.path().join("datasets/ronin"),
            )
            .unwrap();
        }
        write(
            dir.path(),
            &format!("datasets/{name}.yaml"),
            &format!(
                "name: {name}\nformat: ronin\nroot: {name}\nrate_hz: 200\nunseen_subjects: [s02]\n\
                 orientation: {{ train: ground_truth, test: device }}\ntrain_step: 10\n"
            ),
        );
        let grid = format!(
            "name: {name}\nbase:\n  dataset: {{ manifest: {name} }}\n  eval: {{ convention: {convention} }}\n\
             axes:\n  model.name: [ctin, r_resnet]\n  loss: [mse]\nseeds: [1, 2]\n"
        );
        let grid = write(dir.path(), &format!("{name}.yaml"), &grid);
        let run = ctin_exp(
            dir.path(),
            &["run", grid.to_str().unwrap(), "--executor", "mock"],
        );
        assert!(run.status.success(), "{}", stderr(&run));
        let context = context(&dir.path().join("reports").join(name));
        for accuracy in context["accuracy"].as_array().unwrap() {
            for group in accuracy["groups"].as_array().unwrap() {
                for row in group["rows"].as_array().unwrap() {
                    assert_eq!(row["paper"], serde_json::json!([]), "{name}: {row}");
                }
            }
        }
        for mean in context["mean_improvements"].as_array().unwrap() {
            if name == "rooms" {
                assert_eq!(mean["paper_pct"][0], "–", "{name}: {mean}");
            }
        }
        for row in context["efficiency"].as_array().unwrap() {
            assert_eq!(row["paper_errors"][0], "–", "{name}: {row}");
            assert_eq!(row["paper_inference_ms"], "–", "{name}: {row}");
            if row["method"].as_str().unwrap().starts_with("CTIN") {
                assert_eq!(row["paper_params_m"], "0.5571");
            }
        }
    }
}

/// Every result says which code made it; a report that mixes versions warns at its top, and
/// `run --rerun-stale` retrains exactly the runs another version made.
#[test]
fn results_record_their_code_version_and_stale_ones_rerun() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(
        dir.path(),
        "g.yaml",
        "name: g\naxes:\n  model.name: [r_resnet, r_tcn]\nseeds: [1]\n",
    );
    let grid = grid.to_str().unwrap();
    let run = ctin_exp(dir.path(), &["run", grid, "--executor", "mock"]);
    assert!(run.status.success(), "{}", stderr(&run));
    let runs = dir.path().join("results/g/runs");
    let results: Vec<PathBuf> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().path().join("result.json"))
        .collect();
    assert_eq!(results.len(), 2);
    let read = |file: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap()
    };
    let version = read(&results[0])["code_version"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(version, ctin_exp::CODE_VERSION);
    assert!(
        version.starts_with(&format!("{}+git.", ctin_exp::CRATE_VERSION)),
        "built from a git checkout: {version}"
    );
    assert_eq!(
        read(&results[0])["code_fingerprint"],
        ctin_exp::CODE_FINGERPRINT,
        "the product's fingerprint"
    );
    // One result made by other code.
    let mut old = read(&results[0]);
    old["code_version"] = "0.0.9+git.0123456789ab".into();
    old["code_fingerprint"] = "00000000deadbeef".into();
    std::fs::write(&results[0], serde_json::to_string_pretty(&old).unwrap()).unwrap();
    let report = ctin_exp(dir.path(), &["report", "results/g"]);
    assert!(report.status.success(), "{}", stderr(&report));
    let html = std::fs::read_to_string(dir.path().join("reports/g/index.html")).unwrap();
    assert!(
        html.contains("Results of different code versions are mixed")
            && html.contains("0.0.9+git.0123456789ab (code 00000000): 1 run(s)"),
        "the warning names the versions"
    );
    // A plain run keeps it; --rerun-stale retrains it and only it.
    let again = ctin_exp(dir.path(), &["run", grid, "--executor", "mock"]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(read(&results[0])["code_version"], "0.0.9+git.0123456789ab");
    let stale = ctin_exp(
        dir.path(),
        &["run", grid, "--executor", "mock", "--rerun-stale"],
    );
    assert!(stale.status.success(), "{}", stderr(&stale));
    assert!(
        stderr(&stale).contains("1 finished run(s) moved aside"),
        "{}",
        stderr(&stale)
    );
    assert_eq!(read(&results[0])["code_version"], ctin_exp::CODE_VERSION);
    let html = std::fs::read_to_string(dir.path().join("reports/g/index.html")).unwrap();
    assert!(!html.contains("Results of different code versions are mixed"));
    assert!(html.contains(&format!(
        "<code>{} (code {})</code>",
        ctin_exp::CODE_VERSION,
        &ctin_exp::CODE_FINGERPRINT[..8]
    )));
}

/// `plan` of a paper grid whose datasets are missing estimates it from their published sizes,
/// says so, and gives each network's cost per epoch and the wall time on Slurm nodes.
#[test]
fn plan_gives_the_cost_of_a_paper_grid_before_anything_trains() {
    let dir = tempfile::tempdir().unwrap();
    // The tiny widths keep the throughput measurement short; the windows are the paper's.
    let out = ctin_exp(
        dir.path(),
        &[
            "plan",
            experiments().join("table2.yaml").to_str().unwrap(),
            "model.preset=tiny",
            "dataset.manifest=ronin",
        ],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", stderr(&out));
    assert!(
        text.contains("estimated (*) as if: ronin is missing: assumed its published size, 42.7 h"),
        "{text}"
    );
    // 42.7 h at 200 Hz, 80 % seen, 80 % of that for training, at step 10.
    let windows = (42.7 * 3600.0 * 200.0 * 0.8 * 0.8 / 10.0) as usize;
    assert!(
        text.contains(&format!(
            "CTIN on ronin (assumed size): {windows} training windows"
        )),
        "{text}"
    );
    assert!(
        text.contains("on a Slurm cluster of nodes like this one"),
        "{text}"
    );
    assert!(text.contains("64 node(s): "), "{text}");
}
