# Real walking data: the TUM-VI room recordings (handheld rig, motion-capture ground truth) in the
# RoNIN layout, rooms as subjects, room4 held out as the unseen subject.
#   cargo run --release -- run experiments/tumvi.yaml
# The dataset root is relative to the current directory (the repository root); the recordings
# come with the workplace in ../shared/datasets/ and are never copied into the project.
name: tumvi
description: R-ResNet vs R-TCN on TUM-VI rooms 1-3 (seen) and room 4 (unseen), RoNIN layout.
base:
  dataset:
    format: ronin
    root: ../shared/datasets/tumvi-room-ronin
    subject_pattern: "^tumvi_(room[0-9]+)_"
    unseen_subjects: [room4]
  preprocess:
    train_step: 10
    # The rig's orientation estimate (a 6-axis complementary filter, like a game rotation
    # vector) drifts in heading; ground truth rotates the training windows.
    orientation_train: ground_truth
    orientation_test: device
  model:
    preset: tiny
  train:
    epochs: 30
    patience: 6
axes:
  model.name: [r_resnet, r_tcn]
seeds: [1, 2]
