//! The synthetic source, splits, and windowing.

use ctin_exp::data::split::split_by_subject;
use ctin_exp::data::synthetic::{self, GRAVITY, SensorModel};
use ctin_exp::data::windows::{self, Augmentation, TargetKind, WindowRef};
use ctin_exp::data::{Sequence, TestGroup};
use ctin_exp::spec::{DatasetSpec, FrameRotation, Grid, OrientationSource};
use nalgebra::{UnitQuaternion, Vector3};
use std::path::Path;

fn dataset(seed: u64) -> DatasetSpec {
    let text = format!(
        "name: d\nbase:\n  dataset: {{ subjects: 4, seen_subjects: 2, sequences_per_subject: 5, duration_s: 20.0, seed: {seed} }}\n"
    );
    Grid::parse(Path::new("d.yaml"), text)
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset
}

/// A subject whose sensor is perfect, so the IMU equals the kinematics exactly.
fn noiseless_walk() -> Sequence {
    let mut subject = synthetic::subjects(&dataset(3)).remove(1);
    subject.sensor = SensorModel::ideal();
    synthetic::walk(&subject, "w", 20.0, 200.0, 9)
}

#[test]
fn generation_is_deterministic_and_seed_dependent() {
    let a = synthetic::generate(&dataset(1));
    let b = synthetic::generate(&dataset(1));
    let c = synthetic::generate(&dataset(2));
    assert_eq!(a.len(), 20);
    assert_eq!(a[7].acc, b[7].acc);
    assert_eq!(a[7].position, b[7].position);
    assert_ne!(a[7].acc, c[7].acc);
}

#[test]
fn rate_and_duration_come_from_timestamps() {
    let s = &synthetic::generate(&dataset(1))[0];
    assert!((s.rate_hz() - 200.0).abs() < 1e-9);
    assert!((s.duration_s() - 20.0).abs() < 1e-9);
    assert_eq!(s.len(), 4001);
}

#[test]
fn integrating_the_acceleration_reproduces_the_trajectory() {
    let walk = noiseless_walk();
    let gravity = Vector3::new(0.0, 0.0, GRAVITY);
    // Navigation-frame acceleration from the IMU (rotate the specific force, remove gravity),
    // integrated twice with the scheme that matches how it was derived.
    let n = walk.len();
    let mut p = vec![walk.position[0], walk.position[1]];
    for i in 1..n - 1 {
        let dt = walk.times[i + 1] - walk.times[i];
        let a = walk.orientation_truth[i] * walk.acc[i] - gravity;
        let next = 2.0 * p[i] - p[i - 1] + a * dt * dt;
        p.push(next);
    }
    let worst = p
        .iter()
        .zip(&walk.position)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-3,
        "integrated position departs by {worst} m over 20 s"
    );
}

#[test]
fn integrating_the_gyro_reproduces_the_orientation() {
    let walk = noiseless_walk();
    let mut q = walk.orientation_truth[0];
    let mut worst: f64 = 0.0;
    for i in 0..walk.len() - 1 {
        let dt = walk.times[i + 1] - walk.times[i];
        // Midpoint rate: the gyro holds central-difference rates at each sample.
        let rate = 0.5 * (walk.gyro[i] + walk.gyro[i + 1]);
        q *= UnitQuaternion::from_scaled_axis(rate * dt);
        worst = worst.max(q.angle_to(&walk.orientation_truth[i + 1]).to_degrees());
    }
    assert!(
        worst < 2.0,
        "gyro integration departs by {worst}° over 20 s"
    );
}

#[test]
fn accelerometer_reads_gravity_and_the_walk_moves() {
    for s in synthetic::generate(&dataset(4)).iter().take(5) {
        let mean_norm = s.acc.iter().map(|a| a.norm()).sum::<f64>() / s.len() as f64;
        assert!(
            (mean_norm - GRAVITY).abs() < 0.8,
            "{}: mean |a| = {mean_norm}",
            s.name
        );
        let path: f64 = s
            .position
            .windows(2)
            .map(|w| (w[1] - w[0]).xy().norm())
            .sum();
        let speed = path / s.duration_s();
        assert!(
            (0.2..2.0).contains(&speed),
            "{}: mean speed {speed} m/s",
            s.name
        );
    }
}

#[test]
fn device_orientation_drifts_in_heading_only() {
    let s = &synthetic::generate(&dataset(5))[0];
    let last = s.len() - 1;
    let error = s.orientation_device.as_ref().unwrap()[last] * s.orientation_truth[last].inverse();
    let axis = error.axis().expect("a drift");
    assert!(axis.z.abs() > 0.99, "the drift is about the vertical axis");
    assert!(error.angle() > 0.0);
}

#[test]
fn split_keeps_unseen_subjects_out_of_training() {
    let sequences = synthetic::generate(&dataset(1));
    let seen = vec!["s00".to_string(), "s01".to_string()];
    let splits = split_by_subject(sequences, &seen, 3);
    assert_eq!(
        (splits.train.len(), splits.val.len()),
        (8, 1),
        "10 seen sequences split 8:1:1"
    );
    assert!(
        splits
            .train
            .iter()
            .chain(&splits.val)
            .all(|s| seen.contains(&s.subject))
    );
    let unseen: Vec<_> = splits
        .test
        .iter()
        .filter(|(g, _)| *g == TestGroup::Unseen)
        .collect();
    assert_eq!(unseen.len(), 10);
    assert!(unseen.iter().all(|(_, s)| !seen.contains(&s.subject)));
    let seen_test = splits
        .test
        .iter()
        .filter(|(g, _)| *g == TestGroup::Seen)
        .count();
    assert_eq!(seen_test, 1);
}

/// Sequence `index` of the synthetic dataset with `seed`, rotated by the ground truth.
fn prepared(seed: u64, index: usize, rotation: FrameRotation) -> windows::PreparedSequence {
    let s = &synthetic::generate(&dataset(seed))[index];
    windows::prepare(s, OrientationSource::GroundTruth, 20.0, rotation, None).unwrap()
}

#[test]
fn batches_are_channel_first_and_yaw_rotates_inputs_and_targets() {
    let seqs = vec![prepared(1, 0, FrameRotation::PerSample)];
    let w = [WindowRef {
        sequence: 0,
        start: 100,
    }];
    let plain = windows::make_batch(&seqs, &w, 50, TargetKind::Window, None);
    assert_eq!(plain.inputs.len(), 6 * 50);
    // Channel 3 (acc x) at time 7 of the window is sample 107's feature 3.
    assert_eq!(plain.inputs[3 * 50 + 7], seqs[0].features[107][3]);
    let turned = windows::make_batch(
        &seqs,
        &w,
        50,
        TargetKind::Window,
        Some(&[Augmentation {
            yaw: std::f32::consts::FRAC_PI_2,
            ..Augmentation::default()
        }]),
    );
    // A quarter turn maps (x, y) to (-y, x), for inputs and targets alike.
    assert!((turned.inputs[3 * 50 + 7] + plain.inputs[4 * 50 + 7]).abs() < 1e-5);
    assert!((turned.targets[0] + plain.targets[1]).abs() < 1e-5);
    assert!((turned.targets[1] - plain.targets[0]).abs() < 1e-5);
    // Vertical channels are unchanged.
    assert_eq!(turned.inputs[5 * 50 + 7], plain.inputs[5 * 50 + 7]);
    let per_sample = windows::make_batch(&seqs, &w, 50, TargetKind::PerSample, None);
    assert_eq!(per_sample.targets.len(), 2 * 50);
    assert_eq!(per_sample.targets[50 + 3], seqs[0].velocity[103][1] as f32);
}

#[test]
fn stitching_covers_every_sample() {
    let times: Vec<f64> = (0..30).map(|i| i as f64).collect();
    let starts = windows::evaluation_starts(30, 10, 8);
    assert_eq!(starts, vec![0, 8, 16, 20]);
    // Window predictions at centres 4.5, 12.5, 20.5, 24.5: linear in between, held outside.
    let predictions = [[0.0, 0.0], [8.0, 0.0], [16.0, 0.0], [20.0, 0.0]];
    let v = windows::stitch_window_predictions(&times, &starts, 10, &predictions);
    assert_eq!(v.len(), 30);
    assert_eq!(v[0], [0.0, 0.0]);
    assert_eq!(v[8], [3.5, 0.0]);
    assert_eq!(v[29], [20.0, 0.0]);
    let per_sample: Vec<Vec<[f64; 2]>> =
        starts.iter().map(|&s| vec![[s as f64, 1.0]; 10]).collect();
    let v = windows::stitch_sample_predictions(30, &starts, 10, &per_sample);
    assert_eq!(v[0], [0.0, 1.0]);
    assert_eq!(
        v[9],
        [4.0, 1.0],
        "sample 9 is covered by the windows at 0 and 8"
    );
    assert_eq!(v[29], [20.0, 1.0]);
}

#[test]
fn window_start_rotation_uses_the_first_orientation_of_the_window() {
    let s = &synthetic::generate(&dataset(2))[1];
    let per_sample = windows::prepare(
        s,
        OrientationSource::GroundTruth,
        20.0,
        FrameRotation::PerSample,
        None,
    )
    .unwrap();
    let at_start = windows::prepare(
        s,
        OrientationSource::GroundTruth,
        20.0,
        FrameRotation::WindowStart,
        None,
    )
    .unwrap();
    // The first sample of a window is rotated by its own orientation either way.
    let (a, b) = (
        per_sample.window_sample(300, 0),
        at_start.window_sample(300, 0),
    );
    assert!(
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4),
        "{a:?} vs {b:?}"
    );
    // Later samples use the start's orientation: rotating back by it recovers the body frame.
    let later = at_start.window_sample(300, 150);
    let body = s.orientation_truth[300].inverse()
        * nalgebra::Vector3::new(later[3] as f64, later[4] as f64, later[5] as f64);
    assert!((body - s.acc[450]).norm() < 1e-3);
    assert!(
        per_sample.window_sample(300, 150) != later,
        "the device turns within the window"
    );
}

#[test]
fn bias_perturbation_shifts_every_sample_of_a_window() {
    let seqs = vec![prepared(1, 0, FrameRotation::PerSample)];
    let w = [WindowRef {
        sequence: 0,
        start: 40,
    }];
    let plain = windows::make_batch(&seqs, &w, 20, TargetKind::Window, None);
    let bias = Augmentation {
        yaw: 0.0,
        gyro_bias: [0.01, 0.02, 0.03],
        acc_bias: [0.1, 0.2, -0.2],
    };
    let biased = windows::make_batch(&seqs, &w, 20, TargetKind::Window, Some(&[bias]));
    for t in 0..20 {
        for (c, expected) in [0.01f32, 0.02, 0.03, 0.1, 0.2, -0.2]
            .into_iter()
            .enumerate()
        {
            let delta = biased.inputs[c * 20 + t] - plain.inputs[c * 20 + t];
            assert!((delta - expected).abs() < 1e-5);
        }
    }
    assert_eq!(plain.targets, biased.targets, "biases leave targets alone");
    // Draws stay within the configured half-widths.
    let spec = Grid::parse(Path::new("d.yaml"), "name: d\n".into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .preprocess;
    let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(1);
    for _ in 0..200 {
        let a = Augmentation::draw(&spec, &mut rng);
        assert!(
            a.acc_bias.iter().all(|b| b.abs() <= 0.2)
                && a.gyro_bias.iter().all(|b| b.abs() <= 0.05)
        );
    }
}

#[test]
fn device_if_accurate_falls_back_to_the_truth_when_the_estimate_drifted() {
    let mut s = synthetic::generate(&dataset(1)).remove(0);
    let prepare = |s: &Sequence| {
        windows::prepare(
            s,
            OrientationSource::DeviceIfAccurate,
            20.0,
            FrameRotation::PerSample,
            None,
        )
        .unwrap()
    };
    let truth = windows::prepare(
        &s,
        OrientationSource::GroundTruth,
        20.0,
        FrameRotation::PerSample,
        None,
    )
    .unwrap();
    let device = windows::prepare(
        &s,
        OrientationSource::Device,
        20.0,
        FrameRotation::PerSample,
        None,
    )
    .unwrap();
    let drift = windows::final_heading_error_deg(&s, s.orientation_device.as_ref().unwrap());
    assert!(
        drift < 20.0,
        "a 20 s synthetic walk drifts a few degrees, got {drift}"
    );
    assert_eq!(prepare(&s).features, device.features);
    // Make the estimate drift 45° by the end: the rule takes the ground truth instead.
    let n = s.len();
    let drifted: Vec<_> = s
        .orientation_truth
        .iter()
        .enumerate()
        .map(|(i, q)| {
            nalgebra::UnitQuaternion::from_axis_angle(
                &nalgebra::Vector3::z_axis(),
                0.785 * i as f64 / n as f64,
            ) * q
        })
        .collect();
    s.orientation_device = Some(drifted);
    assert_eq!(prepare(&s).features, truth.features);
    s.orientation_device = None;
    assert_eq!(
        prepare(&s).features,
        truth.features,
        "no estimate: the truth"
    );
    assert!(
        windows::prepare(
            &s,
            OrientationSource::Device,
            20.0,
            FrameRotation::PerSample,
            None
        )
        .is_err()
    );
}

#[test]
fn split_lists_assign_sequences_by_name_and_refuse_unknown_names() {
    use ctin_exp::data::split::split_by_lists;
    let dir = tempfile::tempdir().unwrap();
    let sequences = synthetic::generate(&dataset(1));
    std::fs::write(
        dir.path().join("list_train.txt"),
        "# RoNIN style\ns00_w0\ns00_w1\n\ns01_w0/\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("list_val.txt"), "s00_w2\n").unwrap();
    std::fs::write(dir.path().join("list_test_seen.txt"), "s01_w1\n").unwrap();
    std::fs::write(dir.path().join("list_test_unseen.txt"), "s03_w0\ns03_w4\n").unwrap();
    let splits = split_by_lists(sequences.clone(), dir.path(), false).unwrap();
    let names = |v: &[Sequence]| v.iter().map(|s| s.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&splits.train), vec!["s00_w0", "s00_w1", "s01_w0"]);
    assert_eq!(names(&splits.val), vec!["s00_w2"]);
    let test: Vec<(TestGroup, String)> = splits
        .test
        .iter()
        .map(|(g, s)| (*g, s.name.clone()))
        .collect();
    assert_eq!(
        test,
        vec![
            (TestGroup::Seen, "s01_w1".into()),
            (TestGroup::Unseen, "s03_w0".into()),
            (TestGroup::Unseen, "s03_w4".into())
        ]
    );

    std::fs::write(dir.path().join("list_val.txt"), "s00_w2\ns09_w9\n").unwrap();
    let error = split_by_lists(sequences, dir.path(), false)
        .err()
        .unwrap()
        .to_string();
    assert!(
        error.contains("list_val.txt:2: no sequence \"s09_w9\""),
        "{error}"
    );
}
