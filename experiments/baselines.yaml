# The non-learned baselines of the paper's Table 2 beside a trained network, on the synthetic
# pedestrian source: SINS (strap-down integration) drifts badly, PDR (steps x stride along the
# device heading) is roughly right, RIDI (regression from IMU windows) and R-ResNet learn better.
#   cargo run --release -- run experiments/baselines.yaml
name: baselines
description: SINS, PDR, RIDI and R-ResNet on synthetic walks (4 seen + 2 unseen subjects).
base:
  dataset:
    subjects: 6
    seen_subjects: 4
    sequences_per_subject: 4
    duration_s: 60.0
  preprocess:
    train_step: 20
  model:
    preset: tiny
  train:
    epochs: 15
    patience: 4
axes:
  model.name: [sins, pdr, ridi, r_resnet]
seeds: [1]
