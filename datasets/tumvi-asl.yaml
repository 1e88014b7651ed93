# The same four TUM-VI rooms in their original ASL layout (mav0/imu0 + mav0/mocap0), with the
# motion-capture gaps the RoNIN repack hides: recordings are split at gaps over dataset.max_gap_s.
name: tumvi-asl
description: TUM-VI room1..room4 in the ASL layout
format: asl
root: ../../shared/datasets/tumvi-room-asl
rate_hz: 200
subjects: [room1, room2, room3, room4]
unseen_subjects: [room4]
orientation: { train: ground_truth, test: ground_truth }
train_step: 10
