//! The networks as built: output shapes, the paper's parameter counts, seeded initial weights,
//! FLOP counts, and the architecture knobs checked at plan time.

use burn::tensor::{Device, Tensor, TensorData};
use ctin_exp::model::{Network, Noise};
use ctin_exp::model::{init_network, trainable_params};
use ctin_exp::spec::{Grid, ModelKind, ModelSpec, SizePreset};
use std::path::Path;

fn forward_shape(kind: ModelKind, window: usize) -> [usize; 3] {
    let device = Device::flex();
    let spec = ModelSpec::new(kind, SizePreset::Tiny);
    let network = Network::init(&spec, window, 0, &device).unwrap();
    let input = Tensor::<3>::from_data(
        TensorData::new(vec![0.1f32; 3 * 6 * window], [3, 6, window]),
        &device,
    );
    network.forward(input, &mut Noise::Eval).dims()
}

#[test]
fn output_shapes() {
    assert_eq!(forward_shape(ModelKind::RResnet, 200), [3, 2, 1]);
    assert_eq!(forward_shape(ModelKind::RResnet, 64), [3, 2, 1]);
    assert_eq!(forward_shape(ModelKind::RResnetAtts, 200), [3, 2, 1]);
    assert_eq!(forward_shape(ModelKind::RResnetAtts, 64), [3, 2, 1]);
    assert_eq!(forward_shape(ModelKind::RTcn, 200), [3, 2, 200]);
    assert_eq!(forward_shape(ModelKind::RLstm, 200), [3, 2, 200]);
    assert_eq!(forward_shape(ModelKind::Ctin, 200), [3, 2, 200]);
    assert_eq!(forward_shape(ModelKind::CtinConv, 64), [3, 2, 64]);
}

#[test]
fn paper_presets_have_the_papers_parameter_counts() {
    // Table 3 of the paper, at window 200 (trainable parameters; batch-norm running statistics
    // are not counted).
    let device = Device::flex().autodiff();
    for (kind, expected) in [(ModelKind::RResnet, 4_634_882), (ModelKind::RLstm, 205_832)] {
        let spec = ModelSpec::new(kind, SizePreset::Paper);
        let network = Network::init(&spec, 200, 0, &device).unwrap();
        assert_eq!(trainable_params(&network), expected, "{}", kind.name());
    }
    // CTIN: the paper states 0.557 M and leaves widths open; the `paper` preset's choices land
    // near it, and CTIN-Conv (no attention) is smaller.
    let count = |kind| {
        let spec = ModelSpec::new(kind, SizePreset::Paper);
        trainable_params(&Network::init(&spec, 200, 0, &device).unwrap())
    };
    let (ctin, conv) = (count(ModelKind::Ctin), count(ModelKind::CtinConv));
    eprintln!("CTIN paper preset: {ctin} parameters; CTIN-Conv: {conv}");
    assert!(
        (400_000..700_000).contains(&ctin),
        "CTIN has {ctin} parameters"
    );
    assert!(conv < ctin);
    let atts = count(ModelKind::RResnetAtts);
    eprintln!("R-ResNet-Atts paper preset: {atts} parameters");
    assert!(atts > 4_634_882, "the attention adds to R-ResNet: {atts}");
}

#[test]
fn resnet_output_length_matches_ronin() {
    let config = ctin_exp::model::resnet1d::ResNet1dConfig::preset(SizePreset::Paper, 200, None);
    assert_eq!(config.output_length(), 200 / 32 + 1);
    let tcn = ctin_exp::model::tcn::TcnConfig::preset(SizePreset::Paper, None);
    assert!(tcn.receptive_field() >= 200);
}

#[test]
fn initial_weights_depend_on_the_seed_only() {
    let grid = Grid::parse(
        Path::new("g.yaml"),
        "name: g\nbase: { model: { preset: tiny } }\n".into(),
    )
    .unwrap();
    let spec = grid.resolve(&[], 3).unwrap();
    let device = Device::flex().autodiff();
    let a = init_network(&spec, &device).unwrap();
    let b = init_network(&spec, &device).unwrap();
    let input =
        Tensor::<3>::from_data(TensorData::new(vec![0.3f32; 6 * 200], [1, 6, 200]), &device);
    let ya = a
        .forward(input.clone(), &mut Noise::Eval)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let yb = b
        .forward(input, &mut Noise::Eval)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(ya, yb);
    assert!(trainable_params(&a) > 1000);
}

#[test]
fn flop_counts_match_hand_counts() {
    use ctin_exp::model::flops;
    let spec = |kind, preset| ModelSpec::new(kind, preset);
    let count = |kind, preset, window| Network::flops(&spec(kind, preset), window).unwrap();
    // R-LSTM at the paper's 3 × 100 over 200 samples: four gates of input and recurrent
    // products per layer and step, then the 100 → 10 → 2 head per sample.
    let lstm = 2 * 200 * (4 * 100 * (6 + 100) + 2 * 4 * 100 * (100 + 100) + 100 * 10 + 10 * 2);
    assert_eq!(count(ModelKind::RLstm, SizePreset::Paper, 200), lstm as u64);
    // R-TCN at the tiny widths [8, 16, 16, 16, 8], k = 3: two convolutions per block, a 1×1
    // shortcut where the width changes, a 8 → 2 head, all per sample.
    let widths = [6, 8, 16, 16, 16, 8];
    let per_sample: usize = widths
        .windows(2)
        .map(|w| 3 * w[0] * w[1] + 3 * w[1] * w[1] + if w[0] != w[1] { w[0] * w[1] } else { 0 })
        .sum::<usize>()
        + 8 * 2;
    assert_eq!(
        count(ModelKind::RTcn, SizePreset::Tiny, 100),
        2 * 100 * per_sample as u64
    );
    // The helpers on a grouped convolution and an attention product.
    assert_eq!(flops::conv1d(8, 16, 3, 4, 10), 2 * 2 * 3 * 16 * 10);
    assert_eq!(flops::attention(5, 7, 4), 2 * 2 * 5 * 7 * 4);
    // Per-sample models grow linearly with the window; attention grows faster.
    for kind in [ModelKind::RTcn, ModelKind::RLstm] {
        assert_eq!(
            count(kind, SizePreset::Cpu, 400),
            2 * count(kind, SizePreset::Cpu, 200)
        );
    }
    assert!(
        count(ModelKind::Ctin, SizePreset::Cpu, 400)
            > 2 * count(ModelKind::Ctin, SizePreset::Cpu, 200)
    );
    // The attention variants cost more than the convolutional ones they ablate.
    for preset in [SizePreset::Tiny, SizePreset::Paper] {
        assert!(count(ModelKind::Ctin, preset, 200) > count(ModelKind::CtinConv, preset, 200));
        assert!(
            count(ModelKind::RResnetAtts, preset, 200) > count(ModelKind::RResnet, preset, 200)
        );
    }
    for kind in [
        ModelKind::Ctin,
        ModelKind::CtinConv,
        ModelKind::RResnet,
        ModelKind::RResnetAtts,
        ModelKind::RTcn,
        ModelKind::RLstm,
    ] {
        eprintln!(
            "{} paper preset, window 200: {:.4} GFLOPs",
            kind.name(),
            count(kind, SizePreset::Paper, 200) as f64 / 1e9
        );
    }
    assert_eq!(
        Network::flops(&spec(ModelKind::Pdr, SizePreset::Cpu), 200),
        None
    );
}

#[test]
fn architecture_knobs_are_grid_keys_and_checked_at_plan_time() {
    let grid = |extra: &str| {
        let text = format!("name: g\nbase: {{ model: {{ preset: tiny }} }}\n{extra}");
        Grid::parse(Path::new("knobs.yaml"), text).and_then(|g| ctin_exp::plan::expand(&g))
    };
    let params = |run: &ctin_exp::plan::PlannedRun| {
        let device = Device::flex().autodiff();
        trainable_params(&init_network(&run.spec, &device).unwrap())
    };
    // An axis over a knob is an architecture ablation: each value builds a different network.
    let plan = grid(
        "axes:\n  model.name: [ctin]\n  model.ctin.decoder_layers: [1, 2]\n  model.ctin.heads: [2, 4]\n",
    )
    .unwrap();
    assert_eq!(plan.runs.len(), 4);
    let counts: Vec<usize> = plan.runs.iter().map(params).collect();
    assert!(
        counts[2] > counts[0],
        "a second decoder layer adds parameters: {counts:?}"
    );
    assert_eq!(
        counts[0], counts[1],
        "heads split the width without new parameters"
    );
    let plan = grid("axes:\n  model.name: [r_tcn]\n  model.r_tcn.channels: [[8, 8], [8, 8, 8]]\n")
        .unwrap();
    let counts: Vec<usize> = plan.runs.iter().map(params).collect();
    assert!(counts[1] > counts[0], "{counts:?}");
    let plan = grid("axes:\n  model.name: [r_resnet, r_resnet_atts]\n").unwrap();
    let counts: Vec<usize> = plan.runs.iter().map(params).collect();
    assert!(
        counts[1] > counts[0],
        "the attention adds parameters: {counts:?}"
    );
    let plan = grid("axes:\n  model.name: [r_lstm]\n  model.r_lstm.layers: [1, 2]\n").unwrap();
    let counts: Vec<usize> = plan.runs.iter().map(params).collect();
    assert!(counts[1] > counts[0], "{counts:?}");
    // The covariance parametrisation changes what the head means, not its size.
    let plan =
        grid("axes:\n  model.name: [ctin]\n  model.ctin.covariance: [log_sigma, log_variance]\n")
            .unwrap();
    let counts: Vec<usize> = plan.runs.iter().map(params).collect();
    assert_eq!(counts[0], counts[1]);

    // Knob values that burn would only reject at the first forward pass are refused at plan
    // time, naming the key.
    for (extra, expected) in [
        (
            "axes:\n  model.name: [ctin]\n  model.ctin.heads: [3]\n",
            "model.ctin.heads",
        ),
        (
            "axes:\n  model.name: [ctin]\n  model.ctin.kernel: [4]\n",
            "model.ctin.kernel",
        ),
        (
            "axes:\n  model.name: [ctin]\n  model.ctin.groups: [3]\n",
            "model.ctin.groups",
        ),
        (
            "axes:\n  model.name: [r_tcn]\n  model.r_tcn.channels: [[]]\n",
            "model.r_tcn.channels",
        ),
        (
            "axes:\n  model.name: [r_resnet_atts]\n  model.r_resnet.base_planes: [6]\n",
            "model.r_resnet.base_planes",
        ),
        (
            "axes:\n  model.name: [r_lstm]\n  model.r_lstm.hidden: [0]\n",
            "model.r_lstm.hidden",
        ),
        (
            "axes:\n  model.name: [ctin]\n  model.ctin.covariance: [log_var]\n",
            "log_variance",
        ),
    ] {
        let error = grid(extra).unwrap_err().to_string();
        assert!(
            error.contains("knobs.yaml:") && error.contains(expected),
            "{extra}: {error}"
        );
    }
    // The same knobs on a model that does not use them change nothing but the id.
    let plan = grid("axes:\n  model.name: [r_lstm]\n  model.ctin.heads: [2, 4]\n").unwrap();
    let counts: Vec<usize> = plan.runs.iter().map(params).collect();
    assert_eq!(counts[0], counts[1]);
}

#[test]
fn weights_written_after_training_batches_hold_every_running_statistics_update() {
    // A run stopped mid-epoch writes its weights right after a training batch: the batch norms'
    // running statistics must be the ones the next batch would blend into, or the resumed run
    // evaluates with other statistics than the uninterrupted one.
    use burn::module::Module;
    use ctin_exp::model::{load_network, network_bytes};
    use rand::SeedableRng;
    let device = Device::flex().autodiff();
    let spec = ModelSpec::new(ModelKind::RResnet, SizePreset::Tiny);
    let network = Network::init(&spec, 64, 0, &device).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let batch = |step: usize| {
        let values: Vec<f32> = (0..4 * 6 * 64)
            .map(|i| ((i * 7 + step * 13) % 17) as f32 * 0.1 - 0.5)
            .collect();
        Tensor::<3>::from_data(TensorData::new(values, [4, 6, 64]), &device)
    };
    // Training steps as the trainer takes them: forward, backward, the optimizer's step.
    let spec_run = Grid::parse(
        Path::new("g.yaml"),
        "name: g\nbase: { model: { name: r_resnet, preset: tiny } }\n".into(),
    )
    .unwrap()
    .resolve(&[], 0)
    .unwrap();
    let mut optimizer = ctin_exp::train::trainer::adam(&spec_run);
    let mut network = network;
    for step in 0..3 {
        let output = network.forward(batch(step), &mut Noise::Train(&mut rng));
        let gradients = burn::optim::GradientsParams::from_grads(
            output.powf_scalar(2.0).mean().backward(),
            &network,
        );
        network = optimizer.step(1e-3, network, gradients);
    }
    let bytes = network_bytes(&network).unwrap();
    let restored = load_network(Network::init(&spec, 64, 1, &device).unwrap(), &bytes).unwrap();
    let evaluate = |n: &Network| {
        n.valid()
            .forward(batch(9), &mut Noise::Eval)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap()
    };
    assert_eq!(evaluate(&restored), evaluate(&network));
}
