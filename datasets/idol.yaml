# IDOL (Sun et al., AAAI 2021): building<N>/<subset>/*.feather, accelerations in g, world frame
# not gravity-aligned (the loader levels it). Put (or link) your copy at datasets/idol.
name: idol
description: IDOL, 100 Hz iPhone recordings with LiDAR-SLAM ground truth in three buildings
format: idol
root: idol
rate_hz: 100
orientation: { train: ground_truth, test: ground_truth }
train_step: 10
