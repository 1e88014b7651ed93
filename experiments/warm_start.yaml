# Warm starts (issue 26): pre-train on the synthetic walks, fine-tune on the TUM-VI rooms (about
# 9 minutes of walking in rooms 1-3; room 4 is the unseen room), beside the same networks trained
# on the rooms from their initialisation. Per model and seed, three runs: the pre-training, the
# training from scratch and the fine-tuning, which starts from the pre-training's best weights
# (`train.init_from`, a run of this grid named by its axis values). The plan lists the
# pre-trainings first, and a fine-tuning starts once its pre-training has a result.
#   cargo run --release -- run experiments/warm_start.yaml
name: warm_start
description: R-TCN and R-LSTM on the TUM-VI rooms, trained from scratch or fine-tuned from a pre-training on synthetic walks.
base:
  model:
    preset: tiny
  train:
    epochs: 15
    patience: 5
    # A cap on the synthetic source's epochs (about 19,000 windows; TUM-VI's rooms have 3,700).
    max_windows_per_epoch: 4000
axes:
  model.name: [r_tcn, r_lstm]
zip:
  # Fine-tuning and scratch differ only in where training starts: same data, budget and lr.
  - dataset.manifest: [synthetic, tumvi, tumvi]
    train.init_from: [null, null, "dataset.manifest=synthetic model.name={model.name} seed={seed}"]
seeds: [1, 2, 3]
claims:
  - { better: "train.init_from!=null", than: "train.init_from=null", metric: ate, group: unseen, dataset: tumvi }
  - { better: "train.init_from!=null", than: "train.init_from=null", metric: t_rte, group: unseen, dataset: tumvi }
