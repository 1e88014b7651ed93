# OxIOD (Chen et al., 2018): <group>/<dataN>/syn/imuK.csv + viK.csv, accelerations in g.
# Put (or link) your copy at datasets/oxiod, or override dataset.root in the grid.
name: oxiod
description: OxIOD, 100 Hz iPhone recordings with Vicon ground truth
format: oxiod
root: oxiod
rate_hz: 100
# The paper: Vicon ground truth for training and validation, the device's attitude for testing.
orientation: { train: ground_truth, test: device }
train_step: 20
