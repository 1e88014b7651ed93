# Defaults of every run, embedded in the binary and layered first:
#   defaults  <  the grid's `base:`  <  one value of each axis  <  the seed from `seeds:`.
# Every key a grid may set is listed here; a key that is not here is rejected with its file
# position. Values are the paper's where it gives them (REFERENCE.md), ours otherwise.

dataset:
  # A dataset manifest (datasets/<name>.yaml): a name looks in the `datasets/` folder beside the
  # grid's folder, then in ./datasets; a path (with `/` or ending in .yaml) is relative to the
  # grid file. Its settings (format, root, rate, subjects, orientation rule, window step) come
  # before the grid's own: base and axes override them. null = no manifest.
  manifest: null
  # Where the sequences come from: `synthetic` (generated on the fly from `seed`, no files),
  # `ronin` (RoNIN layout: one folder per sequence with data.hdf5 + info.json), `ridi` (RIDI
  # layout: one folder per sequence with processed/data.csv), `asl` (TUM-VI / EuRoC layout:
  # one folder per recording with mav0/imu0/data.csv + ground truth), `oxiod` (OxIOD layout:
  # <group>/<dataN>/syn/imuK.csv + viK.csv) or `idol` (IDOL layout: *.feather files).
  format: synthetic
  # The dataset's folder for every format but `synthetic` (relative paths from the current
  # directory; in a manifest, from the manifest's folder); null for `synthetic`.
  root: null
  # Regular expression with one capture group that extracts the subject from a sequence's name;
  # null = the format's rule (`ronin`: `^(.+)_[^_]+$`, so a001_2 -> a001; `ridi`: `^([^_]+)_`, so
  # dan_bag1 -> dan; `asl`: `^(?:dataset-)?([^_]+)`, so dataset-room1_512_16 -> room1; `oxiod`:
  # `^(?:multi users-)?([^-_]+)`, so handheld-data1_imu2 -> handheld and multi users-user3_imu1 ->
  # user3; `idol`: `^([^-]+)`, so building1-known-walk3 -> building1).
  subject_pattern: null
  # Subjects of a file dataset that are never trained on: the "unseen" test group. The other
  # subjects' sequences are split 8:1:1 into train/val/test.
  unseen_subjects: []
  # A folder of RoNIN-style split lists (list_train.txt, list_val.txt, list_test_seen.txt,
  # list_test_unseen.txt: one sequence name per line) that replace the split by subject; null =
  # split by subject. Relative paths from the current directory.
  split_lists: null
  # With split_lists: pass over listed sequences that the copy of the dataset lacks (a partial
  # copy) instead of refusing them.
  split_lists_partial: false
  # Use the dataset distribution's own split files where its layout has them: OxIOD's
  # Train.txt / Test.txt in each group folder (a ninth of the listed training sequences is
  # validation; groups without lists are split 8:1:1; unseen subjects are tested apart).
  official_split: false
  # Ground truth is never interpolated across a gap longer than this (s): recordings are split
  # there (motion-capture occlusions).
  max_gap_s: 0.25
  # Segments shorter than this after splitting are dropped (s).
  min_segment_s: 20.0
  # The rate every sequence must show in its timestamps (within 5 %), or null for no check. A
  # manifest sets it, so that wrong files or timestamps in the wrong unit are refused.
  expected_rate_hz: null
  # The subjects the files must give, exactly, or null for no check. A manifest sets it, so that
  # an incomplete copy of a dataset is refused rather than silently trained on.
  expected_subjects: null
  # Synthetic source: number of simulated people; each has its own gait and device attachment.
  subjects: 6
  # The first `seen_subjects` subjects are split 8:1:1 into train/val/test by sequence; the others
  # are never trained on and form the "unseen" test split.
  seen_subjects: 4
  # Sequences (walks) recorded per subject.
  sequences_per_subject: 5
  # Length of each walk in seconds.
  duration_s: 60.0
  # IMU sample rate of the simulated device (Hz). Everything downstream reads the rate from the
  # timestamps, so this is the only place it appears.
  rate_hz: 200.0
  # Seed of the synthetic generator (the same seed gives the same subjects, walks and sensor
  # noise) and of the train/val/test split of every format.
  seed: 0

preprocess:
  # Samples per input window (the paper: 200).
  window: 200
  # Stride between training windows, in samples (the paper: 10 for RoNIN/IDOL/CTIN, 20 OxIOD, 50 RIDI).
  train_step: 10
  # Shift each training window start by a uniform random offset in [-step/2, step/2) (RoNIN).
  random_shift: true
  # Rotate each training window by a random angle about the vertical axis (heading augmentation).
  random_yaw: true
  # Orientation used to rotate IMU samples into the navigation frame, per split:
  # `ground_truth` (motion capture / simulation), `device` (the device's own drifting estimate),
  # or `device_if_accurate` (RoNIN's rule: the device estimate where its heading error at the end
  # of the sequence is below `device_max_error_deg`, else the ground truth).
  orientation_train: ground_truth
  orientation_test: device
  # Threshold of `device_if_accurate`, in degrees (RoNIN: 20).
  device_max_error_deg: 20.0
  # `per_sample`: every sample rotated by its own orientation (RoNIN); `window_start`: every
  # sample of a window rotated by the orientation at the window's start (the CTIN paper).
  frame_rotation: per_sample
  # Bias perturbation of training windows: a constant added to each navigation-frame axis, uniform
  # in [-bias_acc, bias_acc] m/s² and [-bias_gyro, bias_gyro] rad/s (the paper: 0.2 and 0.05);
  # 0 disables it.
  bias_acc: 0.2
  bias_gyro: 0.05
  # Stride between evaluation windows, in samples; window predictions are stitched into one
  # velocity per sample (see README "Evaluation").
  eval_step: 10

model:
  # Architecture: `ctin` (CTIN: spatial encoder with local + global self-attention, BiLSTM
  # temporal embedding, transformer decoder; one velocity per sample), `ctin_conv` (CTIN with the
  # encoder's attention replaced by convolutions, the ablation), `r_resnet` (RoNIN ResNet-1D, one
  # velocity per window), `r_resnet_atts` (R-ResNet with CTIN's local + global attention in
  # place of each basic block's second convolution, the ablation), `r_tcn` (RoNIN temporal convolution network, one velocity per sample)
  # or `r_lstm` (RoNIN's 3 x 100 LSTM, one velocity per sample); or a non-learned baseline (knobs under `baseline:`): `sins` (strap-down
  # integration), `pdr` (step detection x stride along the device heading) or `ridi` (regression
  # of velocity from IMU windows); or a null model: `still` (no motion) or `mean_velocity` (the
  # training split's mean velocity). Both null models also run beside every learned model.
  name: r_resnet
  # Size preset: `tiny` (tests, seconds per epoch), `cpu` (nightly sweeps on 2 cores),
  # `paper` (the widths of the paper's Table 3).
  preset: cpu
  # Dropout probability in the model's head (R-ResNet), blocks (R-TCN), between LSTM layers
  # (R-LSTM) or after the spatial encoder (CTIN; its decoder keeps 0.05); null = the preset's own
  # (0.5 R-ResNet, 0.2 R-TCN, none R-LSTM, as in RoNIN; 0.5 CTIN, as in the paper).
  dropout: null
  # Widths the presets fix, one by one; null = the preset's value (tiny / cpu / paper given).
  # An axis over one of these is an architecture ablation.
  ctin:
    # Model width d of the embeddings, encoder and decoder (16 / 32 / 64).
    width: null
    # Attention heads of the encoder's global attention and the decoder (2 / 4 / 8); must divide
    # `width` and `bottleneck`.
    heads: null
    # Hidden width of the decoder's feed-forward layers (32 / 128 / 512).
    feed_forward: null
    # Width inside the encoder's bottleneck blocks (= width).
    bottleneck: null
    # Bottleneck blocks in the spatial encoder (the paper: 1).
    encoder_blocks: null
    # Layers of the temporal decoder (1 / 2 / 4; the paper: 4).
    decoder_layers: null
    # Kernel of the local attention's static context and of CTIN-Conv's convolutions, odd (3).
    kernel: null
    # Channel groups of the local attention (4); must divide `bottleneck`.
    groups: null
    # Dropout on the decoder's residual branches (the paper: 0.05).
    decoder_dropout: null
    # What the uncertainty head outputs: `log_sigma` (log σ, clamped at ln 1e-3) or
    # `log_variance` (log σ², clamped at ln 1e-6, halved into log σ).
    covariance: log_sigma
    # What the temporal (BiLSTM) embedding reads: `imu` (the IMU window, beside the spatial
    # embedding: the paper computes both embeddings from the IMU samples) or `embedding` (the
    # spatial embedding's output).
    temporal_input: imu
    # The local attention's weights over each sample's k neighbours: `relu` (the paper's
    # concatenation form, gamma = ReLU(W[Q, K]), unnormalised) or `softmax` (normalised over
    # the neighbours). R-ResNet-Atts has its own: model.r_resnet.local_weights.
    local_weights: relu
    # Activation of the decoder's feed-forward layers: `relu` (the vanilla Transformer decoder,
    # whose settings the paper inherits) or `gelu`.
    feed_forward_activation: relu
  r_resnet:
    # Planes of the first group, doubled per group (8 / 32 / 64; RoNIN: 64). Also R-ResNet-Atts.
    base_planes: null
    # Width of the two hidden fully connected layers (64 / 256 / 512; RoNIN: 512).
    fc_width: null
    # Heads of R-ResNet-Atts' global attention (4); must divide every group's planes.
    heads: null
    # R-ResNet-Atts' local attention weights (see model.ctin.local_weights): `softmax`, because
    # the paper's unnormalised `relu` weights diverge in R-ResNet's eight stacked attention
    # blocks (NaN in the second epoch at the tiny widths, measured); `relu` to try them.
    local_weights: softmax
  r_tcn:
    # Output channels of each temporal block, one entry per block, dilation 2^i
    # ([8, 16, 16, 16, 8] / [16, 32, 64, 64, 32, 16] / RoNIN's [32, 64, 128, 256, 72, 36]).
    channels: null
    # Kernel of the causal convolutions (3).
    kernel: null
    # Weight normalisation of the causal convolutions (RoNIN's TCN: true); false = plain ones.
    weight_norm: true
  r_lstm:
    # Hidden units per LSTM layer (16 / 64 / 100).
    hidden: null
    # Stacked LSTM layers (1 / 2 / 3).
    layers: null

# Training loss: `mse` (mean squared velocity error), `ivl` (integral velocity loss: the error
# of positions integrated over the window, in units of the window's duration, plus the velocity
# error; models that predict one velocity per sample only), `cnl` (Gaussian negative
# log-likelihood with the predicted diagonal covariance, shifted by the head's floor so that it
# is never negative; CTIN only), `ivl_cnl` (both, weighted by learned uncertainties as in Kendall
# et al., s = log delta^2 squashed into (-6, 6) by 6 tanh(s/6), so the objective is bounded below by -6), or
# `global_pos` (RoNIN's global position loss, with which RoNIN trains R-LSTM and R-TCN; see
# `train.global_pos`). Every term is a mean over batch, components and samples. The non-learned
# baselines ignore it.
loss: mse

train:
  # Maximum number of epochs (each a full pass over the training windows).
  epochs: 100
  # Windows per batch.
  batch_size: 64
  # Adam learning rate, weight decay and epsilon (the paper: 5e-4 and 1e-6; epsilon 1e-8 as in
  # PyTorch, not burn's default 1e-5).
  lr: 5.0e-4
  weight_decay: 1.0e-6
  adam_epsilon: 1.0e-8
  # Early stopping: stop when the validation loss has not improved by more than `min_delta` for
  # `patience` epochs (the paper: patience 30); the best epoch's weights are evaluated.
  patience: 30
  min_delta: 0.0
  # Cap on training windows drawn per epoch (random subset each epoch); null = all of them.
  max_windows_per_epoch: null
  # Epochs at the start during which `cnl` / `ivl_cnl` train the mean alone (as `mse` / `ivl`),
  # before the likelihood term is switched on (TLIO does this); early stopping starts afresh at
  # the switch. 0 = the likelihood from the first epoch. Ignored by `mse` and `ivl`.
  nll_warmup_epochs: 0
  # Early stopping never stops before this epoch (a warm-up in which the loss may rise).
  min_epochs: 0
  # Learning-rate schedule: `constant`; `plateau` (RoNIN's: multiply by `lr_factor` after more
  # than `lr_patience` epochs without a validation improvement, down to `lr_min`); or `cosine`
  # (from `lr` to `lr_min` over `epochs`).
  lr_schedule: constant
  lr_factor: 0.1
  lr_patience: 10
  lr_min: 1.0e-6
  # Write a checkpoint (weights, optimizer, early-stopping and schedule state) every this many
  # epochs; a run also writes one when it is stopped by SIGINT / SIGTERM. A killed run resumes
  # from its last one. 0 = only when stopped.
  checkpoint_every: 1
  # Wall-time budget of the run in seconds, over all its attempts; when it runs out the run
  # ends as `timed_out` with its best epoch's weights evaluated. null = no budget.
  max_wall_s: null
  # What early stopping, the plateau schedule and the best epoch are judged on: `velocity_mse`
  # (the validation velocity MSE, unweighted: no learned loss weight can lower it), `ivl` (the
  # unweighted validation IVL; per-sample models only) or `objective` (the training loss on the
  # validation windows; with `ivl_cnl` it moves with the learned weights).
  select_on: velocity_mse
  # `global_pos` only: `full` compares positions over the whole window (RoNIN's R-LSTM), `part`
  # the displacements over R-TCN's receptive field (RoNIN's R-TCN), `auto` pairs them as RoNIN
  # does (part for r_tcn, full for the others).
  global_pos: auto
  # A warm start: the run whose best weights this one starts from, instead of its initialisation
  # (same network: `model.*` and `preprocess.window` as that run's). A run of this grid named by
  # its axis values (`dataset.manifest=synthetic model.name={model.name} seed={seed}`, `{KEY}`
  # standing for this run's own value) or RunId; or a committed run of another sweep,
  # `GRID.yaml#SELECTOR` or `RESULTS_DIR#SELECTOR`. null = from the initialisation.
  init_from: null

eval:
  # How position errors are reduced (REFERENCE.md §5): `rmse` = sqrt(mean ||e||^2) or
  # `ronin` = sqrt(mean over coordinates) = rmse / sqrt(2).
  convention: rmse
  # T-RTE window in seconds, converted to frames with each sequence's own rate (the paper: 60 s).
  rte_seconds: 60.0
  # D-RTE window in metres of ground-truth path (the paper: 1 m).
  drte_metres: 1.0
  # Perturbations of the test IMU for robustness curves (the training data is never touched;
  # 0 = none). Applied to the device-frame readings before the frame rotation, drawn from the
  # run's seed.
  perturb:
    # A constant bias added to each gyro axis (rad/s).
    gyro_bias_rad_s: 0.0
    # A constant bias added to each accelerometer axis (m/s²).
    acc_bias_m_s2: 0.0
    # White noise added to each gyro axis: its standard deviation per sample (rad/s).
    gyro_noise_rad_s: 0.0
    # White noise added to each accelerometer axis: its standard deviation per sample (m/s²).
    acc_noise_m_s2: 0.0
    # The share of IMU samples dropped (0 to 0.9), each replaced by the last one received; the
    # timestamps and the ground truth stay as they are.
    dropped_share: 0.0

# The non-learned baselines (`model.name: sins | pdr | ridi`), evaluated on the same test
# sequences with the same metrics as the networks.
baseline:
  sins:
    # `selected`: rotate the specific force with the orientation `preprocess.orientation_test`
    # selects; `gyro`: integrate the gyro from that orientation's first sample.
    attitude: selected
    # Gravity removed in the navigation frame (m/s², along +Z).
    gravity: 9.81
  pdr:
    # Metres per detected step (the paper: 0.67).
    stride_m: 0.67
    # Cut-off of the low-pass filter on |a| before peak detection (Hz; Adaptiv: about 3.7).
    lowpass_hz: 3.7
    # Accepted time between steps, in seconds (a step cadence of 0.5 to 4 steps per second).
    min_step_s: 0.25
    max_step_s: 2.0
    # Smallest peak-to-trough swing of the filtered |a| that can be a step (m/s²).
    min_jerk: 0.6
    # Recent steps whose median pace and swing the next step must fit (Adaptiv: 20).
    history: 20
    # Seconds at the start over which the device heading is aligned to the ground-truth walking
    # direction (a phone in a pocket does not point where its carrier walks); 0 = no alignment,
    # the device's x axis is taken as the walking direction.
    align_seconds: 5.0
  ridi:
    # Random Fourier features approximating the RBF kernel of RIDI's support-vector regression
    # (kernel ridge regression on them scales to every training window; exact SVR does not).
    features: 512
    # RBF kernel bandwidth, in units of the standardised feature vector's norm.
    bandwidth: 0.5
    # Ridge penalty of the least-squares fit.
    ridge: 0.0001
    # Training windows used at most (drawn evenly from the train split).
    max_train_windows: 20000
    # One regressor per device attachment where the dataset labels attachments (RIDI), plus a
    # pooled one for attachments never seen in training.
    per_attachment: true

# Named presets to apply (a name, or a list applied in order): bundles of settings layered after
# the defaults and the dataset manifest, before the grid's `base:`. Built in (src/spec/presets.yaml):
# `tiny` (tests, demos), `cpu` (nightly sweeps on 2 cores), `paper` (the paper's widths and
# training); a grid adds its own under `presets:`. null = none.
preset: null
# Another dataset to test on: a manifest (named or a path, looked up like `dataset.manifest`)
# whose test splits (seen and unseen) replace the training dataset's, split with this run's
# `dataset.seed`; null = the training dataset's own. An evaluation key (like `eval.*`,
# `preprocess.orientation_test` and `preprocess.eval_step`): runs that differ only in these share
# one training. A grid's top-level `test_on: [a, b]` is an axis of these values.
test_on: null
# Seed of weight initialisation, data order and augmentation; set per run from the grid's `seeds:`.
seed: 0
# CPU threads this run's tensor operations may use (1 per run: two runs use two cores better than
# one run with two threads).
threads: 1
