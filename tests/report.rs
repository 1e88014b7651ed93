//! Reports: the paper's arithmetic against its own printed numbers, the tables and figures a
//! sweep produces, the exports, `compare`, template overrides and partial sweeps.

use crate::common::{ctin_exp, stderr, stdout, write};
use ctin_exp::analysis::improvement::{improvement_pct, improvements, mean_improvements};
use ctin_exp::analysis::{SummaryRow, paper};
use std::path::{Path, PathBuf};

/// The paper's Table 2 as summary rows (one seed each), one per dataset × group × model.
fn paper_summary() -> Vec<SummaryRow> {
    let mut rows: Vec<SummaryRow> = Vec::new();
    for r in &paper::TABLE_2 {
        for (k, model) in paper::TABLE_2_MODELS.iter().enumerate() {
            let found = rows
                .iter()
                .position(|s| s.dataset == r.dataset && s.group == r.group && s.model == *model);
            let index = found.unwrap_or_else(|| {
                rows.push(SummaryRow {
                    dataset: r.dataset.into(),
                    group: r.group.into(),
                    method: model.to_string(),
                    model: model.to_string(),
                    metrics: vec![(f64::NAN, f64::NAN); 5],
                    seeds: 1,
                    sequences: 1,
                });
                rows.len() - 1
            });
            rows[index].metrics[r.metric] = (r.values[k], f64::NAN);
        }
    }
    rows
}

#[test]
fn improvement_arithmetic_reproduces_the_papers_ate_rows_and_mean_rows() {
    // Recomputed from the rounded errors of Table 2, every ATE improvement agrees with the
    // printed one within rounding (the paper computed from unrounded errors).
    let computed = improvements(&paper_summary(), &Default::default());
    let mut checked = 0;
    for row in paper::TABLE_2.iter().filter(|r| r.metric == 0) {
        for (k, baseline) in paper::RONIN_VARIANTS.iter().enumerate() {
            let ours = computed
                .iter()
                .find(|i| {
                    i.dataset == row.dataset
                        && i.group == row.group
                        && i.pair.ours_model == "ctin"
                        && i.pair.baseline_model == *baseline
                })
                .expect("a CTIN × RoNIN pair per dataset and group");
            let printed = row.improvement_pct[k];
            assert!(
                (ours.pct[0] - printed).abs() < 0.3,
                "{} {} over {baseline}: {:.2} % computed, {printed} % printed",
                row.dataset,
                row.group,
                ours.pct[0]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 27, "9 dataset × group ATE rows × 3 RoNIN variants");
    // RIDI seen, spelled out: 45.36 / 40.10 / 57.13 %.
    let ridi: Vec<f64> = ["r_lstm", "r_resnet", "r_tcn"]
        .iter()
        .map(|b| {
            computed
                .iter()
                .find(|i| i.dataset == "ridi" && i.group == "seen" && i.pair.baseline_model == *b)
                .unwrap()
                .pct[0]
        })
        .collect();
    for (got, printed) in ridi.iter().zip([45.36, 40.10, 57.13]) {
        assert!((got - printed).abs() < 0.3, "{got} vs {printed}");
    }
    assert!((improvement_pct(2.55, 1.39) - 45.490196).abs() < 1e-5);

    // Mean rows: plain means of the per-dataset percentages, 5 seen datasets and 4 unseen.
    let means = mean_improvements(&computed);
    for (group, headline) in paper::MEAN_ATE_IMPROVEMENT {
        for (k, baseline) in paper::RONIN_VARIANTS.iter().enumerate() {
            let mean = means
                .iter()
                .find(|m| m.group == group && m.pair.ours == "ctin" && m.pair.baseline == *baseline)
                .unwrap();
            assert_eq!(mean.datasets, if group == "seen" { 5 } else { 4 });
            assert!(
                (mean.pct[0] - headline[k]).abs() < 0.3,
                "{group} over {baseline}: {:.2} % vs the paper's {} %",
                mean.pct[0],
                headline[k]
            );
            // From the printed percentages the headline is exact to its rounding.
            let printed: Vec<f64> = paper::TABLE_2
                .iter()
                .filter(|r| r.group == group && r.metric == 0)
                .map(|r| r.improvement_pct[k])
                .collect();
            let exact = printed.iter().sum::<f64>() / printed.len() as f64;
            assert!(
                (exact - headline[k]).abs() < 0.006,
                "{exact} vs {}",
                headline[k]
            );
        }
    }
    // A mean over pooled errors would not be the paper's rule: it differs here.
    let pooled = {
        let (ronin, ctin): (Vec<f64>, Vec<f64>) = paper::TABLE_2
            .iter()
            .filter(|r| r.group == "unseen" && r.metric == 0)
            .map(|r| (r.values[4], r.values[6]))
            .unzip();
        improvement_pct(ronin.iter().sum(), ctin.iter().sum())
    };
    assert!((pooled - 3.97).abs() > 0.3);
}

/// A mock sweep shaped like the paper's experiments on a dataset named like one of its own:
/// CTIN, CTIN-Conv, R-TCN, R-LSTM × MSE, IVL × 3 seeds on `datasets/ronin` (synthetic walks
/// written in the RoNIN layout). Returns the report folder.
pub fn paper_like_report(dir: &Path) -> PathBuf {
    let synth = ctin_exp(
        dir,
        &[
            "data",
            "synth",
            "datasets/ronin",
            "--grid",
            write(dir, "small.yaml", SMALL_DATA).to_str().unwrap(),
        ],
    );
    assert!(synth.status.success(), "{}", stderr(&synth));
    write(
        dir,
        "datasets/ronin.yaml",
        "name: ronin\nformat: ronin\nroot: ronin\nrate_hz: 200\nunseen_subjects: [s02]\n\
         orientation: { train: ground_truth, test: device }\ntrain_step: 10\n",
    );
    mock_sweep(dir, "paperlike.yaml", PAPER_LIKE_GRID, "results/paperlike");
    dir.join("reports/paperlike")
}

/// Writes `text` to `dir/file` and sweeps it with the mock executor into `results`.
fn mock_sweep(dir: &Path, file: &str, text: &str, results: &str) {
    let grid = write(dir, file, text);
    let grid = grid.to_str().unwrap();
    let run = ctin_exp(
        dir,
        &["run", grid, "--executor", "mock", "--results", results],
    );
    assert!(run.status.success(), "{}", stderr(&run));
}

const SMALL_DATA: &str = "\
name: small
base:
  dataset: { subjects: 3, seen_subjects: 2, sequences_per_subject: 2, duration_s: 20.0 }
";

const PAPER_LIKE_GRID: &str = "\
name: paperlike
description: 'mock sweep <b>with</b> \"markup\" & a | pipe'
base:
  dataset: { manifest: ronin, subjects: 6, seen_subjects: 4, sequences_per_subject: 5 }
  # The paper's metric convention, so that its values stand beside ours.
  eval: { convention: ronin }
axes:
  model.name: [ctin, ctin_conv, r_tcn, r_lstm]
  loss: [mse, ivl]
seeds: [1, 2, 3]
";

fn context(report: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(report.join("context.json")).unwrap()).unwrap()
}

#[test]
fn a_paper_like_sweep_reports_every_table_and_figure_beside_the_papers_values() {
    let dir = tempfile::tempdir().unwrap();
    let report = paper_like_report(dir.path());
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    let context = context(&report);

    // Table 1: the data used, and the paper's RoNIN row beside it.
    let datasets = context["datasets"].as_array().unwrap();
    assert_eq!(datasets.len(), 1);
    assert_eq!(datasets[0]["name"], "ronin");
    assert_eq!(datasets[0]["paper"]["sequences"], 276);
    assert!(html.contains("Asus Zenfone AR"));

    // Table 2: one table per test group, 8 methods, paper values for the paper's models.
    let accuracy = &context["accuracy"][0];
    assert_eq!(accuracy["paper"], true);
    let groups = accuracy["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 2, "seen and unseen");
    let seen = groups[0]["rows"].as_array().unwrap();
    assert_eq!(seen.len(), 8);
    let ctin_mse = seen
        .iter()
        .find(|r| r["method"] == "CTIN loss=mse")
        .unwrap();
    assert_eq!(
        ctin_mse["paper"],
        serde_json::json!(["4.62", "2.81", "0.18"])
    );
    assert_eq!(ctin_mse["seeds"], 3);
    let conv = seen
        .iter()
        .find(|r| r["method"] == "CTIN-Conv loss=mse")
        .unwrap();
    assert_eq!(
        conv["paper"],
        serde_json::json!([]),
        "the paper has no CTIN-Conv column"
    );
    // Exactly one bold cell per column, and it holds the column's lowest mean.
    for column in 0..5 {
        let bold: Vec<&serde_json::Value> = seen
            .iter()
            .filter(|r| r["cells"][column]["strong"] == true)
            .collect();
        assert_eq!(bold.len(), 1, "column {column}");
        let mean = |r: &serde_json::Value| -> f64 {
            r["cells"][column]["text"]
                .as_str()
                .unwrap()
                .split(' ')
                .next()
                .unwrap()
                .parse()
                .unwrap()
        };
        assert!(seen.iter().all(|r| mean(r) >= mean(bold[0])));
    }
    // Improvements: like with like (the same loss), 2 CTIN models × 2 RoNIN models × 2
    // losses, with the paper's percentages for CTIN's own pairs.
    let improvements = accuracy["improvements"].as_array().unwrap();
    assert_eq!(improvements.len(), 8);
    let loss = |m: &serde_json::Value| m.as_str().unwrap().split(' ').nth(1).unwrap().to_string();
    assert!(
        improvements
            .iter()
            .all(|i| loss(&i["ours"]) == loss(&i["baseline"]))
    );
    let pair = improvements
        .iter()
        .find(|i| i["ours"] == "CTIN loss=ivl" && i["baseline"] == "R-TCN loss=ivl")
        .unwrap();
    assert_eq!(pair["groups"][0]["paper"][0], "25.23 %");
    let conv_pair = improvements
        .iter()
        .find(|i| i["ours"] == "CTIN-Conv loss=ivl")
        .unwrap();
    assert_eq!(conv_pair["groups"][0]["paper"][0], "–");
    let means = context["mean_improvements"].as_array().unwrap();
    assert_eq!(means.len(), 16, "8 pairs × 2 groups");
    let seen_mean = means
        .iter()
        .find(|m| {
            m["group"] == "seen"
                && m["ours"] == "CTIN loss=ivl"
                && m["baseline"] == "R-TCN loss=ivl"
        })
        .unwrap();
    assert_eq!(seen_mean["paper_pct"][0], "37.46 %");
    assert_eq!(seen_mean["ours_pct"], pair["groups"][0]["ours"]);

    // Paired bootstrap comparisons against the best method per group.
    let comparisons = context["comparisons"].as_array().unwrap();
    assert_eq!(comparisons.len(), 2);
    assert_eq!(comparisons[0]["rows"].as_array().unwrap().len(), 7);
    let cell = comparisons[0]["rows"][0]["cells"][0]["text"]
        .as_str()
        .unwrap();
    assert!(cell.starts_with('+') && cell.contains('['), "{cell}");

    // Table 3 with the paper's parameters for CTIN; its errors and GPU time were measured on
    // the CTIN dataset, so they stand only beside that dataset's rows.
    let efficiency = context["efficiency"].as_array().unwrap();
    assert_eq!(efficiency.len(), 8);
    let ctin = efficiency
        .iter()
        .find(|e| e["method"] == "CTIN loss=mse")
        .unwrap();
    assert_eq!(ctin["paper_params_m"], "0.5571");
    assert_eq!(ctin["paper_errors"], serde_json::json!(["–", "–", "–"]));
    assert_eq!(ctin["paper_inference_ms"], "–");

    // Figures: accuracy (Fig. 2), attention (Fig. 3) and loss (Fig. 4) ablations,
    // trajectories, learning curves; every one on the page and on disk.
    let sections = context["figure_sections"].as_array().unwrap();
    let headings: Vec<&str> = sections
        .iter()
        .map(|s| s["heading"].as_str().unwrap())
        .collect();
    assert_eq!(
        headings,
        [
            "ronin: accuracy (as the paper's Fig. 2)",
            "ronin: attention ablation (as Fig. 3)",
            "ronin: loss ablation (as Fig. 4)",
            "ronin: trajectories (as Figs. 8–12)",
            "ronin: learning curves"
        ]
    );
    for figure in sections
        .iter()
        .flat_map(|s| s["figures"].as_array().unwrap())
    {
        let file = figure["file"].as_str().unwrap();
        assert!(html.contains(&format!("<img src=\"{file}\"")), "{file}");
        let svg = std::fs::read_to_string(report.join(file)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("<text"), "{file}");
    }
    let attention = std::fs::read_to_string(report.join("ronin_attention_seen_cdf.svg")).unwrap();
    assert!(attention.contains("CTIN-Atts loss=mse") && attention.contains("CTIN-Conv loss=ivl"));
    assert!(
        !attention.contains("R-TCN"),
        "only the attention ablation's models"
    );
    let trajectory = std::fs::read_to_string(report.join("ronin_trajectory_seen_1.svg")).unwrap();
    assert!(trajectory.contains("mock_seen_0 (seen test subject): 50 m in 60 s"));
    assert!(
        trajectory.contains("(AT ") && trajectory.contains(" PD "),
        "annotated"
    );
    let curves = std::fs::read_to_string(report.join("ronin_learning_curves.svg")).unwrap();
    assert!(curves.contains("validation loss") && curves.contains("CTIN loss=ivl"));

    // The conventions box names the fingerprint and code version; strings are escaped.
    for key in [
        "data fingerprint",
        "RTE window in frames",
        "code version",
        "frame rotation",
    ] {
        assert!(html.contains(&format!("<dt>{key}</dt>")), "{key}");
    }
    assert!(!html.contains("<b>with</b>") && html.contains("&lt;b&gt;with&lt;&#x2F;b&gt;"));

    // Exports: CSV and Parquet of the same table, and the Markdown summary.
    let csv = std::fs::read_to_string(report.join("results.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    let parquet = std::fs::File::open(report.join("results.parquet")).unwrap();
    use polars::prelude::SerReader;
    let frame = polars::prelude::ParquetReader::new(parquet)
        .finish()
        .unwrap();
    assert_eq!(frame.height(), rows);
    assert_eq!(
        rows,
        24 * (2 + 5),
        "24 runs × (2 seen + 5 unseen) sequences (the mock's one unseen subject of a file dataset)"
    );
    let markdown = std::fs::read_to_string(report.join("summary.md")).unwrap();
    assert!(markdown.contains("## Table 2: trajectory errors"));
    assert!(markdown.contains("| CTIN loss=ivl over R-TCN loss=ivl |"));
    assert!(
        markdown.contains("a \\| pipe"),
        "Markdown cells escape pipes"
    );
}

#[test]
fn reports_are_byte_identical_file_by_file_and_list_missing_runs() {
    let dir = tempfile::tempdir().unwrap();
    let report = paper_like_report(dir.path());
    let first = crate::sweep::report_files(&report);
    let again = ctin_exp(
        dir.path(),
        &["report", "results/paperlike", "--out", "again"],
    );
    assert!(again.status.success(), "{}", stderr(&again));
    crate::sweep::assert_same_report(
        &first,
        &crate::sweep::report_files(&dir.path().join("again")),
    );

    // A run without a result (not finished yet) is named, and the rest is still reported.
    let store = ctin_exp::store::ResultsDir::new(dir.path().join("results/paperlike"));
    let ids = crate::sweep::planned_ids(&store);
    std::fs::remove_file(store.result_path(&ids[0])).unwrap();
    let partial = ctin_exp(
        dir.path(),
        &["report", "results/paperlike", "--out", "partial"],
    );
    assert!(partial.status.success(), "{}", stderr(&partial));
    let html = std::fs::read_to_string(dir.path().join("partial/index.html")).unwrap();
    assert!(html.contains("1 run(s) have no result yet"), "{html}");
    assert!(html.contains(&format!("({})</li>", ids[0])));
    assert!(html.contains("24 runs planned, 23 committed"));
}

#[test]
fn templates_in_the_templates_folder_override_the_built_in_ones() {
    let dir = tempfile::tempdir().unwrap();
    let report = paper_like_report(dir.path());
    std::fs::create_dir_all(dir.path().join("templates")).unwrap();
    write(
        dir.path(),
        "templates/summary.md",
        "custom: {{ planned }} runs, {{ accuracy | length }} dataset(s)\n",
    );
    let again = ctin_exp(dir.path(), &["report", "results/paperlike"]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(
        std::fs::read_to_string(report.join("summary.md")).unwrap(),
        "custom: 24 runs, 1 dataset(s)\n"
    );
    // A broken override is an error naming the template, and nothing is half-written.
    write(dir.path(), "templates/index.html", "{% for x in %}");
    let broken = ctin_exp(
        dir.path(),
        &["report", "results/paperlike", "--out", "broken"],
    );
    assert_eq!(broken.status.code(), Some(1), "{}", stderr(&broken));
    assert!(
        stderr(&broken).contains("index.html"),
        "{}",
        stderr(&broken)
    );
    assert!(!dir.path().join("broken").exists());
}

#[test]
fn compare_reports_deltas_and_exits_6_on_a_regression() {
    let dir = tempfile::tempdir().unwrap();
    mock_sweep(
        dir.path(),
        "base.yaml",
        "name: nightly\naxes:\n  model.name: [r_tcn, ctin]\nseeds: [1, 2, 3]\n",
        "base",
    );

    // The same results against themselves: nothing changed, exit 0.
    let same = ctin_exp(dir.path(), &["compare", "base", "base", "--out", "same"]);
    assert_eq!(same.status.code(), Some(0), "{}", stderr(&same));
    assert!(
        stdout(&same).contains("No regression beyond 5 %"),
        "{}",
        stdout(&same)
    );
    assert!(stdout(&same).contains("6 run(s) matched"));

    // Tonight: another learning rate (new RunIds, the same run labels, other fabricated
    // numbers) and one seed fewer, so a run evaluated last night has no result.
    mock_sweep(
        dir.path(),
        "new.yaml",
        "name: nightly\nbase:\n  train: { lr: 0.001 }\naxes:\n  model.name: [r_tcn, ctin]\nseeds: [1, 2]\n",
        "new",
    );
    let changed = ctin_exp(dir.path(), &["compare", "base", "new", "--out", "cmp"]);
    assert_eq!(changed.status.code(), Some(6), "{}", stderr(&changed));
    assert!(
        stderr(&changed).contains("regression(s) beyond 5 %"),
        "{}",
        stderr(&changed)
    );
    let text = stdout(&changed);
    assert!(
        text.contains("model.name=ctin seed=3: evaluated in base, no result in new"),
        "{text}"
    );
    let html = std::fs::read_to_string(dir.path().join("cmp/index.html")).unwrap();
    assert!(html.contains("class=\"regression\""));
    assert!(html.contains("2 run(s) only in base, 0 only in new"));
    let markdown = std::fs::read_to_string(dir.path().join("cmp/summary.md")).unwrap();
    assert_eq!(
        markdown.trim_end(),
        text.split("\n\n4 run(s) matched")
            .next()
            .unwrap()
            .trim_end()
    );

    // A threshold no fabricated change reaches leaves only the missing runs.
    let loose = ctin_exp(
        dir.path(),
        &[
            "compare",
            "base",
            "new",
            "--out",
            "loose",
            "--threshold",
            "1000",
        ],
    );
    assert_eq!(loose.status.code(), Some(6));
    let text = stdout(&loose);
    assert_eq!(text.matches("no result in new").count(), 2, "{text}");
    assert!(!text.contains("ATE (m) +"), "{text}");

    // Bad input: exit 2, naming the directory.
    let bad = ctin_exp(dir.path(), &["compare", "base", "nowhere"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("nowhere"), "{}", stderr(&bad));
    let bad = ctin_exp(
        dir.path(),
        &["compare", "base", "base", "--threshold", "-1"],
    );
    assert_eq!(bad.status.code(), Some(2));
}

/// The report of the committed TUM-VI fixture results (`tests/fixtures/tumvi-claims`), file by
/// file, with the report's own code version and fingerprint masked (they change with every
/// commit; the results' own stay).
fn fixture_report_files() -> std::collections::BTreeMap<String, Vec<u8>> {
    let out = crate::common::render_fixture_report();
    crate::sweep::report_files(out.path())
        .into_iter()
        .map(|(name, bytes)| {
            let masked = match String::from_utf8(bytes) {
                Ok(text) => text
                    .replace(ctin_exp::CODE_VERSION, "<report code version>")
                    .replace(
                        &ctin_exp::CODE_FINGERPRINT[..8],
                        "<report code fingerprint>",
                    )
                    .into_bytes(),
                Err(binary) => binary.into_bytes(),
            };
            (name, masked)
        })
        .collect()
}

#[test]
fn the_fixture_sweeps_report_is_byte_identical_to_its_golden_copy() {
    // The golden copy was rendered before the renovation of issue 24 moved the code between
    // modules: a refactoring that changes a byte of a table, a figure or an export fails here.
    // CTIN_EXP_BLESS=1 rewrites the copy, for a change that means to alter the report.
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tumvi-claims-report");
    let rendered = fixture_report_files();
    if std::env::var("CTIN_EXP_BLESS").as_deref() == Ok("1") {
        let _ = std::fs::remove_dir_all(&golden);
        std::fs::create_dir_all(&golden).unwrap();
        for (name, bytes) in &rendered {
            std::fs::write(golden.join(name), bytes).unwrap();
        }
        return;
    }
    let expected = crate::sweep::report_files(&golden);
    let names = |files: &std::collections::BTreeMap<String, Vec<u8>>| -> Vec<String> {
        files.keys().cloned().collect()
    };
    assert_eq!(names(&rendered), names(&expected), "the report's files");
    for (name, bytes) in &rendered {
        assert!(
            bytes == &expected[name],
            "{name} differs from tests/fixtures/tumvi-claims-report/{name}; \
             CTIN_EXP_BLESS=1 cargo test report:: rewrites the golden copy"
        );
    }
}

/// Copies a folder tree (results folders in these tests hold plain files only).
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn reports_rendered_at_once_into_one_folder_are_each_whole() {
    use ctin_exp::report::{ReportOptions, render_report};
    use ctin_exp::store::ResultsDir;
    let dir = tempfile::tempdir().unwrap();
    let grid = format!("{SMALL_DATA}axes:\n  model.name: [r_tcn, r_lstm]\nseeds: [1, 2, 3]\n");
    mock_sweep(dir.path(), "small.yaml", &grid, "results/later");
    // The earlier state of the same sweep: one result not committed yet.
    let later = ResultsDir::new(dir.path().join("results/later"));
    let earlier_root = dir.path().join("results/earlier");
    copy_tree(later.root(), &earlier_root);
    let earlier = ResultsDir::new(&earlier_root);
    let plan = earlier.read_plan().unwrap();
    std::fs::remove_file(earlier.result_path(&plan.runs[0].id)).unwrap();
    let options = ReportOptions {
        templates_dir: None,
        without_timings: true,
        pause_between_files: None,
    };
    let reference = |store: &ResultsDir, name: &str| {
        let out = dir.path().join(name);
        render_report(store, &out, &options).unwrap();
        crate::sweep::report_files(&out)
    };
    let (of_earlier, of_later) = (
        reference(&earlier, "ref-earlier"),
        reference(&later, "ref-later"),
    );
    assert_ne!(of_earlier["index.html"], of_later["index.html"]);
    // Two renders of the two states into one folder at once, again and again, the second
    // started a little later and writing faster, so that unguarded it would overtake the first
    // halfway: the folder must hold one whole report, never the page of one with the other's
    // files.
    let shared = dir.path().join("shared");
    let paced = |ms: u64| ReportOptions {
        pause_between_files: Some(std::time::Duration::from_millis(ms)),
        ..options.clone()
    };
    let (slow, fast) = (paced(40), paced(2));
    for round in 0..4 {
        std::thread::scope(|scope| {
            let shared = &shared;
            let (slow, fast, earlier, later) = (&slow, &fast, &earlier, &later);
            scope.spawn(move || render_report(earlier, shared, slow).unwrap());
            scope.spawn(move || {
                std::thread::sleep(std::time::Duration::from_millis(150));
                render_report(later, shared, fast).unwrap()
            });
        });
        let now = crate::sweep::report_files(&shared);
        let whole = |reference: &std::collections::BTreeMap<String, Vec<u8>>| {
            reference
                .iter()
                .all(|(name, bytes)| now.get(name) == Some(bytes))
        };
        assert!(
            whole(&of_earlier) || whole(&of_later),
            "round {round}: a mixed report"
        );
    }
}

/// Each test sequence of every committed result of `store` given the calibration of Gaussian
/// velocity errors judged against σ × `sigma_scale(record)` (1: calibrated; 0.5: σ halved,
/// over-confident), as a run whose loss trains the covariance head would have committed.
fn plant_calibrations(
    store: &ctin_exp::store::ResultsDir,
    sigma_scale: impl Fn(&ctin_exp::store::RunRecord) -> f64,
) {
    use rand::SeedableRng;
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    for id in crate::sweep::planned_ids(store) {
        let path = store.result_path(&id);
        let mut record = store.read_result(&id).unwrap().unwrap();
        let scale = sigma_scale(&record);
        for sequence in &mut record.sequences {
            let sigma = vec![[0.3, 0.6]; 2000];
            let errors = crate::common::gaussian_errors(&sigma, &mut rng);
            let judged: Vec<[f64; 2]> =
                sigma.iter().map(|s| [s[0] * scale, s[1] * scale]).collect();
            sequence.calibration =
                ctin_exp::eval::Calibration::of(&errors, &vec![[0.0, 0.0]; 2000], &judged);
        }
        std::fs::write(&path, serde_json::to_vec_pretty(&record).unwrap()).unwrap();
    }
}

/// The calibration section of a report: the table's rows (from `context.json`), the figure
/// file's bytes, and the page.
fn calibration_of_report(dir: &Path, out: &str) -> (Vec<serde_json::Value>, String, String) {
    let rendered = ctin_exp(dir, &["report", "results/cal", "--out", out]);
    assert!(rendered.status.success(), "{}", stderr(&rendered));
    let report = dir.join(out);
    // Left out of context.json without any.
    let rows = context(&report)["calibration"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let figure =
        std::fs::read_to_string(report.join("synthetic_calibration.svg")).unwrap_or_default();
    let page = std::fs::read_to_string(report.join("index.html")).unwrap();
    (rows, figure, page)
}

/// A sweep of CTIN with the two losses that train its covariance head: with σ calibrated, the
/// table shows the Gaussian's coverages and a NEES of 2 for both; with σ halved for one loss
/// (planted), its row falls to 38 / 68 / 87 % and a NEES of 8, and its curve in the figure
/// moves. The conventions box names the statistics; a report without σ has no section.
#[test]
fn a_planted_miscalibration_shows_in_the_calibration_table_and_figure() {
    let dir = tempfile::tempdir().unwrap();
    let grid = format!(
        "{SMALL_DATA}  model: {{ name: ctin }}\naxes:\n  loss: [cnl, ivl_cnl]\nseeds: [1, 2]\n"
    )
    .replace("name: small", "name: cal");
    mock_sweep(dir.path(), "cal.yaml", &grid, "results/cal");
    let (rows, _, page) = calibration_of_report(dir.path(), "none");
    assert!(rows.is_empty() && !page.contains("Uncertainty calibration"));

    let store = ctin_exp::store::ResultsDir::new(dir.path().join("results/cal"));
    plant_calibrations(&store, |_| 1.0);
    let (rows, calibrated_figure, page) = calibration_of_report(dir.path(), "calibrated");
    assert!(page.contains("<h2 id=\"calibration\">Uncertainty calibration</h2>"));
    assert!(page.contains("<dt>uncertainty</dt>"), "the conventions box");
    assert!(page.contains("synthetic_calibration.svg"));
    let summary = std::fs::read_to_string(dir.path().join("calibrated/summary.md")).unwrap();
    assert!(summary.contains("## Uncertainty calibration"), "{summary}");
    let within = |row: &serde_json::Value| -> Vec<f64> {
        row["within"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap().parse().unwrap())
            .collect()
    };
    let nees = |row: &serde_json::Value| -> f64 { row["nees"].as_str().unwrap().parse().unwrap() };
    // Two methods × the seen and unseen groups, each pooling both seeds.
    assert_eq!(rows.len(), 4, "{rows:?}");
    for row in &rows {
        assert_eq!(row["runs"], 2);
        for (got, want) in within(row).iter().zip([68.3, 95.4, 99.7, 68.3, 95.4, 99.7]) {
            assert!((got - want).abs() < 1.5, "{row}");
        }
        assert!((nees(row) - 2.0).abs() < 0.15, "{row}");
    }

    plant_calibrations(&store, |record| {
        if record.spec.loss.name() == "ivl_cnl" {
            0.5
        } else {
            1.0
        }
    });
    let (rows, planted_figure, _) = calibration_of_report(dir.path(), "planted");
    for row in &rows {
        let halved = row["method"].as_str().unwrap().contains("ivl_cnl");
        let want = if halved {
            [38.3, 68.3, 86.6, 38.3, 68.3, 86.6]
        } else {
            [68.3, 95.4, 99.7, 68.3, 95.4, 99.7]
        };
        for (got, want) in within(row).iter().zip(want) {
            assert!((got - want).abs() < 1.5, "{row}");
        }
        let want_nees = if halved { 8.0 } else { 2.0 };
        assert!((nees(row) - want_nees).abs() < 0.5, "{row}");
    }
    assert_ne!(
        calibrated_figure, planted_figure,
        "the halved σ's curve moves in the figure"
    );
}
