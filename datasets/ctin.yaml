# The CTIN paper's own dataset. Its published layout is not described in the paper; this
# manifest expects it converted to the RoNIN layout (one folder per sequence with data.hdf5 +
# info.json), e.g. with the conversion the RoNIN layout documents. All of its test subjects are
# seen subjects (the paper reports no unseen split for it).
name: ctin
description: CTIN dataset (Samsung phones), ground-truth orientation in every split, seen subjects only
format: ronin
root: ctin
orientation: { train: ground_truth, test: ground_truth }
train_step: 10
