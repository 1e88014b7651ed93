# The loss ablation (the paper's Fig. 4/7): CTIN trained with MSE, IVL, CNL and IVL+CNL on the
# paper's five datasets at the paper's settings. The likelihood losses first train the mean
# alone for 3 epochs (TLIO's warm-up), then switch the likelihood on.
#   ctin-exp run experiments/fig_loss.yaml roots.ridi=/data/RIDI dataset.manifest=ridi
# A small version that runs here (synthetic walks, cpu widths) is part of nightly.yaml.
extends: paper_datasets.yaml
name: fig_loss
description: "Loss ablation: CTIN with MSE, IVL, CNL and IVL+CNL (paper's datasets and settings)"
base:
  model: { name: ctin }
  train: { nll_warmup_epochs: 3 }
axes:
  loss: [mse, ivl, cnl, ivl_cnl]
