# The paper's Table 3: parameters, GFLOPs per window and inference time per test sequence of
# CTIN, R-LSTM, R-TCN and R-ResNet at the paper's widths, with their errors, on the CTIN dataset
# (another one: dataset.manifest=ronin). Table 2's grid narrowed to these: the same losses, so
# these runs are Table 2's runs (same RunIds) and a results folder can serve both.
#   ctin-exp run experiments/table3.yaml roots.ctin=/data/CTIN
extends: table2.yaml
name: table3
description: "Table 3: size, FLOPs and inference time of CTIN, R-LSTM, R-TCN and R-ResNet (CTIN dataset)"
axes:
  dataset.manifest: [ctin]
  model.name: [ctin, r_lstm, r_tcn, r_resnet]
