# The paper's five datasets at the paper's settings: the grid that table2.yaml, table3.yaml,
# fig_attention.yaml and fig_loss.yaml extend. Run on its own it trains R-ResNet on each.
#
# None of these datasets ships with ctin-exp (they cannot be downloaded here). Each manifest in
# datasets/ names its default folder, datasets/<name> (link your copy there), or give the folders
# on the command line:
#   ctin-exp plan experiments/table2.yaml roots.ridi=/data/RIDI roots.ronin=/data/RoNIN
# or once, in a grid of your own that extends this one:
#   extends: paper_datasets.yaml
#   roots: { ridi: /data/RIDI, oxiod: /data/OxIOD, ronin: /data/RoNIN, idol: /data/IDOL, ctin: /data/CTIN }
# `ctin-exp plan` lists the datasets it cannot find (with the path it looked for); `ctin-exp run`
# refuses the grid until they are there. Each run is tested on its dataset's seen and unseen
# subjects (CTIN's dataset has seen subjects only).
name: paper_datasets
description: "R-ResNet on RIDI, OxIOD, RoNIN, IDOL and CTIN at the paper's settings"
base:
  preset: paper
axes:
  dataset.manifest: [ridi, oxiod, ronin, idol, ctin]
seeds: [1]
