//! The command line end to end, with the mock executor (milliseconds) and one real training.

use crate::common::{TINY_GRID, ctin_exp, stderr, stdout, write};

const MOCK_GRID: &str = "\
name: mockgrid
description: '<script>alert(1)</script> must be escaped'
axes:
  model.name: [r_resnet, r_tcn]
seeds: [1, 2]
";

#[test]
fn mock_sweep_runs_reports_and_skips_on_rerun() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "g.yaml", MOCK_GRID);
    let grid = grid.to_str().unwrap();
    let first = ctin_exp(dir.path(), &["run", grid, "--executor", "mock"]);
    assert!(first.status.success(), "{}", stderr(&first));
    assert!(
        stderr(&first).contains("4 runs planned: 0 already done, 4 to run"),
        "{}",
        stderr(&first)
    );
    let index = dir.path().join("reports/mockgrid/index.html");
    assert!(
        stdout(&first).contains("reports/mockgrid/index.html"),
        "{}",
        stdout(&first)
    );
    let html = std::fs::read_to_string(&index).unwrap();
    assert!(
        html.contains("<img src=\"synthetic_seen_cdf.svg\""),
        "the report embeds the CDF plot"
    );
    assert!(html.contains("model.name=r_tcn"));
    assert!(
        html.contains("mock executor"),
        "mock results are labelled as such"
    );
    assert!(
        !html.contains("<script>alert(1)</script>"),
        "user strings are escaped"
    );
    assert!(html.contains("&lt;script&gt;"));
    let svg = std::fs::read_to_string(dir.path().join("reports/mockgrid/synthetic_seen_cdf.svg"))
        .unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("<text"),
        "the plot has text"
    );
    assert!(dir.path().join("reports/mockgrid/results.csv").is_file());
    let results = std::fs::read_dir(dir.path().join("results/mockgrid/runs"))
        .unwrap()
        .count();
    assert_eq!(results, 4);

    let second = ctin_exp(dir.path(), &["run", grid, "--executor", "mock"]);
    assert!(second.status.success(), "{}", stderr(&second));
    let text = stderr(&second);
    assert!(text.contains("4 already done, 0 to run"), "{text}");
    assert_eq!(
        text.matches("already done (completed)").count(),
        4,
        "{text}"
    );
    let html_again = std::fs::read_to_string(&index).unwrap();
    assert_eq!(html, html_again, "the report is deterministic");
}

#[test]
fn plan_lists_runs_and_what_is_done() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "g.yaml", MOCK_GRID);
    let grid = grid.to_str().unwrap();
    let plan = ctin_exp(dir.path(), &["plan", grid, "--no-estimate"]);
    assert!(plan.status.success(), "{}", stderr(&plan));
    let text = stdout(&plan);
    assert_eq!(text.matches("to run").count(), 4, "{text}");
    assert!(text.contains("0 of 4 runs already have a result"), "{text}");
    assert!(!dir.path().join("results").exists(), "plan writes nothing");
    assert!(
        ctin_exp(dir.path(), &["run", grid, "--executor", "mock"])
            .status
            .success()
    );
    let text = stdout(&ctin_exp(dir.path(), &["plan", grid, "--no-estimate"]));
    assert!(text.contains("4 of 4 runs already have a result"), "{text}");
    let status = ctin_exp(dir.path(), &["status", "results/mockgrid"]);
    assert!(status.status.success());
    assert!(
        stdout(&status).contains("4 completed"),
        "{}",
        stdout(&status)
    );
}

/// `plan` estimates the wall time from throughput it measures once per network set-up and keeps
/// in the cache folder; runs with a result cost nothing.
#[test]
fn plan_estimates_wall_time_from_measured_throughput() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "g.yaml", TINY_GRID);
    let grid = grid.to_str().unwrap();
    let cache = dir.path().join("cache");
    let cache = cache.to_str().unwrap();
    let first = ctin_exp(dir.path(), &["plan", grid, "--cache-dir", cache]);
    assert!(first.status.success(), "{}", stderr(&first));
    let text = stdout(&first);
    assert!(
        text.contains("estimate: 2 network run(s) to train, 2 at a time")
            || text.contains("estimate: 2 network run(s) to train, 1 at a time"),
        "{text}"
    );
    assert_eq!(
        text.matches("(measured now)").count(),
        2,
        "R-ResNet and R-TCN: {text}"
    );
    assert!(text.contains("windows/s training"), "{text}");
    // Each run's line carries its estimate.
    assert_eq!(text.matches("  ~").count(), 2, "{text}");
    assert!(dir.path().join("cache/throughput.json").is_file());
    let second = stdout(&ctin_exp(dir.path(), &["plan", grid, "--cache-dir", cache]));
    assert_eq!(second.matches("(measured earlier)").count(), 2, "{second}");
    assert!(
        ctin_exp(
            dir.path(),
            &["run", grid, "--executor", "mock", "--cache-dir", cache]
        )
        .status
        .success()
    );
    let done = stdout(&ctin_exp(dir.path(), &["plan", grid, "--cache-dir", cache]));
    assert!(
        done.contains("estimate: 0 network run(s) to train") && done.contains("about 0 s wall"),
        "{done}"
    );
}

#[test]
fn bad_grid_exits_2_names_the_position_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "name: bad\naxes:\n  model.name: [r_resnet, ctn]\n",
            "bad.yaml:3:26: at `axes.\"model.name\"[1]`: unknown variant `ctn`",
        ),
        ("name: bad\naxes:\n  model.name: []\n", "bad.yaml:3:"),
        (
            "name: bad\nbase: { loss: nope }\n",
            "at `base.loss`: unknown variant `nope`",
        ),
        (
            "name: bad\nbase: { dataset: { format: ronin9 } }\n",
            "at `base.dataset.format`",
        ),
        ("name: bad\nbase: [unclosed\n", "bad.yaml:"),
    ];
    for (text, expected) in cases {
        let grid = write(dir.path(), "bad.yaml", text);
        let output = ctin_exp(
            dir.path(),
            &["run", grid.to_str().unwrap(), "--executor", "mock"],
        );
        assert_eq!(output.status.code(), Some(2), "{text}: {}", stderr(&output));
        assert!(
            stderr(&output).contains(expected),
            "{text}: expected `{expected}` in {}",
            stderr(&output)
        );
        assert!(
            !dir.path().join("results").exists(),
            "nothing written for {text}"
        );
        assert!(
            !dir.path().join("reports").exists(),
            "nothing written for {text}"
        );
    }
    let missing = ctin_exp(dir.path(), &["run", "nope.yaml"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        stderr(&missing).contains("nope.yaml"),
        "{}",
        stderr(&missing)
    );
    let not_results = ctin_exp(dir.path(), &["report", "somewhere"]);
    assert_eq!(not_results.status.code(), Some(2));
}

#[test]
fn help_shows_an_example_and_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    let help = ctin_exp(dir.path(), &["--help"]);
    assert!(help.status.success());
    let text = stdout(&help);
    assert!(
        text.contains("ctin-exp run experiments/quick.yaml"),
        "{text}"
    );
    assert!(text.contains("Exit codes"), "{text}");
}

#[test]
fn real_training_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "tiny.yaml", TINY_GRID);
    let output = ctin_exp(dir.path(), &["run", grid.to_str().unwrap(), "--verbose"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stderr(&output);
    assert!(text.contains("epoch 1:"), "{text}");
    assert_eq!(text.matches(": completed in").count(), 2, "{text}");
    let html = std::fs::read_to_string(dir.path().join("reports/tiny/index.html")).unwrap();
    assert!(html.contains("model.name=r_resnet") && html.contains("model.name=r_tcn"));
    assert!(!html.contains("mock executor"));
    // The efficiency table: our size, FLOPs and inference time beside the paper's Table 3.
    let context: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("reports/tiny/context.json")).unwrap(),
    )
    .unwrap();
    let rows = context["efficiency"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let resnet = &rows[0];
    assert_eq!(resnet["method"], "R-ResNet");
    assert_eq!(resnet["dataset"], "synthetic");
    let spec = ctin_exp::spec::ModelSpec::new(
        ctin_exp::spec::ModelKind::RResnet,
        ctin_exp::spec::SizePreset::Tiny,
    );
    let flops = ctin_exp::model::Network::flops(&spec, 200).unwrap();
    assert_eq!(resnet["gflops"], format!("{:.4}", flops as f64 / 1e9));
    assert_eq!(resnet["paper_params_m"], "4.6349");
    let ms: f64 = resnet["inference_ms"].as_str().unwrap().parse().unwrap();
    assert!(ms > 0.0, "{resnet}");
    assert!(html.contains("paper, Table 3"));
    let rerun = ctin_exp(dir.path(), &["run", grid.to_str().unwrap()]);
    assert!(
        stderr(&rerun).contains("2 already done, 0 to run"),
        "{}",
        stderr(&rerun)
    );
}

#[test]
fn baselines_run_from_a_grid_and_their_trajectories_reach_the_report_beside_a_network() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(
        dir.path(),
        "b.yaml",
        &TINY_GRID.replace("name: tiny", "name: b").replace(
            "model.name: [r_resnet, r_tcn]",
            "model.name: [sins, pdr, ridi, r_tcn]",
        ),
    );
    let output = ctin_exp(dir.path(), &["run", grid.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(stderr(&output).matches(": completed in").count(), 4);
    let report = dir.path().join("reports/b");
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    for variant in ["sins", "pdr", "ridi", "r_tcn"] {
        assert!(
            html.contains(&format!("model.name={variant}")),
            "{variant} missing"
        );
    }
    for file in [
        "synthetic_trajectory_seen_1.svg",
        "synthetic_trajectory_unseen_1.svg",
    ] {
        assert!(html.contains(file), "{file} not in the report");
        let svg = std::fs::read_to_string(report.join(file)).unwrap();
        assert!(
            svg.contains("ground truth") && svg.contains("SINS (AT ") && svg.contains("R-TCN (AT "),
            "{file} lacks a series"
        );
    }
}

#[test]
fn synthetic_dataset_on_disk_inspects_and_trains_as_ronin() {
    let dir = tempfile::tempdir().unwrap();
    let source = "name: synth\nbase:\n  dataset: { subjects: 3, seen_subjects: 2, sequences_per_subject: 4, duration_s: 30.0 }\n";
    let grid = write(dir.path(), "synth.yaml", source);
    let synth = ctin_exp(
        dir.path(),
        &["data", "synth", "walks", "--grid", grid.to_str().unwrap()],
    );
    assert!(synth.status.success(), "{}", stderr(&synth));
    assert_eq!(
        std::fs::read_dir(dir.path().join("walks")).unwrap().count(),
        12
    );
    let again = ctin_exp(dir.path(), &["data", "synth", "walks"]);
    assert_eq!(
        again.status.code(),
        Some(2),
        "an existing folder is never overwritten"
    );

    let inspect = ctin_exp(dir.path(), &["data", "inspect", "walks"]);
    assert!(inspect.status.success(), "{}", stderr(&inspect));
    let text = stdout(&inspect);
    assert!(
        text.contains("format ronin, 12 recording(s)") && text.contains("subjects: s00, s01, s02"),
        "{text}"
    );
    assert!(text.contains("all checks passed"), "{text}");

    let train = "\
name: ondisk
base:
  dataset: { format: ronin, root: walks, unseen_subjects: [s02] }
  preprocess: { train_step: 20, eval_step: 50 }
  model: { preset: tiny }
  train: { epochs: 2, batch_size: 32 }
";
    let grid = write(dir.path(), "ondisk.yaml", train);
    let run = ctin_exp(dir.path(), &["run", grid.to_str().unwrap()]);
    assert!(run.status.success(), "{}", stderr(&run));
    let html = std::fs::read_to_string(dir.path().join("reports/ondisk/index.html")).unwrap();
    assert!(
        html.contains("ronin at walks; unseen subjects: s02"),
        "the conventions name the dataset"
    );
    assert!(html.contains("unseen test subjects"));

    // A changed file changes the dataset fingerprint, hence the RunId: nothing stale is reused.
    let before = stdout(&ctin_exp(
        dir.path(),
        &["plan", grid.to_str().unwrap(), "--no-estimate"],
    ));
    std::fs::write(dir.path().join("walks/s00_w0/info.json"), "{\"imu_init_gyro_bias\": [0,0,0], \"imu_acce_bias\": [0,0,0], \"imu_acce_scale\": [1,1,1]}").unwrap();
    let after = stdout(&ctin_exp(
        dir.path(),
        &["plan", grid.to_str().unwrap(), "--no-estimate"],
    ));
    assert!(
        before.contains("done (completed)") && after.contains("to run"),
        "{before}\n{after}"
    );

    std::fs::write(dir.path().join("walks/s01_w1/data.hdf5"), b"garbage").unwrap();
    let broken = ctin_exp(dir.path(), &["data", "inspect", "walks"]);
    assert_eq!(broken.status.code(), Some(2));
    assert!(
        stdout(&broken).contains("s01_w1                       FAILED"),
        "{}",
        stdout(&broken)
    );
    assert!(
        stderr(&broken).contains("1 of 12 recording(s) failed"),
        "{}",
        stderr(&broken)
    );

    let missing = write(
        dir.path(),
        "missing.yaml",
        "name: m\nbase:\n  dataset: { format: asl, root: nowhere }\n",
    );
    // `plan` lists the run and says what is missing, where it was set; `run` refuses.
    let plan = ctin_exp(dir.path(), &["plan", missing.to_str().unwrap()]);
    assert_eq!(plan.status.code(), Some(0), "{}", stderr(&plan));
    let run = ctin_exp(dir.path(), &["run", missing.to_str().unwrap()]);
    assert_eq!(run.status.code(), Some(2));
    for text in [stdout(&plan), stderr(&run)] {
        assert!(
            text.contains("missing.yaml:3:")
                && text.contains("at `base.dataset.root`")
                && text.contains("nowhere"),
            "{text}"
        );
    }
    assert!(!dir.path().join("results/m").exists(), "nothing written");
}
