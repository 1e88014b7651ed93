# RoNIN (Herath et al., ICRA 2020): one folder per sequence with data.hdf5 + info.json.
# Put (or link) your copy at datasets/ronin, or override dataset.root in the grid. RoNIN's own
# split lists (list_train.txt, list_val.txt, list_test_seen.txt, list_test_unseen.txt) can be
# used with dataset.split_lists.
name: ronin
description: RoNIN, 200 Hz Android phones, Tango ground truth, 100 subjects
format: ronin
root: ronin
rate_hz: 200
# RoNIN's rule: the game rotation vector where its end-of-sequence error is under 20 degrees,
# else the ground truth, for training; the game rotation vector for testing.
orientation: { train: device_if_accurate, test: device }
train_step: 10
