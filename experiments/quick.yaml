# The quick demo: R-ResNet against R-TCN on the synthetic pedestrian source, two seeds each.
# Finishes in a few minutes on 2 cores after the build:
#   cargo run --release -- run experiments/quick.yaml
# Every key not set here takes its default (see src/spec/defaults.yaml, commented key by key);
# the preset `tiny` (src/spec/presets.yaml) sets the tiny widths, 15 epochs and patience 4.
name: quick
description: R-ResNet vs R-TCN on synthetic walks (4 seen + 2 unseen subjects), 2 seeds each.
base:
  preset: tiny
  dataset:
    subjects: 6
    seen_subjects: 4
    sequences_per_subject: 4
    duration_s: 60.0
  preprocess:
    train_step: 20
axes:
  model.name: [r_resnet, r_tcn]
seeds: [1, 2]
