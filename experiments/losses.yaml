# The loss ablation (the paper's Table 4): CTIN trained with MSE, IVL, CNL and IVL+CNL. The
# likelihood losses first train the mean alone for a few epochs.
name: losses
description: "Loss ablation: CTIN with MSE, IVL, CNL and IVL+CNL (cpu widths, synthetic walks)"
base:
  dataset: { subjects: 6, seen_subjects: 4, sequences_per_subject: 4, duration_s: 60.0 }
  model: { name: ctin, preset: cpu }
  train: { epochs: 30, patience: 8, max_windows_per_epoch: 2048, nll_warmup_epochs: 3 }
axes:
  loss: [mse, ivl, cnl, ivl_cnl]
seeds: [0, 1]
