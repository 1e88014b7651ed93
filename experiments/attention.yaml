# The attention ablation (the paper's Fig. 3/6): CTIN with its encoder's attention against the
# same network with convolutions, and R-ResNet with and without CTIN's attention inserted.
name: attention
description: "Attention ablation: CTIN vs CTIN-Conv, R-ResNet-Atts vs R-ResNet (cpu widths, synthetic walks)"
base:
  dataset: { subjects: 6, seen_subjects: 4, sequences_per_subject: 4, duration_s: 60.0 }
  model: { preset: cpu }
  train: { epochs: 30, patience: 8, max_windows_per_epoch: 2048 }
axes:
  model.name: [ctin, ctin_conv, r_resnet_atts, r_resnet]
seeds: [0, 1]
