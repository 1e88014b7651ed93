# The embedded synthetic pedestrian source (no files): subjects with their own gait and device
# attachment; see `dataset.*` in the defaults for its knobs.
name: synthetic
description: synthetic pedestrian IMU, 200 Hz, handheld / pocket / bag / body attachments
format: synthetic
rate_hz: 200
# Ground truth to train, the drifting device estimate to test (as RoNIN and OxIOD do).
orientation: { train: ground_truth, test: device }
train_step: 10
