# The paper's Table 2: every dataset x seen/unseen test subjects x SINS, PDR, RIDI, R-LSTM,
# R-ResNet, R-TCN and CTIN, at the paper's widths and training (preset `paper`). The RoNIN
# baselines train with MSE, as in RoNIN; CTIN with IVL+CNL, as in the paper. The non-learned
# baselines ignore the loss.
#   ctin-exp plan experiments/table2.yaml roots.ridi=/data/RIDI ...   (see paper_datasets.yaml)
#   ctin-exp run experiments/table2.yaml seeds=1,2,3                  (more seeds: tighter intervals)
extends: paper_datasets.yaml
name: table2
description: "Table 2: SINS, PDR, RIDI, R-LSTM, R-ResNet, R-TCN and CTIN on the paper's five datasets"
axes:
  model.name: [sins, pdr, ridi, r_lstm, r_resnet, r_tcn, ctin]
  loss: [mse, ivl_cnl]
exclude:
  - { model.name: ctin, loss: mse }
  - { model.name: [sins, pdr, ridi, r_lstm, r_resnet, r_tcn], loss: ivl_cnl }
