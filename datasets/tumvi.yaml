# The four TUM-VI rooms shipped beside this project (../shared/datasets), repacked in the RoNIN
# layout: handheld rig, 200 Hz IMU, motion-capture ground truth.
name: tumvi
description: TUM-VI room1..room4 in the RoNIN layout (real walking data for tests and examples)
format: ronin
root: ../../shared/datasets/tumvi-room-ronin
rate_hz: 200
subjects: [room1, room2, room3, room4]
subject_pattern: "^tumvi_(room[0-9]+)_"
unseen_subjects: [room4]
# The repack carries the rig's own orientation estimate (a 6-axis filter, like a game rotation
# vector, drifting in heading): ground truth rotates the training windows, the estimate the test.
orientation: { train: ground_truth, test: device }
train_step: 10
