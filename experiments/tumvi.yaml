# Real walking data: the TUM-VI room recordings (handheld rig, motion-capture ground truth) in the
# RoNIN layout, rooms as subjects, room4 held out as the unseen subject.
#   cargo run --release -- run experiments/tumvi.yaml
# Your own copy elsewhere (same layout):
#   cargo run --release -- run experiments/tumvi.yaml dataset.root=/data/tumvi-room-ronin
# The dataset is the manifest datasets/tumvi.yaml (format, root, subjects, orientation rule and
# window step); the recordings come with the workplace in ../shared/datasets/ and are never
# copied into the project.
name: tumvi
description: SINS, PDR, RIDI, R-LSTM, R-ResNet and R-TCN on TUM-VI rooms 1-3 (seen) and room 4 (unseen), RoNIN layout.
base:
  dataset:
    manifest: tumvi
  model:
    preset: tiny
  train:
    epochs: 30
    patience: 6
axes:
  model.name: [sins, pdr, ridi, r_lstm, r_resnet, r_tcn]
seeds: [1, 2]
