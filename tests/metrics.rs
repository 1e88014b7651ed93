//! Metric values on hand-computed trajectories (REFERENCE.md §5).

use ctin_exp::eval::metrics::{
    absolute_trajectory_error, distance_relative_error, time_relative_error, velocity_mse,
};
use ctin_exp::eval::trajectory::cumulative_path_length;
use ctin_exp::eval::{MetricConvention, MetricsSpec, compute_metrics, integrate_velocity};

const RMSE: MetricConvention = MetricConvention::Rmse;

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-9, "{a} != {b}");
}

/// A straight walk along x at 1 m/s sampled at 8 Hz for 10 s (steps of exactly 0.125 m), and a
/// prediction 10 % too fast.
fn straight_walk() -> (Vec<f64>, Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let times: Vec<f64> = (0..=80).map(|i| i as f64 / 8.0).collect();
    let truth = times.iter().map(|&t| [t, 0.0]).collect();
    let predicted = times.iter().map(|&t| [1.1 * t, 0.0]).collect();
    (times, truth, predicted)
}

#[test]
fn perfect_prediction_has_zero_error() {
    let (times, truth, _) = straight_walk();
    let velocity = vec![[1.0, 0.0]; times.len()];
    let m = compute_metrics(
        &MetricsSpec::default(),
        &times,
        &truth,
        &truth,
        &velocity,
        &velocity,
    );
    assert_eq!(
        (m.ate, m.t_rte, m.d_rte, m.pde, m.velocity_mse),
        (0.0, 0.0, 0.0, 0.0, 0.0)
    );
    close(m.path_length_m, 10.0);
    close(m.duration_s, 10.0);
}

#[test]
fn constant_offset_counts_in_ate_but_not_in_relative_errors() {
    let (times, truth, _) = straight_walk();
    let shifted: Vec<[f64; 2]> = truth.iter().map(|p| [p[0] + 3.0, p[1] + 4.0]).collect();
    close(absolute_trajectory_error(RMSE, &shifted, &truth), 5.0);
    close(
        absolute_trajectory_error(MetricConvention::Ronin, &shifted, &truth),
        5.0 / 2f64.sqrt(),
    );
    close(time_relative_error(RMSE, &shifted, &truth, 16), 0.0);
    let path = cumulative_path_length(&truth);
    close(
        distance_relative_error(RMSE, &shifted, &truth, &path, 1.0),
        0.0,
    );
    let v = vec![[1.0, 0.0]; times.len()];
    let m = compute_metrics(&MetricsSpec::default(), &times, &shifted, &truth, &v, &v);
    close(m.pde, 5.0 / 10.0);
}

#[test]
fn drift_of_ten_percent() {
    let (times, truth, predicted) = straight_walk();
    // ATE: error 0.1·t_i, t_i = i/8 for i = 0..=80; Σ i² = 80·81·161/6.
    let mean_t2 = (80.0 * 81.0 * 161.0 / 6.0) / 64.0 / 81.0;
    close(
        absolute_trajectory_error(RMSE, &predicted, &truth),
        0.1 * f64::sqrt(mean_t2),
    );
    // T-RTE over 2 s = 16 frames: every window drifts 0.2 m.
    close(time_relative_error(RMSE, &predicted, &truth, 16), 0.2);
    // D-RTE over 1 m = 8 frames at 1 m/s: every window drifts 0.1 m.
    let path = cumulative_path_length(&truth);
    close(
        distance_relative_error(RMSE, &predicted, &truth, &path, 1.0),
        0.1,
    );
    // With the default 60 s window the 10 s walk is short: end-to-end drift (1 m) × 480/81.
    let spec = MetricsSpec {
        rte_seconds: 60.0,
        ..MetricsSpec::default()
    };
    let vp = vec![[1.1, 0.0]; times.len()];
    let vt = vec![[1.0, 0.0]; times.len()];
    let m = compute_metrics(&spec, &times, &predicted, &truth, &vp, &vt);
    assert_eq!(m.rte_frames, 480);
    close(m.t_rte, (1.1 * 10.0 - 10.0) * 480.0 / 81.0);
    close(m.pde, 1.0 / 10.0);
    close(m.velocity_mse, 0.01 / 2.0);
}

#[test]
fn rte_window_comes_from_the_sequence_rate() {
    // The same 2 s window is 16 frames at 8 Hz and 32 frames at 16 Hz: same metric.
    for rate in [8.0, 16.0] {
        let times: Vec<f64> = (0..=(10.0 * rate) as usize)
            .map(|i| i as f64 / rate)
            .collect();
        let truth: Vec<[f64; 2]> = times.iter().map(|&t| [t, 0.0]).collect();
        let predicted: Vec<[f64; 2]> = times.iter().map(|&t| [1.1 * t, 0.0]).collect();
        let v = vec![[0.0, 0.0]; times.len()];
        let spec = MetricsSpec {
            rte_seconds: 2.0,
            ..MetricsSpec::default()
        };
        let m = compute_metrics(&spec, &times, &predicted, &truth, &v, &v);
        assert_eq!(m.rte_frames, (2.0 * rate) as usize);
        close(m.t_rte, 0.2);
    }
}

#[test]
fn turning_error_in_d_rte() {
    // Truth walks a square's two sides (x then y); the prediction walks x then -y.
    let mut truth = Vec::new();
    let mut predicted = Vec::new();
    for i in 0..=8 {
        truth.push([i as f64 * 0.25, 0.0]);
        predicted.push([i as f64 * 0.25, 0.0]);
    }
    for i in 1..=8 {
        truth.push([2.0, i as f64 * 0.25]);
        predicted.push([2.0, -(i as f64) * 0.25]);
    }
    let path = cumulative_path_length(&truth);
    // Windows of 1 m = 4 samples; start s covers y-samples k = max(0, s+4-8) .. error 2·0.25·k.
    let mut sum = 0.0;
    let mut count = 0;
    for s in 0..=12 {
        let end = s + 4;
        let err_end = if end > 8 { 0.5 * (end - 8) as f64 } else { 0.0 };
        let err_start = if s > 8 { 0.5 * (s - 8) as f64 } else { 0.0 };
        sum += (err_end - err_start).powi(2);
        count += 1;
    }
    close(
        distance_relative_error(RMSE, &predicted, &truth, &path, 1.0),
        (sum / count as f64).sqrt(),
    );
}

#[test]
fn velocity_integrates_to_positions() {
    let times = [0.0, 0.5, 1.0, 2.0];
    let velocity = [[2.0, 0.0], [0.0, 2.0], [1.0, 1.0], [9.0, 9.0]];
    let positions = integrate_velocity(&times, &velocity, [1.0, 1.0]);
    assert_eq!(
        positions,
        vec![[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [3.0, 3.0]]
    );
    close(velocity_mse(&[[1.0, 2.0]], &[[0.0, 0.0]]), 2.5);
}

#[test]
fn every_metrics_column_is_serdes_spelling_and_its_index_its_place_in_the_table() {
    use ctin_exp::spec::metrics::Metric;
    for (position, metric) in Metric::ALL.into_iter().enumerate() {
        assert_eq!(metric.index(), position);
    }
    // Every variant is in the table, in the order serde declares them (which `index` follows);
    // columns equal serde's spelling: `spec::every_enums_name_is_serdes_spelling_of_it`.
    let columns: Vec<String> = Metric::ALL.iter().map(|m| m.column().to_string()).collect();
    assert_eq!(columns, crate::common::serde_variants::<Metric>());
    // A sequence's values follow the table: PDE is shown in %.
    let m = ctin_exp::eval::SequenceMetrics {
        ate: 1.0,
        t_rte: 2.0,
        d_rte: 3.0,
        pde: 0.04,
        velocity_mse: 5.0,
        rte_frames: 1,
        path_length_m: 1.0,
        duration_s: 1.0,
    };
    assert_eq!(
        Metric::ALL.map(|metric| m.value(metric)),
        [1.0, 2.0, 3.0, 4.0, 5.0]
    );
}

/// Coverage, NEES and log-likelihood of five hand-computed samples, two of which cannot be
/// judged (a NaN σ, a zero σ); a boundary error of exactly 3σ counts as within 3σ.
#[test]
fn calibration_arithmetic_matches_hand_computed_values() {
    use ctin_exp::eval::Calibration;
    let truth = vec![[0.0, 0.0]; 5];
    // Errors and σ chosen so every e/σ is exact: (0.5, -1.5), (2.5, 0), (-3, 3.5).
    let predicted = [
        [0.5, -1.5],
        [2.5, 0.0],
        [-0.75, 3.5],
        [0.0, 0.0],
        [1.0, 1.0],
    ];
    let sigma = [
        [1.0, 1.0],
        [1.0, 2.0],
        [0.25, 1.0],
        [f64::NAN, 1.0],
        [1.0, 0.0],
    ];
    let c = Calibration::of(&predicted, &truth, &sigma).unwrap();
    assert_eq!((c.samples, c.skipped), (3, 2));
    let third = 1.0 / 3.0;
    // x: |z| = 0.5, 2.5, 3; y: |z| = 1.5, 0, 3.5.
    for (got, want) in c.within_sigma[0].iter().zip([third, third, 1.0]) {
        close(*got, want);
    }
    for (got, want) in c.within_sigma[1]
        .iter()
        .zip([third, 2.0 * third, 2.0 * third])
    {
        close(*got, want);
    }
    // NEES: (0.25 + 2.25) + (6.25 + 0) + (9 + 12.25) = 30 over 3 samples.
    close(c.nees, 10.0);
    // log N(e; 0, diag σ²) = -z²/2 - ln σx - ln σy - ln 2π per sample.
    let ln_2pi = (2.0 * std::f64::consts::PI).ln();
    let want = (-1.25 + (-3.125 - 2f64.ln()) + (-10.625 - 0.25f64.ln()) - 3.0 * ln_2pi) / 3.0;
    close(c.log_likelihood, want);
    // The curve pools both axes: within 1σ 2 of 6 errors (0.5 and 0), within 3σ 5 of 6.
    let at = |k: f64| {
        let i = ctin_exp::eval::uncertainty::CURVE_SIGMAS
            .iter()
            .position(|s| (s - k).abs() < 1e-12)
            .unwrap();
        c.curve[i]
    };
    close(at(1.0), 2.0 / 6.0);
    close(at(3.0), 5.0 / 6.0);
    close(at(0.1), 1.0 / 6.0);
    // Nothing to judge: no calibration.
    assert!(Calibration::of(&[[0.0, 0.0]], &[[1.0, 0.0]], &[[0.0, 1.0]]).is_none());
}

/// Gaussian errors judged against their own σ reach the Gaussian's coverage and a NEES of 2;
/// the same errors against σ halved (a planted miscalibration) fall to the coverage of 0.5σ,
/// 1σ and 1.5σ and a NEES of 8; pooling two halves equals judging them together.
#[test]
fn calibrated_and_halved_sigmas_give_the_gaussian_coverages() {
    use ctin_exp::eval::Calibration;
    use ctin_exp::eval::uncertainty::expected_coverage;
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let n = 200_000;
    let sigma: Vec<[f64; 2]> = (0..n)
        .map(|_| [rng.random_range(0.05..2.0), rng.random_range(0.05..2.0)])
        .collect();
    let predicted = crate::common::gaussian_errors(&sigma, &mut rng);
    let truth = vec![[0.0, 0.0]; n];
    let calibrated = Calibration::of(&predicted, &truth, &sigma).unwrap();
    let halved: Vec<[f64; 2]> = sigma.iter().map(|s| [s[0] / 2.0, s[1] / 2.0]).collect();
    let overconfident = Calibration::of(&predicted, &truth, &halved).unwrap();
    for axis in 0..2 {
        for k in 0..3 {
            let sigmas = (k + 1) as f64;
            let near = |got: f64, want: f64| assert!((got - want).abs() < 0.005, "{got} vs {want}");
            near(calibrated.within_sigma[axis][k], expected_coverage(sigmas));
            near(
                overconfident.within_sigma[axis][k],
                expected_coverage(sigmas / 2.0),
            );
        }
    }
    assert!((calibrated.nees - 2.0).abs() < 0.03, "{}", calibrated.nees);
    assert!(
        (overconfident.nees - 8.0).abs() < 0.12,
        "{}",
        overconfident.nees
    );
    assert!(overconfident.log_likelihood < calibrated.log_likelihood);
    // 68.3 / 95.4 / 99.7 %.
    close((expected_coverage(1.0) * 1000.0).round(), 683.0);
    close((expected_coverage(2.0) * 1000.0).round(), 954.0);
    close((expected_coverage(3.0) * 1000.0).round(), 997.0);
    // Pooling is the statistics of all samples together.
    let half = n / 2;
    let first = Calibration::of(&predicted[..half], &truth[..half], &sigma[..half]).unwrap();
    let second = Calibration::of(&predicted[half..], &truth[half..], &sigma[half..]).unwrap();
    let pooled = Calibration::pooled([&first, &second]).unwrap();
    assert_eq!(pooled.samples, calibrated.samples);
    for (a, b) in pooled.curve.iter().zip(&calibrated.curve) {
        assert!((a - b).abs() < 1e-12);
    }
    assert!((pooled.nees - calibrated.nees).abs() < 1e-9);
    assert!((pooled.log_likelihood - calibrated.log_likelihood).abs() < 1e-9);
}
