# The nightly sweep: every model, the attention ablation and the loss ablation at the `cpu`
# preset, on synthetic walks and on the real TUM-VI rooms, two seeds. Sized to finish within a
# night on a 2-core machine: `ctin-exp plan experiments/nightly.yaml` prints the estimate from
# throughput measured on your machine. Recipe (cron, and `compare` against the night before,
# exit code 6 on a regression): see README.md, "The nightly sweep".
name: nightly
description: "Nightly: all models, attention and loss ablations (cpu widths; synthetic and TUM-VI)"
base:
  preset: cpu
  # A smaller epoch than the preset's (2,048 random training windows) keeps the night short.
  train: { nll_warmup_epochs: 3, max_windows_per_epoch: 2048, epochs: 20 }
axes:
  dataset.manifest: [synthetic, tumvi]
  model.name: [sins, pdr, ridi, r_lstm, r_resnet, r_tcn, r_resnet_atts, ctin, ctin_conv]
  loss: [mse, ivl, cnl, ivl_cnl]
exclude:
  # The loss ablation is CTIN's; every other model trains with MSE.
  - { model.name: [sins, pdr, ridi, r_lstm, r_resnet, r_tcn, r_resnet_atts, ctin_conv], loss: [ivl, cnl, ivl_cnl] }
seeds: [1, 2]
