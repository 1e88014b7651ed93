# The attention ablation (the paper's Fig. 3/6): CTIN with its encoder's attention (CTIN-Atts)
# against the same network with convolutions (CTIN-Conv), and RoNIN's ResNet with CTIN's
# attention inserted (R-ResNet-Atts) against the plain one, on the paper's five datasets at the
# paper's settings. All four train with MSE, so only the architecture differs.
#   ctin-exp run experiments/fig_attention.yaml roots.ronin=/data/RoNIN dataset.manifest=ronin
# A small version that runs here (synthetic walks, cpu widths) is part of nightly.yaml.
extends: paper_datasets.yaml
name: fig_attention
description: "Attention ablation: CTIN vs CTIN-Conv, R-ResNet-Atts vs R-ResNet (paper's datasets and settings)"
base:
  loss: mse
axes:
  model.name: [ctin, ctin_conv, r_resnet_atts, r_resnet]
