//! The benchmark suite (`cargo bench --bench suite`): figures measured on this machine, never
//! asserted in tests (it is shared and noisy). Prints each table as it goes, and writes
//! `BENCHMARKS.md` (the tables, the machine, the command) and `reports/bench/data.json`.
//! `cargo bench --bench suite -- --quick`: each network's training and inference ratio to
//! PyTorch at the `cpu` preset, 1 and 2 threads, one run per side, beside the ratios of this
//! machine's last full run (a few minutes; writes nothing).
//! `cargo bench --bench suite -- --nightly`: `experiments/nightly.yaml` end to end, beside
//! PyTorch's estimated time (`nightly.rs`; about an hour on 2 cores); writes its section of
//! BENCHMARKS.md and `reports/bench/nightly.json`.
//! `CTIN_EXP_BENCH=training,data,metrics,scale` runs only the sections named; a run of fewer than
//! all four, or without the PyTorch anchor, writes `reports/bench/BENCHMARKS.partial.md` and
//! leaves BENCHMARKS.md alone. BENCHMARKS.md replaced by a run on another machine is kept in
//! `reports/benchmarks/` and compared with the new run (`machines.rs`).
//!
//! `training` (`training.rs`): every network's training and inference throughput beside
//! PyTorch's, measured in the same run of the suite, one process after the other.
//!
//! `metrics`: every metric of a 1-hour 200 Hz trajectory.
//!
//! `data`: decoding and windowing a 10-minute 200 Hz walk in every on-disk format: the time to
//! load and validate it, to rotate it into the navigation frame (both frame rotations), and to
//! build every training window of one epoch (window 200, step 10) as model input batches.
//!
//! `scale`: planning a 10,000-run grid, a full mock-executor sweep of it (lock, execute, commit
//! 10,000 results) and the rerun that finds every result and skips it; then the report of those
//! 10,000 runs × 20 test sequences (every table, bootstrap interval, figure and export).

use ctin_exp::data::windows::PreparedSequence;
use ctin_exp::data::windows::{self, TargetKind};
use ctin_exp::data::{Sequence, idol, oxiod, ridi, ronin, source, synthetic};
use ctin_exp::spec::{DatasetFormat, FrameRotation, Grid, OrientationSource};
use std::path::Path;
use std::time::Instant;

mod machines;
mod markdown;
mod nightly;
mod training;

/// Median wall time of `repeats` calls, in milliseconds.
fn median_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..repeats)
        .map(|_| {
            let started = Instant::now();
            f();
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

fn ten_minute_walk() -> Sequence {
    let text = "name: bench\nbase:\n  dataset: { subjects: 1, seen_subjects: 1 }\n";
    let spec = Grid::parse(Path::new("bench.yaml"), text.into())
        .expect("bench grid")
        .resolve(&[], 0)
        .expect("bench spec")
        .dataset;
    let subject = synthetic::subjects(&spec).remove(0);
    synthetic::walk(&subject, "s00_w0", 600.0, 200.0, 7)
}

/// Writes `walk` under `root` in `format`; returns the dataset root to load.
fn write_dataset(root: &Path, format: DatasetFormat, walk: &Sequence) -> std::path::PathBuf {
    let dir = root.join(format.name());
    match format {
        DatasetFormat::Ronin => ronin::write(&dir.join("s00_w0"), walk).expect("write RoNIN"),
        DatasetFormat::Oxiod => {
            oxiod::write(&dir.join("handheld/data1"), walk).expect("write OxIOD")
        }
        DatasetFormat::Idol => idol::write(
            &dir.join("building1/known/s00_w0.feather"),
            walk,
            nalgebra::UnitQuaternion::identity(),
        )
        .expect("write IDOL"),
        DatasetFormat::Ridi => ridi::write(&dir.join("s00_handheld1"), walk).expect("write RIDI"),
        _ => unreachable!("no writer benchmarked for {}", format.name()),
    }
    dir
}

fn main() {
    // As `ctin-exp` itself does, so the children train as a user's runs do.
    ctin_exp::allocator::keep_freed_memory();
    if std::env::var_os(nightly::AS_CLI).is_some() {
        nightly::run_as_cli();
    }
    let args: Vec<String> = std::env::args().collect();
    if let [_, flag, what, model, preset, threads, rest @ ..] = args.as_slice()
        && flag == "--child"
        && what == "train"
    {
        let quick = rest.first().is_some_and(|a| a == "quick");
        training::child(model, preset, threads.parse().expect("threads"), quick);
    }
    if let [_, flag, what, threads, ..] = args.as_slice()
        && flag == "--child"
        && what == "gemm"
    {
        training::gemm_child(threads.parse().expect("threads"));
    }
    if args.iter().any(|a| a == "--quick") {
        quick_mode();
        return;
    }
    if args.iter().any(|a| a == "--nightly") {
        nightly::nightly_mode();
        return;
    }
    const ALL: [&str; 4] = ["training", "data", "metrics", "scale"];
    let sections = std::env::var("CTIN_EXP_BENCH").unwrap_or_else(|_| ALL.join(","));
    let wanted = |name: &str| sections.split(',').any(|s| s.trim() == name);
    let unknown: Vec<&str> = sections
        .split(',')
        .map(str::trim)
        .filter(|s| !ALL.contains(s))
        .collect();
    assert!(
        unknown.is_empty(),
        "CTIN_EXP_BENCH names {unknown:?}; the sections are {ALL:?}"
    );
    let started = Instant::now();
    let mut bench = markdown::Bench::default();
    if wanted("training") {
        bench.training = Some(training::run());
    }
    if wanted("data") {
        bench.data = Some(data_bench());
    }
    if wanted("metrics") {
        bench.metrics = Some(metrics_bench());
    }
    if wanted("scale") {
        bench.scale = Some(scale_bench());
    }
    bench.seconds = started.elapsed().as_secs_f64();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = repo.join("reports/bench");
    // The nightly sweep is measured apart (`--nightly`, over an hour); its last figure is kept.
    bench.nightly = std::fs::read_to_string(out.join("nightly.json"))
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok());
    std::fs::create_dir_all(&out).expect("create reports/bench");
    std::fs::write(
        out.join("data.json"),
        serde_json::to_string_pretty(&bench.json()).expect("json"),
    )
    .expect("write reports/bench/data.json");
    // BENCHMARKS.md is the whole suite beside PyTorch; anything less goes beside the data.
    let complete = ALL.iter().all(|s| wanted(s))
        && bench
            .training
            .as_ref()
            .is_some_and(|t| t.torch_version.is_some());
    let markdown = if complete {
        repo.join("BENCHMARKS.md")
    } else {
        out.join("BENCHMARKS.partial.md")
    };
    let mut text = bench.markdown();
    if complete {
        // The file replaced may be another machine's: it is kept, and compared with this run.
        let old = std::fs::read_to_string(&markdown).unwrap_or_default();
        let this = markdown::this_machine();
        let archived = machines::archive_before_replacing(repo, &old, &this).unwrap_or_else(|e| {
            panic!(
                "keep the other machines' tables in {}: {e}",
                machines::ARCHIVE
            )
        });
        let section = machines::section(&text, &machines::read_all(&archived));
        // Before the nightly section, which `--nightly` replaces to the end of the file.
        let at = text.find(nightly::HEADING).unwrap_or(text.len());
        text.insert_str(at, &section);
    }
    let partial = markdown.with_extension("md.partial");
    std::fs::write(&partial, &text).expect("write the benchmark tables");
    std::fs::rename(&partial, &markdown).expect("replace the benchmark tables");
    println!("wrote {} and reports/bench/data.json", markdown.display());
}

/// `--quick`: the training ratios at the `cpu` preset, printed beside this machine's last full
/// run's, and the machine they were measured on; writes nothing.
fn quick_mode() {
    let started = Instant::now();
    println!("quick mode: {}", markdown::machine_line());
    // Compared with this machine's own last full run where there is one (ratios differ more
    // between CPUs than between changes).
    let this = markdown::this_machine();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (file, last, own) = machines::last_run_of(repo, &this);
    training::quick(&last);
    let whose = match machines::machine_of(&last) {
        Some(m) if own => format!("this machine's last full suite, {}", m.date),
        Some(m) => format!(
            "another machine's ({}, {}; none of this machine's was found)",
            m.cpu, m.paths
        ),
        None => "no full suite yet".into(),
    };
    println!(
        "quick mode: {:.0} s; `last` is the ratio in {} ({whose})",
        started.elapsed().as_secs_f64(),
        file.strip_prefix(repo).unwrap_or(&file).display()
    );
}

/// Every metric of a 1-hour trajectory at 200 Hz (720,000 samples): a drifting prediction
/// against a looping ground truth.
fn metrics_bench() -> serde_json::Value {
    let n = 3600 * 200;
    let times: Vec<f64> = (0..n).map(|i| i as f64 / 200.0).collect();
    let truth: Vec<[f64; 2]> = times
        .iter()
        .map(|t| [20.0 * (t / 60.0).cos(), 20.0 * (t / 60.0).sin()])
        .collect();
    let predicted: Vec<[f64; 2]> = truth
        .iter()
        .zip(&times)
        .map(|(p, t)| [p[0] + 0.001 * t, p[1] - 0.0005 * t])
        .collect();
    let velocity = vec![[1.0, 0.0]; n];
    let spec = ctin_exp::eval::MetricsSpec {
        convention: ctin_exp::eval::MetricConvention::Rmse,
        rte_seconds: 60.0,
        drte_metres: 1.0,
    };
    let ms = median_ms(5, || {
        std::hint::black_box(ctin_exp::eval::metrics::compute_metrics(
            &spec, &times, &predicted, &truth, &velocity, &velocity,
        ));
    });
    println!(
        "metrics: ATE, T-RTE, D-RTE, PDE and velocity MSE of a 1-hour 200 Hz trajectory: {ms:.1} ms"
    );
    serde_json::json!({ "samples": n, "ms": ms })
}

fn data_bench() -> serde_json::Value {
    let walk = ten_minute_walk();
    let scratch = std::env::temp_dir().join(format!("ctin-exp-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let mut rows = Vec::new();
    println!(
        "data: one {:.0} s walk at {:.0} Hz ({} samples); median of 5 (ms)",
        walk.duration_s(),
        walk.rate_hz(),
        walk.len()
    );
    println!(
        "  {:<8} {:>10} {:>12} {:>14} {:>16} {:>14}",
        "format", "file MiB", "decode", "rotate", "epoch windows", "total"
    );
    for format in [
        DatasetFormat::Ronin,
        DatasetFormat::Ridi,
        DatasetFormat::Oxiod,
        DatasetFormat::Idol,
    ] {
        let root = write_dataset(&scratch, format, &walk);
        let bytes: u64 = ctin_exp::data::files::files_under(&root)
            .iter()
            .filter_map(|f| std::fs::metadata(f).ok())
            .map(|m| m.len())
            .sum();
        let recordings = source::discover(&root, format).expect("discover");
        let layout = source::FILE_FORMATS
            .into_iter()
            .find(|f| f.format() == format)
            .expect("a file format");
        let rules = ctin_exp::data::asl::SegmentRules {
            max_gap_s: 0.25,
            min_segment_s: 20.0,
        };
        let mut loaded = Vec::new();
        let decode = median_ms(5, || {
            loaded = layout.load(&recordings[0], "s00", rules).expect("decode");
        });
        let sequence = &loaded[0];
        let mut prepared = None;
        let rotate = median_ms(5, || {
            prepared = Some(
                windows::prepare(
                    sequence,
                    OrientationSource::GroundTruth,
                    20.0,
                    FrameRotation::PerSample,
                    None,
                )
                .expect("prepare"),
            );
        });
        let (batches, window_count) = epoch_windows_ms(vec![prepared.expect("prepared")]);
        let total = decode + rotate + batches;
        println!(
            "  {:<8} {:>10.1} {:>12.1} {:>14.1} {:>16.1} {:>14.1}",
            format.name(),
            bytes as f64 / (1024.0 * 1024.0),
            decode,
            rotate,
            batches,
            total
        );
        rows.push(serde_json::json!({
            "format": format.name(), "file_bytes": bytes, "samples": sequence.len(),
            "decode_ms": decode, "rotate_ms": rotate, "epoch_windows_ms": batches,
            "windows": window_count, "total_ms": total,
        }));
    }
    let window_start = {
        let mut prepared = None;
        let ms = median_ms(5, || {
            prepared = Some(
                windows::prepare(
                    &walk,
                    OrientationSource::Device,
                    20.0,
                    FrameRotation::WindowStart,
                    None,
                )
                .expect("prepare"),
            );
        });
        let (batches, _) = epoch_windows_ms(vec![prepared.expect("prepared")]);
        println!("  window_start rotation: prepare {ms:.1} ms, epoch windows {batches:.1} ms");
        serde_json::json!({ "prepare_ms": ms, "epoch_windows_ms": batches })
    };
    let _ = std::fs::remove_dir_all(&scratch);
    serde_json::json!({ "formats": rows, "window_start": window_start })
}

/// Median time to build every training window of one epoch (window 200, step 10) as batches of
/// 64, and how many windows that is.
fn epoch_windows_ms(prepared: Vec<PreparedSequence>) -> (f64, usize) {
    let refs = windows::strided_windows(&prepared, 200, 10);
    let ms = median_ms(5, || {
        for chunk in refs.chunks(64) {
            std::hint::black_box(windows::make_batch(
                &prepared,
                chunk,
                200,
                TargetKind::PerSample,
                None,
            ));
        }
    });
    (ms, refs.len())
}

/// A reporter that drops every event (the bench measures the scheduler, not the console).
struct Silent;

impl ctin_exp::sched::Reporter for Silent {
    fn report(&mut self, _: &ctin_exp::sched::RunEvent) {}
}

fn scale_bench() -> serde_json::Value {
    use ctin_exp::sched::{MockExecutor, SweepOptions, run_sweep};
    const MODELS: [&str; 5] = ["r_resnet", "r_tcn", "r_lstm", "ctin", "ctin_conv"];
    const LEARNING_RATES: usize = 20;
    const SEEDS: usize = 100;
    let lrs: Vec<String> = (1..=LEARNING_RATES).map(|i| format!("{i}e-4")).collect();
    let seeds: Vec<String> = (0..SEEDS).map(|s| s.to_string()).collect();
    let text = format!(
        // 7 subjects, 4 seen, 6 walks each: 2 seen + 18 unseen test sequences per run.
        "name: big\nbase:\n  dataset: {{ subjects: 7, seen_subjects: 4, sequences_per_subject: 6 }}\naxes:\n  model.name: [{}]\n  train.lr: [{}]\nseeds: [{}]\n",
        MODELS.join(", "),
        lrs.join(", "),
        seeds.join(", ")
    );
    let grid = Grid::parse(Path::new("big.yaml"), text).expect("grid");
    let started = Instant::now();
    let plan = ctin_exp::plan::expand(&grid).expect("plan");
    let plan_s = started.elapsed().as_secs_f64();
    let dir = tempfile::tempdir().expect("temp dir");
    let store = ctin_exp::store::ResultsDir::new(dir.path());
    store.write_plan(&plan).expect("plan.json");
    let options = SweepOptions::default();
    let started = Instant::now();
    let summary = run_sweep(
        &plan,
        &store,
        &MockExecutor::default(),
        &options,
        &mut Silent,
    )
    .expect("sweep");
    let sweep_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let rerun = run_sweep(
        &plan,
        &store,
        &MockExecutor::default(),
        &options,
        &mut Silent,
    )
    .expect("rerun");
    let rerun_s = started.elapsed().as_secs_f64();
    assert_eq!(summary.completed, plan.runs.len());
    assert_eq!(rerun.already_done, plan.runs.len());
    println!(
        "sweep of {} runs: plan {plan_s:.2} s, mock sweep {sweep_s:.2} s, rerun (all skipped) {rerun_s:.2} s",
        plan.runs.len()
    );
    // The report of all of it: every table, bootstrap interval and figure, and the exports.
    let out = dir.path().join("report");
    let started = Instant::now();
    let report =
        ctin_exp::report::render_report(&store, &out, &Default::default()).expect("report");
    let report_s = started.elapsed().as_secs_f64();
    assert_eq!(report.runs_committed, plan.runs.len());
    let rows = std::fs::read_to_string(out.join("results.csv"))
        .expect("results.csv")
        .lines()
        .count()
        - 1;
    let html_mib = std::fs::metadata(&report.index).expect("index.html").len() as f64 / 1048576.0;
    println!(
        "report of {} runs × {} test sequences ({rows} rows): {report_s:.2} s, index.html {html_mib:.1} MiB",
        plan.runs.len(),
        rows / plan.runs.len()
    );
    serde_json::json!({
        "runs": plan.runs.len(), "models": MODELS.len(), "learning_rates": LEARNING_RATES,
        "seeds": SEEDS, "plan_s": plan_s, "mock_sweep_s": sweep_s, "rerun_s": rerun_s,
        "report_s": report_s, "report_rows": rows,
    })
}
