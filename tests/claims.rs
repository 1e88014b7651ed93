//! Claims and their verdicts: the signed-rank test and Holm's correction against reference
//! values, the bootstrap's pairing, planted effects, the null models, the grid's `claims:`, and
//! `compare`'s exit 6 when a conclusion stops holding.

use crate::common::{TINY_GRID, ctin_exp, stderr, stdout, write};
use ctin_exp::analysis::claims::{self, ClaimResult, Verdict};
use ctin_exp::analysis::hypothesis::{exact_cdf, holm, signed_rank};
use ctin_exp::analysis::method::method_keys;
use ctin_exp::analysis::stats::{self, Paired, SeedSequenceErrors};
use ctin_exp::analysis::{METRICS, floor, results_table, summarize};
use ctin_exp::data::TestGroup;
use ctin_exp::eval::SequenceMetrics;
use ctin_exp::plan::{self, Plan, PlannedRun};
use ctin_exp::spec::{Grid, ModelKind};
use ctin_exp::store::{NullModelResult, ResultsDir, RunRecord, RunStatus, SequenceResult};
use std::collections::BTreeMap;
use std::path::Path;

#[test]
fn the_exact_signed_rank_distribution_matches_the_published_table() {
    // Critical values of the two-sided 5 % test (one tail 2.5 %): n = 10 → 8, n = 20 → 52 (any
    // table of Wilcoxon's T); the probabilities are scipy's `_get_wilcoxon_distr`.
    for (n, w, expected) in [
        (10, 8, 0.0244140625),
        (10, 9, 0.0322265625),
        (20, 52, 0.02422046661376953),
        (20, 53, 0.026584625244140625),
    ] {
        let p = exact_cdf(n, w);
        assert!(
            (p - expected).abs() < 1e-12,
            "n {n} w {w}: {p} vs {expected}"
        );
    }
    assert!(exact_cdf(10, 8) <= 0.025 && exact_cdf(10, 9) > 0.025);
    assert!(exact_cdf(20, 52) <= 0.025 && exact_cdf(20, 53) > 0.025);
    assert!((exact_cdf(7, 28) - 1.0).abs() < 1e-12);
}

/// The two-sided p-value of the signed-rank statistic by brute force: every sign pattern of the
/// non-zero differences' mean ranks, counted (an implementation independent of the one tested).
fn enumerated_p(differences: &[f64]) -> f64 {
    let mut magnitudes: Vec<f64> = differences
        .iter()
        .filter(|d| **d != 0.0)
        .map(|d| d.abs())
        .collect();
    magnitudes.sort_by(f64::total_cmp);
    let rank = |m: f64| {
        let below = magnitudes.iter().filter(|x| **x < m).count();
        let equal = magnitudes.iter().filter(|x| **x == m).count();
        below as f64 + (equal as f64 + 1.0) / 2.0
    };
    let ranks: Vec<f64> = magnitudes.iter().map(|&m| rank(m)).collect();
    let observed: f64 = differences
        .iter()
        .filter(|d| **d > 0.0)
        .map(|d| rank(d.abs()))
        .sum();
    let total: f64 = ranks.iter().sum();
    let extreme = observed.min(total - observed);
    let n = ranks.len();
    let at_most = (0u64..1 << n)
        .filter(|signs| {
            let w: f64 = (0..n)
                .filter(|i| signs >> i & 1 == 1)
                .map(|i| ranks[i])
                .sum();
            w <= extreme + 1e-9
        })
        .count();
    (2.0 * at_most as f64 / (1u64 << n) as f64).min(1.0)
}

#[test]
fn signed_rank_p_values_match_scipy() {
    // scipy.stats.wilcoxon 1.17.1 with its defaults (the exact ones) and, above 50 differences,
    // method="approx" (normal approximation with the tie correction, no continuity correction);
    // small tied samples against an enumeration of every sign pattern.
    let exact = [1.5, -0.3, 2.1, 0.8, -1.1, 3.0, 0.4, 2.6, -0.2, 1.9];
    let r = signed_rank(&exact);
    assert!(r.exact);
    assert_eq!((r.n, r.w_plus), (10, 47.0));
    assert!((r.p_value - 0.048828125).abs() < 1e-12, "{}", r.p_value);

    let one_sided_run = [0.5, 1.2, -0.3, 0.9, 2.2, 1.7, 0.8, -0.1, 1.1, 0.6, 1.4, 0.2];
    let r = signed_rank(&one_sided_run);
    assert!((r.p_value - 0.00341796875).abs() < 1e-12, "{}", r.p_value);

    let tied_with_zero = [
        0.0, 1.0, -1.0, 2.0, 2.0, 3.0, -4.0, 5.0, 5.0, 5.0, 6.0, -2.0,
    ];
    let r = signed_rank(&tied_with_zero);
    assert!(r.exact, "ties in a small sample are counted exactly");
    assert_eq!(r.n, 11, "the zero is dropped");
    assert_eq!(r.w_plus, 53.5);
    let enumerated = enumerated_p(&tied_with_zero);
    assert!(
        (r.p_value - enumerated).abs() < 1e-12,
        "{} vs {enumerated}",
        r.p_value
    );
    // Where the normal approximation would claim more than any sign pattern can give.
    let four_ties = signed_rank(&[1.0; 4]);
    assert!(
        (four_ties.p_value - 0.125).abs() < 1e-12,
        "{}",
        four_ties.p_value
    );
    assert!((four_ties.p_value - enumerated_p(&[1.0; 4])).abs() < 1e-12);

    let large = [
        0.301, 0.599, 0.026, -0.591, -0.155, -0.692, 0.36, 1.64, -0.192, -0.32, 0.79, 0.657, 0.405,
        -0.63, 0.271, 0.995, -1.044, -0.158, -1.601, -0.99, -1.542, 0.065, -0.967, 0.571, 0.457,
        0.113, -2.217, -0.239, 0.251, 0.413, -1.23, -0.178, -0.679, -0.509, 1.361, -0.508, 0.267,
        1.184, -0.284, 0.188, 0.41, 0.364, -0.925, 0.376, 1.659, -1.247, 1.159, 0.419, -0.341, 2.3,
        1.062, -0.899, 0.375, 0.877, 0.111, 0.983, 0.233, 0.967, 1.739, -0.376,
    ];
    let r = signed_rank(&large);
    assert!(
        !r.exact,
        "60 differences (with ties) use the normal approximation"
    );
    assert_eq!(r.w_plus, 1035.0);
    assert!(
        (r.p_value - 0.37702108493804265).abs() < 1e-9,
        "{}",
        r.p_value
    );

    let nothing = signed_rank(&[0.0, 0.0]);
    assert_eq!((nothing.n, nothing.p_value), (0, 1.0));
}

#[test]
fn holm_steps_down_and_keeps_the_order_monotone() {
    // Sorted: 0.005 × 4 = 0.02, 0.01 × 3 = 0.03, 0.03 × 2 = 0.06, 0.04 × 1 = 0.04 → 0.06.
    let adjusted = holm(&[0.01, 0.04, 0.03, 0.005]);
    let expected = [0.03, 0.06, 0.06, 0.02];
    for (a, e) in adjusted.iter().zip(expected) {
        assert!((a - e).abs() < 1e-12, "{adjusted:?}");
    }
    assert_eq!(holm(&[0.5, 0.9]), vec![1.0, 1.0]);
    assert!(holm(&[]).is_empty());
}

/// Seed → sequence → every metric equal to `value(seed, j)`.
fn errors(
    seeds: &[u64],
    sequences: usize,
    value: impl Fn(u64, usize) -> f64,
) -> SeedSequenceErrors {
    seeds
        .iter()
        .map(|&seed| {
            let by_sequence = (0..sequences)
                .map(|j| (format!("s{j:02}"), [value(seed, j); METRICS.len()]))
                .collect();
            (seed, by_sequence)
        })
        .collect()
}

#[test]
fn the_bootstrap_pairs_sequences_and_resamples_seeds() {
    // Sequences differ by metres, the methods by a steady 5 cm: only pairing sees the 5 cm.
    let hard = |j: usize| 1.0 + 3.0 * ((j * 7) % 11) as f64;
    let reference = errors(&[1, 2, 3], 12, |s, j| hard(j) + 0.001 * s as f64);
    let other = errors(&[1, 2, 3], 12, |s, j| hard(j) + 0.05 + 0.001 * s as f64);
    let d = stats::difference(&reference, &other, 0, "paired").unwrap();
    assert!((d.difference - 0.05).abs() < 1e-9, "{d:?}");
    assert!(d.low > 0.04 && d.high < 0.06, "paired interval {d:?}");
    // Unpaired resampling (independent picks per method) would span the sequences' spread.
    let paired = Paired::of(&reference, &other, 0);
    let spread = paired
        .seed_means()
        .iter()
        .map(|(a, _)| *a)
        .fold(0.0, f64::max);
    assert!(spread > 10.0 * (d.high - d.low));

    // One sequence, three seeds each: the seeds alone make the interval.
    let reference = errors(&[1, 2, 3], 1, |s, _| 1.0 + 0.1 * s as f64);
    let other = errors(&[1, 2, 3], 1, |s, _| 1.5 + 0.1 * s as f64);
    let d = stats::difference(&reference, &other, 0, "seeds").unwrap();
    assert!(d.low < d.difference && d.difference < d.high, "{d:?}");
    assert!(d.high - d.low > 0.05, "the seeds' spread widens it: {d:?}");
    // The same label gives the same interval; the generator is fixed.
    assert_eq!(stats::difference(&reference, &other, 0, "seeds"), Some(d));
}

/// The planned runs of a synthetic grid (no files needed).
fn planned(text: &str) -> Plan {
    let grid = Grid::parse(Path::new("claims.yaml"), text.to_string()).expect("the grid parses");
    plan::expand(&grid).expect("the grid expands")
}

fn metrics(value: f64) -> SequenceMetrics {
    SequenceMetrics {
        ate: value,
        t_rte: value,
        d_rte: value,
        pde: value / 100.0,
        velocity_mse: value,
        rte_frames: 100,
        path_length_m: 50.0,
        duration_s: 60.0,
    }
}

fn sequences(values: &[f64]) -> Vec<SequenceResult> {
    values
        .iter()
        .enumerate()
        .map(|(j, &v)| SequenceResult {
            sequence: format!("walk{j:02}"),
            subject: "s0".into(),
            attachment: "handheld".into(),
            group: TestGroup::Seen,
            metrics: metrics(v),
            inference_s: 0.0,
            calibration: None,
        })
        .collect()
}

/// A committed record of `run` whose sequence j scores `value(j)`.
fn record(run: &PlannedRun, value: impl Fn(usize) -> f64) -> RunRecord {
    RunRecord {
        sequences: sequences(&(0..12).map(value).collect::<Vec<_>>()),
        ..RunRecord::for_run(run, "test", RunStatus::Completed)
    }
}

const PAIR_GRID: &str = "\
name: pair
axes:
  model.name: [ctin, r_resnet]
seeds: [1, 2, 3]
claims:
  - { better: \"model.name=ctin\", than: \"model.name=r_resnet\", metric: velocity_mse, group: seen }
";

/// Records of [`PAIR_GRID`]: R-ResNet scores `base(j)` (+ a little per seed), CTIN `ctin(j)`.
fn pair_records(plan: &Plan, ctin: impl Fn(usize, f64) -> f64) -> Vec<RunRecord> {
    let base = |j: usize| 2.0 + 0.37 * ((j * 5) % 7) as f64;
    plan.runs
        .iter()
        .map(|run| {
            let noise = 0.002 * run.seed as f64;
            if run.spec.model.name == ModelKind::Ctin {
                record(run, |j| ctin(j, base(j)) + noise)
            } else {
                record(run, |j| base(j) + noise)
            }
        })
        .collect()
}

fn judged(plan: &Plan, records: &[RunRecord]) -> Vec<ClaimResult> {
    let table = results_table(records, &plan.axis_keys).unwrap();
    let errors = stats::errors_by_method(&table).unwrap();
    claims::judge(&claims::all_claims(&plan.claims), records, &errors).results
}

fn find<'a>(results: &'a [ClaimResult], words: &str) -> &'a ClaimResult {
    results
        .iter()
        .find(|c| c.words == words)
        .unwrap_or_else(|| panic!("no claim {words:?} in {results:#?}"))
}

#[test]
fn planted_effects_are_reproduced_refuted_or_inconclusive_with_a_sample_size_hint() {
    let plan = planned(PAIR_GRID);
    let words = "CTIN better than R-ResNet on vel. MSE";

    let better = judged(&plan, &pair_records(&plan, |_, b| 0.7 * b));
    let c = find(&better, words);
    assert_eq!(c.verdict, Verdict::Reproduced, "{c:#?}");
    assert!((c.effect_pct - 30.0).abs() < 0.5, "{c:#?}");
    assert!(c.low_pct > 25.0 && c.high_pct < 35.0, "{c:#?}");
    assert_eq!((c.sequences, c.better_seeds, c.than_seeds), (12, 3, 3));
    assert_eq!(c.prob_improvement, 1.0);
    assert_eq!(c.runs.len(), 6, "both methods' runs");
    assert!(c.p_holm >= c.p_value, "Holm never lowers a p-value");
    // The paper's Table 2 claims apply too (synthetic is not one of its datasets).
    assert_eq!(
        find(&better, "CTIN better than R-ResNet on ATE (m)").origin,
        claims::Origin::Table2
    );

    let worse = judged(&plan, &pair_records(&plan, |_, b| 1.3 * b));
    let c = find(&worse, words);
    assert_eq!(c.verdict, Verdict::Refuted, "{c:#?}");
    assert!(c.high_pct < 0.0 && c.prob_improvement == 0.0);

    // A small effect drowned in per-sequence noise: inconclusive, with how many sequences the
    // observed effect would need.
    let noisy = judged(
        &plan,
        &pair_records(&plan, |j, b| {
            b - 0.02 + 0.3 * if j % 2 == 0 { 1.0 } else { -1.0 } * (1 + j % 3) as f64 / 3.0
        }),
    );
    let c = find(&noisy, words);
    assert_eq!(c.verdict, Verdict::Inconclusive, "{c:#?}");
    assert!(c.low_pct < 0.0 && c.high_pct > 0.0, "{c:#?}");
    assert!(
        c.hint.contains("paired test sequences")
            && (c.hint.contains("would reproduce it") || c.hint.contains("would refute it")),
        "{}",
        c.hint
    );
    let needed: usize = c
        .hint
        .split("about ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("a number in {:?}", c.hint));
    assert!(needed > 12, "{}", c.hint);
}

#[test]
fn the_holm_correction_is_applied_over_the_whole_family() {
    // One sequence's worth of evidence per claim: p is small alone but not after correction.
    let plan = planned(PAIR_GRID);
    let results = judged(
        &plan,
        &pair_records(&plan, |j, b| if j < 9 { 0.9 * b } else { 1.02 * b }),
    );
    let family: Vec<f64> = results.iter().map(|c| c.p_value).collect();
    let expected = holm(&family);
    for (c, e) in results.iter().zip(expected) {
        assert_eq!(c.p_holm, e, "{}", c.words);
    }
    assert!(
        results.len() >= 4,
        "the grid's claim and the paper's three Table 2 claims"
    );
    let c = find(&results, "CTIN better than R-ResNet on vel. MSE");
    assert!(c.p_holm > c.p_value, "{c:#?}");
}

#[test]
fn claims_apply_only_where_the_sweep_has_both_methods() {
    let plan = planned("name: one\naxes:\n  model.name: [r_tcn]\nseeds: [1]\n");
    let records: Vec<RunRecord> = plan
        .runs
        .iter()
        .map(|r| record(r, |j| 1.0 + j as f64))
        .collect();
    assert!(judged(&plan, &records).is_empty());
}

/// A record with the null models beside it, `still` scoring `still(j)`.
fn with_still(mut record: RunRecord, still: impl Fn(usize) -> f64) -> RunRecord {
    let values: Vec<f64> = (0..12).map(still).collect();
    record.null_models = vec![
        NullModelResult {
            model: ModelKind::Still,
            sequences: sequences(&values),
        },
        NullModelResult {
            model: ModelKind::MeanVelocity,
            sequences: sequences(&values.iter().map(|v| v * 1.01).collect::<Vec<_>>()),
        },
    ];
    record
}

#[test]
fn a_learned_model_within_the_noise_of_still_is_marked_and_the_metric_named() {
    let plan = planned(PAIR_GRID);
    // R-ResNet learned nothing (still's errors ± noise); CTIN halves them.
    let records: Vec<RunRecord> = pair_records(&plan, |_, b| 0.5 * b)
        .into_iter()
        .map(|r| {
            with_still(r, |j| {
                2.0 + 0.37 * ((j * 5) % 7) as f64 + 0.05 * (j % 2) as f64 - 0.025
            })
        })
        .collect();
    let table = results_table(&records, &plan.axis_keys).unwrap();
    let summary = summarize(&table).unwrap();
    let methods: Vec<&str> = summary.iter().map(|r| r.method.as_str()).collect();
    assert!(
        methods.contains(&"Still") && methods.contains(&"Mean velocity"),
        "{methods:?}"
    );
    let still = summary.iter().find(|r| r.method == "Still").unwrap();
    assert_eq!(
        still.seeds, 1,
        "a null model is taken from one record, not once per run"
    );

    let checks = floor::floor_checks(
        &summary,
        &stats::errors_by_method(&table).unwrap(),
        &method_keys(&records),
    );
    assert_eq!(checks.len(), 1);
    let check = &checks[0];
    assert!(
        check.not_below.contains(&("R-ResNet".to_string(), 0)),
        "{check:#?}"
    );
    assert!(
        !check.not_below.iter().any(|(m, _)| m == "CTIN"),
        "{check:#?}"
    );
    assert!(
        check.undiscriminating.is_empty(),
        "CTIN clears still everywhere"
    );

    let results = judged(&plan, &records);
    assert_eq!(
        find(&results, "CTIN better than Still on ATE (m)").verdict,
        Verdict::Reproduced
    );
    assert_ne!(
        find(&results, "R-ResNet better than Still on ATE (m)").verdict,
        Verdict::Reproduced
    );

    // When no learned model clears still, the metric does not discriminate.
    let none: Vec<RunRecord> = pair_records(&plan, |_, b| b)
        .into_iter()
        .map(|r| with_still(r, |j| 2.0 + 0.37 * ((j * 5) % 7) as f64))
        .collect();
    let table = results_table(&none, &plan.axis_keys).unwrap();
    let summary = summarize(&table).unwrap();
    let checks = floor::floor_checks(
        &summary,
        &stats::errors_by_method(&table).unwrap(),
        &method_keys(&none),
    );
    assert_eq!(
        checks[0].undiscriminating.len(),
        METRICS.len(),
        "{:#?}",
        checks[0]
    );
}

#[test]
fn grid_claims_are_validated_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    for (claim, expected) in [
        (
            "{ better: \"model.name=ctin\", than: \"model.name=ctn\", metric: ate }",
            "model.name=ctn",
        ),
        (
            "{ better: \"model.nme=ctin\", than: \"model.name=r_tcn\", metric: ate }",
            "not a key of the run config",
        ),
        (
            "{ better: \"model=ctin\", than: \"model.name=r_tcn\", metric: ate }",
            "is a section",
        ),
        (
            "{ better: \"ctin\", than: \"model.name=r_tcn\", metric: ate }",
            "key=value",
        ),
        (
            "{ better: \"model.name=ctin\", than: \"model.name=r_tcn\", metric: rmse }",
            "rmse",
        ),
        (
            "{ better: \"model.name=ctin\", than: [], metric: ate }",
            "at least one selector",
        ),
        (
            "{ better: \"model.name=ctin\", than: \"model.name=r_tcn\", metric: ate, group: both }",
            "both",
        ),
        (
            "{ better: \"model.name=ctin\", than: \"model.name=r_tcn\", metric: ate, by: me }",
            "by",
        ),
    ] {
        let text = format!("name: bad\naxes:\n  model.name: [ctin, r_tcn]\nclaims:\n  - {claim}\n");
        let grid = write(dir.path(), "bad.yaml", &text);
        let out = ctin_exp(dir.path(), &["plan", grid.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{claim}: {}", stderr(&out));
        let message = stderr(&out);
        assert!(message.contains("bad.yaml:5:"), "{claim}: {message}");
        assert!(message.contains(expected), "{claim}: {message}");
    }
    // A valid claim is accepted, and a value YAML reads as a number matches as one.
    let grid = write(
        dir.path(),
        "good.yaml",
        "name: good\naxes:\n  train.lr: [5e-4, 1e-3]\nclaims:\n  - { better: \"train.lr=0.0005\", than: \"train.lr=1e-3\", metric: ate }\n",
    );
    let out = ctin_exp(dir.path(), &["plan", grid.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
}

/// Commits `records` and `plan` as a results directory at `root`.
fn commit(root: &Path, plan: &Plan, records: &[RunRecord]) {
    let store = ResultsDir::new(root);
    store.write_plan(plan).unwrap();
    for record in records {
        store.prepare_run_dir(&record.run_id).unwrap();
        assert!(store.commit_result(record).unwrap());
    }
}

#[test]
fn compare_exits_6_when_a_reproduced_claim_stops_holding() {
    let dir = tempfile::tempdir().unwrap();
    let plan = planned(PAIR_GRID);
    // Last night CTIN was 3 % better on every sequence; tonight it is as good, give or take:
    // no error moved by 5 %, but the conclusion no longer holds.
    commit(
        &dir.path().join("base"),
        &plan,
        &pair_records(&plan, |_, b| 0.97 * b),
    );
    commit(
        &dir.path().join("new"),
        &plan,
        &pair_records(&plan, |j, b| b * if j % 2 == 0 { 1.004 } else { 0.996 }),
    );
    let same = ctin_exp(dir.path(), &["compare", "base", "base", "--out", "same"]);
    assert_eq!(same.status.code(), Some(0), "{}", stdout(&same));

    let out = ctin_exp(dir.path(), &["compare", "base", "new", "--out", "cmp"]);
    assert_eq!(out.status.code(), Some(6), "{}", stdout(&out));
    let text = stdout(&out);
    assert!(
        !text.contains("Regressed runs\n\n-"),
        "no run regressed: {text}"
    );
    let claims_part = text.split("## Claims").nth(1).unwrap();
    let first_row = claims_part
        .lines()
        .find(|l| l.starts_with("| CTIN better than"))
        .unwrap();
    assert!(
        first_row.contains("**reproduced → inconclusive**"),
        "the changed claim is listed first: {claims_part}"
    );
    assert!(first_row.trim_end().ends_with("**yes** |"), "{first_row}");

    // The other way round the conclusion appears: a change, not a regression.
    let out = ctin_exp(dir.path(), &["compare", "new", "base", "--out", "back"]);
    assert_eq!(out.status.code(), Some(0), "{}", stdout(&out));
    assert!(stdout(&out).contains("**inconclusive → reproduced**"));
}

#[test]
fn the_report_has_a_claims_section_and_the_null_models_beside_learned_runs() {
    let dir = tempfile::tempdir().unwrap();
    let grid = TINY_GRID.replace(
        "  model.name: [r_resnet, r_tcn]",
        "  model.name: [r_resnet, r_tcn, still]",
    ) + "claims:\n  - { better: \"model.name=r_tcn\", than: \"model.name=still\", metric: velocity_mse }\n";
    let path = write(dir.path(), "tiny.yaml", &grid);
    let run = ctin_exp(dir.path(), &["run", path.to_str().unwrap()]);
    assert!(run.status.success(), "{}", stderr(&run));

    let store = ResultsDir::new(dir.path().join("results/tiny"));
    let plan = store.read_plan().unwrap();
    let mut explicit = None;
    let mut beside = Vec::new();
    for run in &plan.runs {
        let record = store.read_result(&run.id).unwrap().unwrap();
        match run.spec.model.name {
            ModelKind::Still => {
                assert!(
                    record.null_models.is_empty(),
                    "a null model has none beside it"
                );
                explicit = Some(record);
            }
            _ => {
                assert_eq!(record.null_models.len(), 2, "{}", run.label);
                beside.push(record);
            }
        }
    }
    // The explicit `still` run and the one beside each learned run score the same.
    let explicit = explicit.unwrap();
    let metrics_of = |s: &[SequenceResult]| -> BTreeMap<String, f64> {
        s.iter()
            .map(|s| (s.sequence.clone(), s.metrics.ate))
            .collect()
    };
    for record in &beside {
        let still = record
            .null_models
            .iter()
            .find(|n| n.model == ModelKind::Still)
            .unwrap();
        assert_eq!(
            metrics_of(&still.sequences),
            metrics_of(&explicit.sequences)
        );
        assert!(still.sequences.iter().all(|s| s.metrics.ate > 0.0));
    }

    let html = std::fs::read_to_string(dir.path().join("reports/tiny/index.html")).unwrap();
    let claims_at = html.find("<h2 id=\"claims\">").expect("a Claims section");
    assert!(
        claims_at < html.find("<h2 id=\"table-2\">").unwrap(),
        "at the top"
    );
    assert!(
        html.contains("R-TCN better than Still on vel. MSE"),
        "the grid's claim"
    );
    assert!(
        html.contains("R-ResNet better than Still on ATE (m)"),
        "the paper's floor claim"
    );
    assert!(
        html.contains("Mean velocity"),
        "the null models are in the tables"
    );
    let first_run = &plan.runs[0].id;
    assert!(
        html.contains(&format!("href=\"#run-{first_run}\""))
            || html.contains(&format!("id=\"run-{first_run}\""))
    );
    let markdown = std::fs::read_to_string(dir.path().join("reports/tiny/summary.md")).unwrap();
    assert!(markdown.contains("## Claims") && markdown.contains("R-TCN better than Still"));
    let context: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("reports/tiny/context.json")).unwrap(),
    )
    .unwrap();
    let rows = context["claims"].as_array().unwrap();
    assert!(!rows.is_empty());
    assert!(rows.iter().all(|r| {
        ["reproduced", "inconclusive", "refuted"].contains(&r["verdict"].as_str().unwrap())
    }));
}

#[test]
fn a_claim_pairs_like_with_like_on_the_settings_it_does_not_vary() {
    let plan = planned(
        "name: losses\naxes:\n  model.name: [ctin, r_tcn]\n  loss: [mse, ivl]\nseeds: [1]\nclaims:\n  - { better: \"model.name=ctin loss=ivl\", than: \"loss=mse\", metric: ate }\n",
    );
    let records: Vec<RunRecord> = plan
        .runs
        .iter()
        .map(|r| record(r, |j| 1.0 + j as f64))
        .collect();
    let results = judged(&plan, &records);
    let pairs: Vec<(&str, &str)> = results
        .iter()
        .filter(|c| c.origin == claims::Origin::Grid)
        .map(|c| (c.better.as_str(), c.than.as_str()))
        .collect();
    assert_eq!(
        pairs,
        [("CTIN loss=ivl", "CTIN loss=mse")],
        "CTIN with IVL meets CTIN with MSE, not R-TCN with MSE"
    );
}

#[test]
fn a_grid_claim_that_applies_nowhere_is_listed_not_dropped() {
    let plan = planned(&PAIR_GRID.replace(
        "claims:\n",
        "claims:\n  - { better: \"model.name=ctin\", than: \"model.name=sins\", metric: ate }\n",
    ));
    let records = pair_records(&plan, |_, b| 0.7 * b);
    let table = results_table(&records, &plan.axis_keys).unwrap();
    let errors = stats::errors_by_method(&table).unwrap();
    let judged = claims::judge(&claims::all_claims(&plan.claims), &records, &errors);
    assert_eq!(judged.unmatched.len(), 1, "{:#?}", judged.unmatched);
    assert!(
        judged.unmatched[0].starts_with("CTIN better than SINS on ATE (m)"),
        "{:#?}",
        judged.unmatched
    );
    assert!(judged.results.iter().all(|c| !c.words.contains("SINS")));
}

#[test]
fn a_selector_matches_numbers_by_value_whether_written_as_integers_or_floats() {
    use ctin_exp::spec::Selector;
    let config = serde_json::json!({
        "train": { "weight_decay": 0.0, "lr": 0.0005, "epochs": 30 },
        "model": { "name": "ctin" },
    });
    for written in [
        "train.weight_decay=0",
        "train.weight_decay=0.0",
        "train.lr=5e-4",
        "train.epochs=30",
        "train.epochs=30.0",
        "model.name=ctin train.weight_decay=0",
    ] {
        let selector = Selector::parse(written).unwrap();
        assert!(selector.matches(&config), "{written}");
    }
    for written in [
        "train.weight_decay=1",
        "train.epochs=31",
        "model.name=0",
        "train.lr=true",
    ] {
        let selector = Selector::parse(written).unwrap();
        assert!(!selector.matches(&config), "{written}");
    }
}

#[test]
fn a_negated_condition_holds_where_the_value_differs_and_a_key_left_out_is_null() {
    use ctin_exp::spec::Selector;
    // A warm-started run's config names its parent; a run from scratch leaves the key out.
    let warm = serde_json::json!({ "train": { "lr": 0.001, "init_from": "1a2b3c4d5e6f7a8b" } });
    let scratch = serde_json::json!({ "train": { "lr": 0.001 } });
    let started = Selector::parse("train.init_from!=null").unwrap();
    let fresh = Selector::parse("train.init_from=null train.lr=1e-3").unwrap();
    assert!(started.matches(&warm) && !started.matches(&scratch));
    assert!(fresh.matches(&scratch) && !fresh.matches(&warm));
    assert!(Selector::parse("train.lr!=5e-4").unwrap().matches(&warm));
    assert!(!Selector::parse("train.lr!=0.001").unwrap().matches(&warm));
    assert_eq!(
        started.to_string(),
        "train.init_from!=null",
        "written back as read"
    );
    assert!(Selector::parse("train.lr!=").is_err());
}

#[test]
fn a_null_model_has_none_of_its_learned_runs_preprocessing_for_a_selector() {
    // `still` is run beside every learned run but reads no window: a selector on the window
    // picks the networks, never the null models (as their method keys and table columns say).
    let plan = planned(&PAIR_GRID.replace(
        "claims:\n",
        "claims:\n  - { better: \"model.name=ctin\", than: \"preprocess.window=200\", metric: ate }\n",
    ));
    assert!(plan.runs.iter().all(|r| r.spec.preprocess.window == 200));
    let records: Vec<RunRecord> = pair_records(&plan, |_, b| 0.5 * b)
        .into_iter()
        .map(|r| with_still(r, |j| 3.0 + j as f64))
        .collect();
    let results = judged(&plan, &records);
    let against: Vec<&str> = results
        .iter()
        .filter(|c| c.origin == claims::Origin::Grid && c.words.contains("ATE"))
        .map(|c| c.than.as_str())
        .collect();
    assert_eq!(against, ["R-ResNet"], "{results:#?}");
}

#[test]
fn a_sequence_without_a_finite_value_on_either_side_is_left_out_of_the_pairing() {
    // Sequence 3's D-RTE is undefined on one seed of the other side (a path shorter than the
    // window): the bootstrap and the signed-rank test both judge the other eleven.
    let reference = errors(&[1, 2], 12, |_, j| 1.0 + j as f64);
    let mut other = errors(&[1, 2], 12, |_, j| 0.9 + j as f64);
    other.get_mut(&2).unwrap().get_mut("s03").unwrap()[2] = f64::NAN;
    let d_rte = Paired::of(&reference, &other, 2);
    assert_eq!(d_rte.sequences.len(), 11);
    assert!(!d_rte.sequences.contains(&"s03".to_string()));
    assert!(
        d_rte
            .seed_means()
            .iter()
            .all(|(a, b)| a.is_finite() && b.is_finite())
    );
    let d = stats::difference(&reference, &other, 2, "finite").unwrap();
    assert!(d.low.is_finite() && d.high.is_finite(), "{d:?}");
    // The other metrics keep every sequence.
    assert_eq!(Paired::of(&reference, &other, 0).sequences.len(), 12);
}

#[test]
fn an_effect_carried_by_a_few_sequences_against_the_ranks_is_named_so() {
    // CTIN is 1.0 better on 4 of 40 sequences and 0.01 worse on the other 36: its mean is
    // better (the interval excludes zero), the signed ranks lean against it, significantly.
    let plan = planned(PAIR_GRID);
    let base = |j: usize| 2.0 + 0.1 * j as f64;
    let records: Vec<RunRecord> = plan
        .runs
        .iter()
        .map(|run| {
            let noise = 0.0001 * run.seed as f64;
            let values: Vec<f64> = (0..40)
                .map(|j| match (run.spec.model.name, j % 10) {
                    (ModelKind::Ctin, 0) => base(j) - 1.0 + noise,
                    (ModelKind::Ctin, _) => base(j) + 0.01 + noise,
                    _ => base(j) + noise,
                })
                .collect();
            RunRecord {
                sequences: sequences(&values),
                ..RunRecord::for_run(run, "test", RunStatus::Completed)
            }
        })
        .collect();
    let results = judged(&plan, &records);
    let claim = find(&results, "CTIN better than R-ResNet on vel. MSE");
    assert!(claim.low_pct > 0.0, "{claim:#?}");
    assert_eq!(claim.verdict, claims::Verdict::Inconclusive, "{claim:#?}");
    assert!(claim.hint.contains("leans the other way"), "{}", claim.hint);
}
