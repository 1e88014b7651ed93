# Generalisation across datasets (issue 26): each model trained on the synthetic walks and on the
# TUM-VI rooms, each tested on both (`test_on`): four trainings, eight evaluations. The report's
# cross-dataset matrix has one row per training dataset and one column per test dataset, the
# diagonal (tested on its own dataset) in bold; Table 2 keeps the diagonal only.
#   cargo run --release -- run experiments/cross_dataset.yaml
name: cross_dataset
description: R-TCN and R-LSTM trained on synthetic walks and on TUM-VI rooms 1-3, each tested on both datasets.
base:
  model:
    preset: tiny
  train:
    epochs: 15
    patience: 5
    # A cap on the synthetic source's epochs (about 19,000 windows; TUM-VI's rooms have 3,700).
    max_windows_per_epoch: 4000
axes:
  dataset.manifest: [synthetic, tumvi]
  model.name: [r_tcn, r_lstm]
test_on: [synthetic, tumvi]
seeds: [1]
