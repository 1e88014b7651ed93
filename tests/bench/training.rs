//! Training and inference throughput of every network at its `cpu` and `paper` presets, 1 and 2
//! threads, ours beside PyTorch's (the same architectures and widths,
//! `tests/bench/reference/models.py`) measured in the same run, one fresh process per
//! measurement; each process's peak resident memory; the sweep throughput of 2 runs × 1 thread
//! against 1 run × 2 threads; and the achieved GFLOP/s of a training step against the machine's
//! sgemm rate.
//!
//! Both sides time the same step (a random batch of 64 windows of 200 × 6, forward, MSE,
//! backward, Adam) with the same rule: two warm-up steps, then the median of at least three
//! timed steps, more while under 4 s, at most 30 (`Timing::THOROUGH` in
//! `src/train/throughput.rs`, `models.py::time_steps`).

use ctin_exp::spec::Grid;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;

/// One process's measurement of one network set-up.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Measurement {
    pub model: String,
    pub preset: String,
    pub threads: usize,
    pub params: u64,
    pub train_windows_per_s: f64,
    pub inference_windows_per_s: f64,
    pub peak_rss_mib: f64,
}

/// The networks, as `model.name`.
pub const MODELS: [&str; 5] = ["ctin", "ctin_conv", "r_resnet", "r_tcn", "r_lstm"];
pub const PRESETS: [&str; 2] = ["cpu", "paper"];
pub const BATCH: usize = 64;
pub const WINDOW: usize = 200;

fn spec_of(model: &str, preset: &str, threads: usize) -> ctin_exp::spec::RunSpec {
    let text = format!(
        "name: bench\nbase:\n  model: {{ name: {model}, preset: {preset} }}\n  train: {{ batch_size: {BATCH} }}\n  threads: {threads}\n"
    );
    Grid::parse(Path::new("bench.yaml"), text)
        .expect("bench grid")
        .resolve(&[], 0)
        .expect("bench spec")
}

/// The child process's side: measure, print one JSON line. Never returns.
pub fn child(model: &str, preset: &str, threads: usize) -> ! {
    let spec = spec_of(model, preset, threads);
    let timing = ctin_exp::train::throughput::Timing::THOROUGH;
    let speed = ctin_exp::train::throughput::measure_with(&spec, timing)
        .expect("measure")
        .expect("a network");
    // Parameters count as trainable on an autodiff device only.
    let device = burn::tensor::Device::flex().autodiff();
    let network = ctin_exp::train::trainer::init_network(&spec, &device);
    let measurement = Measurement {
        model: model.into(),
        preset: preset.into(),
        threads,
        params: ctin_exp::train::trainer::trainable_params(&network) as u64,
        train_windows_per_s: speed.train_windows_per_s,
        inference_windows_per_s: speed.inference_windows_per_s,
        peak_rss_mib: peak_rss_mib(),
    };
    println!("{}", serde_json::to_string(&measurement).expect("json"));
    std::process::exit(0)
}

/// This process's peak resident set (VmHWM), in MiB.
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|status| {
            status
                .lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kib| kib.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn ours_command(model: &str, preset: &str, threads: usize) -> Command {
    let mut command = Command::new(std::env::current_exe().expect("the bench binary"));
    command.args(["--child", "train", model, preset, &threads.to_string()]);
    command
}

/// The Python of the PyTorch anchor: `CTIN_EXP_BENCH_PYTHON`, else the venv that
/// `tests/bench/reference/setup.sh` makes. `None` when there is none (the suite then measures
/// ctin-exp alone and says so).
pub fn torch_python() -> Option<PathBuf> {
    let python = std::env::var_os("CTIN_EXP_BENCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("target/bench-venv/bin/python"));
    let works = Command::new(&python)
        .args(["-c", "import torch"])
        .output()
        .is_ok_and(|o| o.status.success());
    works.then_some(python)
}

fn torch_command(python: &Path, model: &str, preset: &str, threads: usize) -> Command {
    let mut command = Command::new(python);
    command
        .arg("tests/bench/reference/models.py")
        .args(["--model", model, "--preset", preset])
        .args([
            "--threads",
            &threads.to_string(),
            "--batch",
            &BATCH.to_string(),
        ])
        // One thread means one: no OpenMP or MKL pool beside PyTorch's own.
        .env("OMP_NUM_THREADS", threads.to_string())
        .env("MKL_NUM_THREADS", threads.to_string());
    command
}

/// Starts `commands` at once and reads each one's JSON line.
fn run_together(commands: Vec<Command>) -> Vec<Measurement> {
    let children: Vec<_> = commands
        .into_iter()
        .map(|mut c| {
            c.stdout(std::process::Stdio::piped())
                .spawn()
                .expect("start a measurement")
        })
        .collect();
    children
        .into_iter()
        .map(|child| {
            let output = child.wait_with_output().expect("measurement output");
            assert!(output.status.success(), "a measurement failed");
            let text = String::from_utf8_lossy(&output.stdout);
            let line = text.lines().last().expect("one JSON line");
            serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"))
        })
        .collect()
}

/// Every set-up, ours and PyTorch's, one after the other (never side by side: each has the
/// machine to itself).
pub struct Results {
    pub rows: Vec<(Measurement, Option<Measurement>)>,
    /// (model, ours: 2 runs × 1 thread summed, PyTorch's the same), at the `cpu` preset.
    pub sweep: Vec<(String, f64, Option<f64>)>,
    /// sgemm GFLOP/s at 1 and 2 threads (PyTorch's, the machine's practical peak).
    pub peak_gflops: Vec<(usize, f64)>,
    pub torch_version: Option<String>,
}

pub fn run() -> Results {
    let python = torch_python();
    match &python {
        Some(p) => println!("training: PyTorch anchor {}", p.display()),
        None => println!(
            "training: no Python with torch (sh tests/bench/reference/setup.sh makes one): ctin-exp alone"
        ),
    }
    let mut rows = Vec::new();
    println!(
        "  {:<10} {:<6} {:>3} {:>10} {:>12} {:>12} {:>7} {:>12} {:>12} {:>8} {:>8}",
        "model",
        "preset",
        "thr",
        "params",
        "train w/s",
        "torch w/s",
        "ratio",
        "infer w/s",
        "torch inf",
        "MiB",
        "torch"
    );
    for preset in PRESETS {
        for model in MODELS {
            for threads in [1, 2] {
                let ours = run_together(vec![ours_command(model, preset, threads)]).remove(0);
                let torch = python.as_ref().map(|p| {
                    run_together(vec![torch_command(p, model, preset, threads)]).remove(0)
                });
                let ratio = torch.as_ref().map_or(f64::NAN, |t| {
                    ours.train_windows_per_s / t.train_windows_per_s
                });
                println!(
                    "  {:<10} {:<6} {:>3} {:>10} {:>12.1} {:>12.1} {:>7.2} {:>12.1} {:>12.1} {:>8.0} {:>8.0}",
                    model,
                    preset,
                    threads,
                    ours.params,
                    ours.train_windows_per_s,
                    torch.as_ref().map_or(f64::NAN, |t| t.train_windows_per_s),
                    ratio,
                    ours.inference_windows_per_s,
                    torch
                        .as_ref()
                        .map_or(f64::NAN, |t| t.inference_windows_per_s),
                    ours.peak_rss_mib,
                    torch.as_ref().map_or(f64::NAN, |t| t.peak_rss_mib),
                );
                rows.push((ours, torch));
            }
        }
    }
    // A sweep on 2 cores: two 1-thread runs side by side, against one 2-thread run (above).
    let mut sweep = Vec::new();
    for model in ["ctin", "r_resnet"] {
        let together = |commands: Vec<Command>| -> f64 {
            run_together(commands)
                .iter()
                .map(|m| m.train_windows_per_s)
                .sum()
        };
        let ours = together(vec![
            ours_command(model, "cpu", 1),
            ours_command(model, "cpu", 1),
        ]);
        let torch = python.as_ref().map(|p| {
            together(vec![
                torch_command(p, model, "cpu", 1),
                torch_command(p, model, "cpu", 1),
            ])
        });
        println!(
            "  sweep {model} cpu, 2 runs x 1 thread: ours {ours:.1} windows/s, PyTorch {:.1}",
            torch.unwrap_or(f64::NAN)
        );
        sweep.push((model.to_string(), ours, torch));
    }
    let mut peak_gflops = Vec::new();
    let mut torch_version = None;
    if let Some(python) = &python {
        for threads in [1, 2] {
            let output = Command::new(python)
                .args(["tests/bench/reference/models.py", "--peak-gflops"])
                .args(["--threads", &threads.to_string()])
                .output()
                .expect("sgemm peak");
            let value: serde_json::Value =
                serde_json::from_slice(&output.stdout).expect("sgemm JSON");
            peak_gflops.push((threads, value["gflops"].as_f64().unwrap_or(f64::NAN)));
            torch_version = value["torch"].as_str().map(str::to_string);
        }
        println!("  sgemm peak (PyTorch, n = 2048): {peak_gflops:?} GFLOP/s");
    }
    Results {
        rows,
        sweep,
        peak_gflops,
        torch_version,
    }
}

/// FLOPs of one training step, counted analytically: the forward pass of every window of the
/// batch (`Network::flops`, 2 × multiply-adds of the convolutions, matrix products and LSTM
/// gates), times 3 for forward + backward (the backward pass costs two forward passes: the
/// gradients of the inputs and of the weights).
pub fn step_flops(model: &str, preset: &str) -> f64 {
    let spec = spec_of(model, preset, 1);
    let forward = ctin_exp::model::Network::flops(&spec.model, WINDOW).expect("a network") as f64;
    3.0 * forward * BATCH as f64
}
