//! SINS, PDR and RIDI: hand-made signals (constant-velocity walk, pure turn, stationary device)
//! and the synthetic source with known steps.

use ctin_exp::baselines::{self, pdr, sins};
use ctin_exp::data::synthetic::{self, GRAVITY, SensorModel};
use ctin_exp::data::{DatasetSplits, Sequence, TestGroup};
use ctin_exp::eval::trajectory::distance;
use ctin_exp::spec::{Grid, ModelKind, RunSpec, SinsAttitude};
use nalgebra::{UnitQuaternion, Vector3};
use std::f64::consts::TAU;
use std::path::Path;

/// The defaults with a small synthetic dataset; `extra` is one line of further `base:` settings.
fn spec(extra: &str) -> RunSpec {
    let text = format!(
        "name: b\nbase:\n  dataset: {{ subjects: 4, seen_subjects: 4, sequences_per_subject: 3, duration_s: 60.0 }}\n  {extra}"
    );
    Grid::parse(Path::new("b.yaml"), text)
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
}

const RATE: f64 = 200.0;

fn times(seconds: f64) -> Vec<f64> {
    (0..=(seconds * RATE) as usize)
        .map(|i| i as f64 / RATE)
        .collect()
}

/// A phone held level, facing `heading`, while its carrier walks straight at 1.2 m/s with
/// `step_hz` steps per second: |a| bounces once per step, the orientation is constant.
fn straight_walk(seconds: f64, step_hz: f64, heading: f64) -> Sequence {
    walk_at(seconds, step_hz, heading, 1.2)
}

/// [`straight_walk`] at `speed` m/s.
fn walk_at(seconds: f64, step_hz: f64, heading: f64, speed: f64) -> Sequence {
    let t = times(seconds);
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading);
    let forward = Vector3::new(heading.cos(), heading.sin(), 0.0);
    let bounce = 0.03;
    let w = TAU * step_hz;
    Sequence {
        name: "straight".into(),
        subject: "s".into(),
        attachment: "handheld".into(),
        gyro: vec![Vector3::zeros(); t.len()],
        acc: t
            .iter()
            .map(|&t| {
                let vertical = -bounce * w * w * (w * t).cos();
                q.inverse() * Vector3::new(0.0, 0.0, GRAVITY + vertical)
            })
            .collect(),
        orientation_truth: vec![q; t.len()],
        orientation_device: Some(vec![q; t.len()]),
        position: t
            .iter()
            .map(|&t| forward * speed * t + Vector3::new(0.0, 0.0, bounce * (w * t).cos()))
            .collect(),
        times: t,
    }
}

/// A device that stays where it is, turning about the vertical at `rate` rad/s.
fn turning_in_place(seconds: f64, rate: f64) -> Sequence {
    let t = times(seconds);
    let q: Vec<UnitQuaternion<f64>> = t
        .iter()
        .map(|&t| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rate * t))
        .collect();
    Sequence {
        name: "turn".into(),
        subject: "s".into(),
        attachment: "handheld".into(),
        gyro: vec![Vector3::new(0.0, 0.0, rate); t.len()],
        acc: vec![Vector3::new(0.0, 0.0, GRAVITY); t.len()],
        orientation_device: Some(q.clone()),
        orientation_truth: q,
        position: vec![Vector3::new(1.0, 2.0, 0.0); t.len()],
        times: t,
    }
}

fn sins_positions(spec: &RunSpec, s: &Sequence) -> Vec<Vector3<f64>> {
    let dt = s.times[1] - s.times[0];
    sins::integrate(
        &spec.baseline.sins,
        &s.times,
        &s.gyro,
        &s.acc,
        &s.orientation_truth,
        s.position[0],
        (s.position[1] - s.position[0]) / dt,
    )
}

#[test]
fn sins_reproduces_a_noiseless_walk_with_either_attitude() {
    let mut subject = synthetic::subjects(&spec("").dataset).remove(0);
    subject.sensor = SensorModel::ideal();
    let walk = synthetic::walk(&subject, "w", 20.0, RATE, 4);
    for attitude in [SinsAttitude::Selected, SinsAttitude::Gyro] {
        let mut s = spec("");
        s.baseline.sins.attitude = attitude;
        s.baseline.sins.gravity = GRAVITY;
        let worst = sins_positions(&s, &walk)
            .iter()
            .zip(&walk.position)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        let limit = if attitude == SinsAttitude::Selected {
            1e-3
        } else {
            0.5
        };
        assert!(
            worst < limit,
            "{attitude:?}: departs by {worst} m over 20 s"
        );
    }
}

#[test]
fn sins_keeps_a_perfect_stationary_device_still_and_a_biased_one_drifts_quadratically() {
    let mut still = turning_in_place(30.0, 0.0);
    let s = spec("baseline: { sins: { gravity: 9.81 } }\n");
    let end = *sins_positions(&s, &still).last().unwrap();
    assert!((end - still.position[0]).norm() < 1e-9);
    // A 0.05 m/s² bias along x: ½·b·t² = 22.5 m after 30 s.
    still.acc.iter_mut().for_each(|a| a.x += 0.05);
    let drift = (sins_positions(&s, &still).last().unwrap() - still.position[0]).norm();
    assert!((drift - 22.5).abs() < 0.1, "drift {drift} m");
}

#[test]
fn sins_drift_grows_with_sequence_length_on_the_synthetic_source() {
    // The ATE of the first 30 s and of all 120 s of the same walks (a longer sequence is the
    // same walk carried on), averaged over the subjects.
    let s = spec("");
    let subjects = synthetic::subjects(&s.dataset);
    let (mut short, mut long) = (0.0, 0.0);
    for subject in &subjects {
        let walk = synthetic::walk(subject, "w", 120.0, RATE, 11);
        let p = sins_positions(&s, &walk);
        let ate = |seconds: f64| {
            let n = (seconds * RATE) as usize;
            let squared: f64 = (0..n)
                .map(|i| (p[i] - walk.position[i]).xy().norm_squared())
                .sum();
            (squared / n as f64).sqrt()
        };
        short += ate(30.0) / subjects.len() as f64;
        long += ate(120.0) / subjects.len() as f64;
    }
    assert!(long > 3.0 * short, "ATE 30 s = {short} m, 120 s = {long} m");
    assert!(
        long > 10.0,
        "SINS should drift badly over 2 minutes: {long} m"
    );
}

#[test]
fn sins_follows_a_constant_velocity_walk() {
    let walk = straight_walk(20.0, 2.0, 0.7);
    let s = spec("baseline: { sins: { gravity: 9.81 } }");
    let end = *sins_positions(&s, &walk).last().unwrap();
    let error = (end - walk.position.last().unwrap()).xy().norm();
    assert!(error < 0.05, "ends {error} m off after 24 m");
}

#[test]
fn pdr_walks_a_straight_line_one_stride_per_step() {
    let s = spec("baseline: { pdr: { align_seconds: 0.0 } }\n");
    let walk = straight_walk(20.0, 2.0, 0.7);
    let truth = walk.positions_xy();
    let (positions, steps) = pdr::track(
        &s.baseline.pdr,
        &walk.times,
        &walk.acc,
        &walk.orientation_truth,
        &truth,
    );
    // 2 steps per second for 20 s: 40 foot strikes (the first and last may fall at the ends).
    assert!((39..=41).contains(&steps.len()), "{} steps", steps.len());
    let end = positions.last().unwrap();
    let expected = steps.len() as f64 * s.baseline.pdr.stride_m;
    let travelled = distance(*end, truth[0]);
    assert!((travelled - expected).abs() < 1e-6);
    let direction = (end[1] - truth[0][1]).atan2(end[0] - truth[0][0]);
    assert!((direction - 0.7).abs() < 1e-6, "heading {direction}");
}

#[test]
fn pdr_and_sins_do_not_move_a_device_turning_in_place() {
    let turn = turning_in_place(20.0, 0.8);
    let s = spec("baseline: { sins: { gravity: 9.81, attitude: gyro } }\n");
    let truth = turn.positions_xy();
    let (positions, steps) = pdr::track(
        &s.baseline.pdr,
        &turn.times,
        &turn.acc,
        &turn.orientation_truth,
        &truth,
    );
    assert!(
        steps.is_empty(),
        "{} steps detected while standing",
        steps.len()
    );
    assert!(distance(*positions.last().unwrap(), truth[0]) < 1e-12);
    let end = *sins_positions(&s, &turn).last().unwrap();
    assert!((end - turn.position[0]).norm() < 1e-6);
}

#[test]
fn pdr_counts_the_synthetic_walkers_steps_within_a_few_percent() {
    let s = spec("");
    for subject in synthetic::subjects(&spec("").dataset) {
        let (walk, truth_steps) = synthetic::walk_with_steps(&subject, "w", 120.0, RATE, 5);
        let steps = pdr::detect_steps(&s.baseline.pdr, &walk.times, &walk.acc);
        let error = (steps.len() as f64 - truth_steps.len() as f64) / truth_steps.len() as f64;
        assert!(
            error.abs() < 0.05,
            "{} ({}): {} steps detected, {} taken",
            subject.name,
            subject.attachment.name(),
            steps.len(),
            truth_steps.len()
        );
    }
}

/// Every sequence of the synthetic dataset, all of them test sequences too (baselines other
/// than RIDI do not train).
fn splits(spec: &RunSpec) -> DatasetSplits {
    let sequences = synthetic::generate(&spec.dataset);
    let test = sequences
        .iter()
        .filter(|s| s.name.ends_with("_w2"))
        .map(|s| (TestGroup::Seen, s.clone()))
        .collect();
    DatasetSplits {
        train: sequences
            .into_iter()
            .filter(|s| !s.name.ends_with("_w2"))
            .collect(),
        val: Vec::new(),
        test,
    }
}

fn mean_ate(spec: &RunSpec, splits: &DatasetSplits) -> f64 {
    let baseline = baselines::registry::baseline(spec.model.name).expect("a baseline");
    let outcome = baselines::run(baseline, spec, splits).unwrap();
    outcome.sequences.iter().map(|r| r.metrics.ate).sum::<f64>() / outcome.sequences.len() as f64
}

#[test]
fn on_the_synthetic_source_sins_drifts_badly_pdr_is_roughly_right_and_ridi_learns_better() {
    let mut s = spec("");
    let data = splits(&s);
    let mut ate = std::collections::BTreeMap::new();
    for model in [ModelKind::Sins, ModelKind::Pdr, ModelKind::Ridi] {
        s.model.name = model;
        ate.insert(model.name(), mean_ate(&s, &data));
    }
    eprintln!(
        "mean ATE over {} test walks of 60 s: {ate:?}",
        data.test.len()
    );
    assert!(ate["sins"] > 3.0 * ate["pdr"], "{ate:?}");
    assert!(ate["pdr"] < 10.0, "{ate:?}");
    assert!(ate["ridi"] < ate["pdr"], "{ate:?}");
}

#[test]
fn ridi_learns_speed_in_the_heading_frame_and_keeps_still_devices_still() {
    use ctin_exp::baselines::ridi::{Oriented, Ridi};
    let s = spec("");
    // Training: straight walks at four speeds (cadence rising with speed, 0.6 m per step) in
    // four headings, and devices standing still.
    let mut train: Vec<Sequence> = Vec::new();
    for (k, speed) in [0.8, 1.0, 1.2, 1.4].into_iter().enumerate() {
        for heading in [0.0, 1.5, 3.0, 4.5] {
            train.push(walk_at(30.0, speed / 0.6, heading + 0.2 * k as f64, speed));
        }
    }
    for rate in [0.0, 0.4, 0.8, -0.5] {
        train.push(turning_in_place(30.0, rate));
    }
    let oriented: Vec<Oriented> = train
        .iter()
        .map(|q| Oriented::new(q, &q.orientation_truth))
        .collect();
    let model = Ridi::train(&s.baseline.ridi, &oriented, 200, 10, 1).unwrap();
    let track = |walk: &Sequence| {
        let input = Oriented::new(walk, &walk.orientation_truth);
        let starts = ctin_exp::data::windows::evaluation_starts(walk.len(), 200, 10);
        let per_window = model.predict(&input, &starts, 200);
        let velocity = ctin_exp::data::windows::stitch_window_predictions(
            &walk.times,
            &starts,
            200,
            &per_window,
        );
        ctin_exp::eval::integrate_velocity(&walk.times, &velocity, walk.positions_xy()[0])
    };

    // A constant-velocity walk in a heading and at a speed it never saw.
    let walk = walk_at(20.0, 1.1 / 0.6, 2.2, 1.1);
    let truth = walk.positions_xy();
    let end = *track(&walk).last().unwrap();
    let true_end = *truth.last().unwrap();
    let travelled = distance(true_end, truth[0]);
    assert!(
        distance(end, true_end) < 0.1 * travelled,
        "ends {} m from the truth after {travelled} m",
        distance(end, true_end)
    );
    // Standing still, and turning in place at a rate it never saw: no walk.
    for still in [turning_in_place(20.0, 0.0), turning_in_place(20.0, 0.6)] {
        let end = *track(&still).last().unwrap();
        let moved = distance(end, still.positions_xy()[0]);
        assert!(
            moved < 1.0,
            "{} at {} rad/s: moved {moved} m standing still",
            still.name,
            still.gyro[0].z
        );
    }
}

#[test]
fn every_model_is_a_network_of_one_architecture_or_exactly_one_baseline() {
    use ctin_exp::model::registry::ARCHITECTURES;
    use ctin_exp::spec::ModelKind;
    for kind in ModelKind::ALL {
        let architectures = ARCHITECTURES
            .iter()
            .filter(|a| a.kinds.contains(&kind))
            .count();
        let runners = baselines::registry::BASELINES
            .iter()
            .filter(|b| b.kinds.contains(&kind))
            .count();
        if kind.is_network() {
            assert_eq!((architectures, runners), (1, 0), "{}", kind.name());
        } else {
            assert_eq!((architectures, runners), (0, 1), "{}", kind.name());
        }
    }
}

#[test]
fn every_model_serde_knows_is_listed_once_in_all() {
    use ctin_exp::spec::ModelKind;
    // Names equal serde's spelling: `spec::every_enums_name_is_serdes_spelling_of_it`.
    let listed: Vec<String> = ModelKind::ALL
        .iter()
        .map(|k| k.name().to_string())
        .collect();
    assert_eq!(listed, crate::common::serde_variants::<ModelKind>());
}
