//! `cargo bench --bench suite -- --nightly`: the whole `experiments/nightly.yaml` trained end to
//! end on this machine (`ctin-exp run` with its report, as `experiments/nightly.sh` runs it, into
//! a scratch results directory), its wall time, and an estimate of the same grid's wall time in
//! PyTorch from the per-step ratios of the last full suite (`reports/bench/data.json`).
//!
//! The sweep is run by this very binary acting as `ctin-exp` (see [`run_as_cli`]), so the
//! figure is of the code the suite was built from, never of a stale `target/release/ctin-exp`.
//!
//! The estimate, run by run: a network run's `train_seconds` (its epochs, validation included)
//! times its model's sweep ratio (ctin-exp's two 1-thread runs at once against PyTorch's two,
//! the set-up the nightly grid runs: `threads: 1`, two runs at a time on two cores); everything
//! else (decoding, test evaluation, metrics, the non-learned baselines, the report) counted as
//! taking PyTorch the same time. A run's difference spreads over the sweep's slots, so
//! PyTorch's wall time is ours plus the sum of the differences divided by the slots. It assumes
//! PyTorch would stop each run at the same epoch.
//!
//! Writes `reports/bench/nightly.json` (the measurement) and the "nightly sweep" section of
//! BENCHMARKS.md (the rest of it untouched); the full suite renders that section from the same
//! file, the estimate made again with the ratios it has just measured.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;
use std::time::Instant;

/// Set in the environment of the sweep this mode starts: the suite binary then is `ctin-exp`
/// (and so are the `run-one` children the sweep starts from it, which inherit it).
pub const AS_CLI: &str = "CTIN_EXP_BENCH_AS_CLI";

/// The section's heading in BENCHMARKS.md: everything from it to the end of the file is the
/// section (the full suite writes it last).
pub const HEADING: &str = "## The nightly sweep end to end";

/// The grid measured: `experiments/nightly.yaml`, or `NIGHTLY_GRID` (as `experiments/nightly.sh`
/// reads it; relative to the repository's root).
fn grid() -> String {
    std::env::var("NIGHTLY_GRID").unwrap_or_else(|_| "experiments/nightly.yaml".into())
}

/// Runs `ctin-exp` with this process's arguments, as `src/main.rs` does, and exits with its code.
pub fn run_as_cli() -> ! {
    use clap::Parser;
    if let Err(error) = ctin_exp::model::kernels::vector::requested_path() {
        eprintln!("error: {error}");
        std::process::exit(2);
    }
    let cli = ctin_exp::cli::Cli::parse();
    match ctin_exp::commands::run(cli) {
        Ok(()) => std::process::exit(0),
        Err(error) => {
            eprintln!("error: {error}");
            std::process::exit(error.exit_code());
        }
    }
}

/// One run of the sweep, as its result and the events log tell it.
struct RunTime {
    /// `model.name` (a non-learned baseline's name too).
    model: String,
    /// A network (trained by gradient descent): the runs PyTorch would train.
    network: bool,
    /// Width preset, batch and window, beside the suite's (`cpu`, 64 × 200), whose ratios the
    /// estimate applies.
    setup: String,
    status: String,
    epochs: usize,
    train_seconds: f64,
    /// From the run's start to its committed result (the events log's `finished`).
    run_seconds: f64,
}

pub fn nightly_mode() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data_path = repo.join("reports/bench/data.json");
    let ratios = sweep_ratios(&data_path);
    let scratch = repo.join("target/bench-nightly");
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).expect("remove the last nightly scratch directory");
    }
    let results = scratch.join("results");
    let report = scratch.join("report");
    let grid = grid();
    println!(
        "nightly: {grid} into {} (this binary as ctin-exp)",
        results.display()
    );
    let started = Instant::now();
    let status = std::process::Command::new(std::env::current_exe().expect("this binary"))
        .env(AS_CLI, "1")
        .current_dir(repo)
        .arg("run")
        .arg(&grid)
        .arg("--results")
        .arg(&results)
        .arg("--report")
        .arg(&report)
        .status()
        .expect("start the sweep");
    let wall_s = started.elapsed().as_secs_f64();
    // 0: every run completed; 3: some failed or diverged, which are results too (counted below).
    assert!(
        matches!(status.code(), Some(0 | 3)),
        "the nightly sweep ended with {status}; nothing written"
    );
    let events = events(&results);
    let runs = run_times(&results, &events);
    let slots = slots(&events);
    let nightly = measurement(&grid, &runs, wall_s, slots);
    let out = repo.join("reports/bench/nightly.json");
    std::fs::write(&out, serde_json::to_string_pretty(&nightly).expect("json"))
        .expect("write reports/bench/nightly.json");
    let benchmarks = repo.join("BENCHMARKS.md");
    let old = std::fs::read_to_string(&benchmarks).unwrap_or_default();
    let kept = old.find(HEADING).map_or(old.as_str(), |at| &old[..at]);
    let rendered = section(&nightly, &ratios);
    let new = format!("{}\n{rendered}", kept.trim_end());
    // Written beside and renamed, so an interrupted write leaves the old file whole.
    let temporary = repo.join("BENCHMARKS.md.tmp");
    std::fs::write(&temporary, new).expect("write BENCHMARKS.md.tmp");
    std::fs::rename(&temporary, &benchmarks).expect("replace BENCHMARKS.md");
    print!("{rendered}");
    println!(
        "wrote {} and the nightly section of {}",
        out.display(),
        benchmarks.display()
    );
}

/// Each model's training ratio for the nightly set-up: ctin-exp's two 1-thread runs at once
/// against PyTorch's two (`parallel_2x1` of the suite's training section).
fn sweep_ratios(data_path: &Path) -> BTreeMap<String, f64> {
    let text = std::fs::read_to_string(data_path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; the nightly estimate needs the full suite's figures (cargo bench --bench suite)",
            data_path.display()
        )
    });
    let data: serde_json::Value = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{}: not JSON: {e}", data_path.display()));
    let rows = data["training"]["parallel_2x1"]
        .as_array()
        .unwrap_or_else(|| {
            panic!(
                "{}: no training.parallel_2x1 (a suite run without its training section)",
                data_path.display()
            )
        });
    // The same rows the suite keeps in memory, so the one `ratios_of` computes the ratio.
    let parallel: Vec<(String, f64, Option<f64>)> = rows
        .iter()
        .filter_map(|row| {
            let model = row["model"].as_str()?.to_string();
            Some((model, row["ours"].as_f64()?, row["torch"].as_f64()))
        })
        .collect();
    ratios_of(&parallel)
}

/// How many runs the sweep ran at once (the `sweep_started` event's `slots`).
fn slots(events: &[serde_json::Value]) -> usize {
    events
        .iter()
        .find(|e| e["event"] == "sweep_started")
        .and_then(|e| e["slots"].as_u64())
        .expect("events.jsonl has no sweep_started event with slots") as usize
}

fn events(results: &Path) -> Vec<serde_json::Value> {
    let path = results.join("events.jsonl");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .enumerate()
        .map(|(i, line)| {
            serde_json::from_str(line)
                .unwrap_or_else(|e| panic!("{} line {}: {e}", path.display(), i + 1))
        })
        .collect()
}

/// Every finished run: its time from the events log, its model and training from its result.
fn run_times(results: &Path, events: &[serde_json::Value]) -> Vec<RunTime> {
    events
        .iter()
        .filter(|e| e["event"] == "finished")
        .map(|event| {
            let id = event["id"].as_str().expect("a finished event's id");
            let path = results.join("runs").join(id).join("result.json");
            let text = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let record: ctin_exp::store::RunRecord =
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            RunTime {
                model: record.spec.model.name.facts().name.to_string(),
                network: record.spec.model.name.facts().family
                    == ctin_exp::spec::ModelFamily::Network,
                setup: format!(
                    "`{}`, batch {} × window {}",
                    record.spec.model.preset.name(),
                    record.spec.train.batch_size,
                    record.spec.preprocess.window
                ),
                status: format!("{:?}", record.status).to_lowercase(),
                epochs: record.epochs,
                train_seconds: record.train_seconds,
                run_seconds: event["seconds"]
                    .as_f64()
                    .expect("a finished event's seconds"),
            }
        })
        .collect()
}

/// The measured sweep, per model and in all (the estimate is made when it is rendered, from the
/// ratios of the suite that renders it: see [`section`]).
fn measurement(grid: &str, runs: &[RunTime], wall_s: f64, slots: usize) -> serde_json::Value {
    #[derive(Default)]
    struct Model {
        network: bool,
        runs: usize,
        not_completed: usize,
        epochs: usize,
        train_s: f64,
        run_s: f64,
    }
    let mut models: BTreeMap<&str, Model> = BTreeMap::new();
    let suite_setup = format!(
        "`cpu`, batch {} × window {}",
        crate::training::BATCH,
        crate::training::WINDOW
    );
    // Network runs the suite's ratios were not measured for: the estimate names them.
    let mut other_setups: Vec<String> = runs
        .iter()
        .filter(|r| r.network && r.setup != suite_setup)
        .map(|r| format!("{} ({})", r.model, r.setup))
        .collect();
    other_setups.sort();
    other_setups.dedup();
    for run in runs {
        let model = models.entry(&run.model).or_default();
        model.network = run.network;
        model.runs += 1;
        model.not_completed += usize::from(run.status != "completed");
        model.epochs += run.epochs;
        model.train_s += run.train_seconds;
        model.run_s += run.run_seconds;
    }
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default()
    };
    serde_json::json!({
        "grid": grid,
        "date": crate::markdown::utc_now(),
        "commit": git(&["rev-parse", "--short", "HEAD"]),
        "tree_clean": git(&["status", "--porcelain", "--untracked-files=no"]).is_empty(),
        "machine": crate::markdown::machine_line(),
        "slots": slots,
        "suite_setup": suite_setup,
        "other_setups": other_setups,
        "wall_s": wall_s,
        "models": models.iter().map(|(name, m)| serde_json::json!({
            "model": name, "network": m.network, "runs": m.runs,
            "not_completed": m.not_completed, "epochs": m.epochs, "train_s": m.train_s,
            "run_s": m.run_s,
        })).collect::<Vec<_>>(),
    })
}

/// Each model's sweep ratio from the suite's two-at-once rows: (model, ours, PyTorch's), both
/// two 1-thread runs at once.
pub fn ratios_of(parallel: &[(String, f64, Option<f64>)]) -> BTreeMap<String, f64> {
    parallel
        .iter()
        .filter_map(|(model, ours, torch)| {
            let ratio = ours / (*torch)?;
            ratio.is_finite().then(|| (model.clone(), ratio))
        })
        .collect()
}

fn minutes(seconds: f64) -> String {
    if seconds.is_finite() {
        let whole = seconds.round() as u64;
        format!("{} min {:02} s", whole / 60, whole % 60)
    } else {
        "—".into()
    }
}

/// BENCHMARKS.md's section of `nightly` (the JSON [`nightly_mode`] writes), PyTorch's time
/// estimated with `ratios` (see the module): a network run's training time × its model's ratio,
/// the rest of its time as it is, and the differences spread over the sweep's slots.
pub fn section(nightly: &serde_json::Value, ratios: &BTreeMap<String, f64>) -> String {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "{HEADING}\n\n`{}` trained and reported end to end by `cargo bench --bench suite -- --nightly` on {} (commit {}{}), separately from the rest of this file; machine: {}. {} runs at a time, 1 thread each (the grid's set-up). PyTorch's time is an estimate, not a measurement: each network run's training time (its epochs, validation included) × its model's sweep ratio in this file's \"Sweep throughput\" table, 2 × 1 thread on each side (the set-up of this grid; from `reports/bench/data.json`), everything else (decoding, test evaluation, the non-learned baselines, the report) counted as the same on both sides, and each run stopping at the same epoch.\n",
        nightly["grid"].as_str().unwrap_or("?"),
        nightly["date"].as_str().unwrap_or("?"),
        nightly["commit"].as_str().unwrap_or("?"),
        if nightly["tree_clean"].as_bool() == Some(false) {
            ", with uncommitted changes"
        } else {
            ""
        },
        nightly["machine"].as_str().unwrap_or("?"),
        nightly["slots"]
    );
    let _ = writeln!(
        md,
        "| model | runs | epochs (all runs) | training s | run s | ratio used | PyTorch run s (estimate) |\n|---|---|---|---|---|---|---|"
    );
    let (mut run_s, mut torch_run_s) = (0.0, 0.0);
    let mut missing = Vec::new();
    for m in nightly["models"].as_array().into_iter().flatten() {
        let model = m["model"].as_str().unwrap_or("?");
        let (train, run) = (f(&m["train_s"]), f(&m["run_s"]));
        // A network's training time scales by its ratio (ours / PyTorch's windows per second,
        // so PyTorch's time is ours × ratio); a baseline's time is the same on both sides.
        let ratio = if m["network"].as_bool() == Some(true) {
            let ratio = ratios.get(model).copied();
            if ratio.is_none() {
                missing.push(model);
            }
            ratio.unwrap_or(f64::NAN)
        } else {
            1.0
        };
        let torch = run + train * (ratio - 1.0);
        run_s += run;
        torch_run_s += torch;
        let not_completed = m["not_completed"].as_u64().unwrap_or(0);
        let _ = writeln!(
            md,
            "| {model} | {}{} | {} | {train:.0} | {run:.0} | {} | {} |",
            m["runs"],
            if not_completed > 0 {
                format!(" ({not_completed} not completed)")
            } else {
                String::new()
            },
            m["epochs"],
            if m["network"].as_bool() == Some(true) {
                crate::markdown::num(ratio, 2)
            } else {
                "— (not learned)".into()
            },
            crate::markdown::num(torch, 0)
        );
    }
    if !missing.is_empty() {
        let _ = writeln!(
            md,
            "\nNo sweep ratio was measured for {}: no estimate.",
            missing.join(", ")
        );
    }
    let other: Vec<&str> = nightly["other_setups"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|s| s.as_str())
        .collect();
    if !other.is_empty() {
        let _ = writeln!(
            md,
            "\nThe ratios were measured at {}; these runs train another set-up, so their estimate is rougher: {}.",
            nightly["suite_setup"].as_str().unwrap_or("?"),
            other.join(", ")
        );
    }
    let wall = f(&nightly["wall_s"]);
    let slots = nightly["slots"].as_f64().unwrap_or(f64::NAN);
    let torch_wall = wall + (torch_run_s - run_s) / slots;
    let _ = writeln!(
        md,
        "\nWall time: ctin-exp **{}** (measured); PyTorch **{}** (estimated) for the same grid: **{:.2}×**.\n",
        minutes(wall),
        minutes(torch_wall),
        torch_wall / wall
    );
    md
}
