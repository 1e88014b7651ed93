//! Training and inference throughput of every network at its `cpu` and `paper` presets, 1 and 2
//! threads, ours beside PyTorch's (the same architectures and widths,
//! `tests/bench/reference/models.py`) measured in the same run of the suite, one fresh process
//! per measurement, one after the other; each process's peak resident memory; the throughput of
//! 2 runs × 1 thread at once against 1 run × 2 threads; and the achieved GFLOP/s of a training
//! step against the sgemm rates of PyTorch (MKL) and of burn on this machine.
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
    /// The peak before the network was built (PyTorch's includes its libraries, ≈700 MiB with
    /// the CUDA wheel): `peak_rss_mib` − this is the measurement's own.
    pub baseline_rss_mib: f64,
}

impl Measurement {
    /// Two runs of one set-up as one: mean throughputs, the larger peak memory.
    fn mean_with(self, other: Measurement) -> Measurement {
        Measurement {
            train_windows_per_s: (self.train_windows_per_s + other.train_windows_per_s) / 2.0,
            inference_windows_per_s: (self.inference_windows_per_s + other.inference_windows_per_s)
                / 2.0,
            peak_rss_mib: self.peak_rss_mib.max(other.peak_rss_mib),
            baseline_rss_mib: self.baseline_rss_mib.max(other.baseline_rss_mib),
            ..self
        }
    }
}

/// The networks, as `model.name`.
pub const MODELS: [&str; 6] = [
    "ctin",
    "ctin_conv",
    "r_resnet",
    "r_resnet_atts",
    "r_tcn",
    "r_lstm",
];
pub const PRESETS: [&str; 2] = ["cpu", "paper"];
pub const BATCH: usize = 64;
pub const WINDOW: usize = 200;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The run spec a measurement uses. What models.py hardcodes is pinned here too (the loss, the
/// window, the presets' own dropout), so that a change of the defaults cannot make the two sides
/// measure different things.
fn spec_of(model: &str, preset: &str, threads: usize) -> ctin_exp::spec::RunSpec {
    let text = format!(
        "name: bench\nbase:\n  model: {{ name: {model}, preset: {preset}, dropout: null }}\n  loss: mse\n  preprocess: {{ window: {WINDOW} }}\n  train: {{ batch_size: {BATCH} }}\n  threads: {threads}\n"
    );
    Grid::parse(Path::new("bench.yaml"), text)
        .expect("bench grid")
        .resolve(&[], 0)
        .expect("bench spec")
}

/// The quick mode's timing (`--quick`; models.py's `QUICK` is the same): two warm-up steps,
/// then the median of 3 to 10 timed ones over 1.5 s.
const QUICK: ctin_exp::train::throughput::Timing = ctin_exp::train::throughput::Timing {
    warmup: 2,
    min_steps: 3,
    max_steps: 10,
    measure_for: std::time::Duration::from_millis(1500),
};

/// The child process's side: measure, print one JSON line. Never returns.
pub fn child(model: &str, preset: &str, threads: usize, quick: bool) -> ! {
    let baseline_rss_mib = peak_rss_mib();
    let spec = spec_of(model, preset, threads);
    let timing = if quick {
        QUICK
    } else {
        ctin_exp::train::throughput::Timing::THOROUGH
    };
    let speed = ctin_exp::train::throughput::measure_with(&spec, timing)
        .expect("measure")
        .expect("a network");
    // Parameters count as trainable on an autodiff device only.
    let device = burn::tensor::Device::flex().autodiff();
    let network = ctin_exp::model::init_network(&spec, &device).expect("a network");
    let measurement = Measurement {
        model: model.into(),
        preset: preset.into(),
        threads,
        params: ctin_exp::model::trainable_params(&network) as u64,
        train_windows_per_s: speed.train_windows_per_s,
        inference_windows_per_s: speed.inference_windows_per_s,
        peak_rss_mib: peak_rss_mib(),
        baseline_rss_mib,
    };
    println!("{}", serde_json::to_string(&measurement).expect("json"));
    std::process::exit(0)
}

/// The child process's side of burn's sgemm rate: the median of five `n × n` products after
/// two untimed ones (plain device, `threads` threads), printed as GFLOP/s. Never returns.
pub fn gemm_child(threads: usize) -> ! {
    const N: usize = 2048;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    let seconds = pool.install(|| {
        let device = burn::tensor::Device::flex();
        let a = burn::tensor::Tensor::<2>::ones([N, N], &device);
        let b = burn::tensor::Tensor::<2>::ones([N, N], &device);
        let mut times = Vec::new();
        for i in 0..7 {
            let started = std::time::Instant::now();
            let _ = a.clone().matmul(b.clone()).into_data();
            if i >= 2 {
                times.push(started.elapsed().as_secs_f64());
            }
        }
        times.sort_by(f64::total_cmp);
        times[times.len() / 2]
    });
    println!("{}", 2.0 * (N as f64).powi(3) / seconds / 1e9);
    std::process::exit(0)
}

fn burn_gflops(threads: usize) -> f64 {
    let output = Command::new(std::env::current_exe().expect("the bench binary"))
        .args(["--child", "gemm", &threads.to_string()])
        .output()
        .expect("start burn's sgemm measurement");
    assert!(output.status.success(), "burn's sgemm measurement failed");
    String::from_utf8_lossy(&output.stdout)
        .trim()
        .parse()
        .expect("GFLOP/s")
}

/// This process's peak resident set (VmHWM), in MiB.
fn peak_rss_mib() -> f64 {
    crate::markdown::proc_field("/proc/self/status", "VmHWM")
        .split_whitespace()
        .next()
        .and_then(|kib| kib.parse::<f64>().ok())
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn ours_command(model: &str, preset: &str, threads: usize) -> Command {
    let mut command = Command::new(std::env::current_exe().expect("the bench binary"));
    command.args(["--child", "train", model, preset, &threads.to_string()]);
    command
}

fn ours_quick(model: &str, threads: usize) -> Command {
    let mut command = ours_command(model, "cpu", threads);
    command.arg("quick");
    command
}

/// The Python of the PyTorch anchor: `CTIN_EXP_BENCH_PYTHON`, else the venv that
/// `tests/bench/reference/setup.sh` makes. `None` when there is none (the suite then measures
/// ctin-exp alone and says so).
pub fn torch_python() -> Option<PathBuf> {
    let python = std::env::var_os("CTIN_EXP_BENCH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("target/bench-venv/bin/python"));
    let works = Command::new(&python)
        .args(["-c", "import torch"])
        .output()
        .is_ok_and(|o| o.status.success());
    works.then_some(python)
}

fn torch_command(python: &Path, model: &str, preset: &str, threads: usize) -> Command {
    let mut command = python_command(python, threads);
    command.args(["--model", model, "--preset", preset]).args([
        "--batch",
        &BATCH.to_string(),
        "--window",
        &WINDOW.to_string(),
    ]);
    command
}

/// models.py with `threads` threads: one thread means one, with no OpenMP or MKL pool beside
/// PyTorch's own.
fn python_command(python: &Path, threads: usize) -> Command {
    let mut command = Command::new(python);
    command
        .arg(repo().join("tests/bench/reference/models.py"))
        .args(["--threads", &threads.to_string()])
        .env("OMP_NUM_THREADS", threads.to_string())
        .env("MKL_NUM_THREADS", threads.to_string());
    command
}

/// Starts `commands` at once and reads each one's JSON line. A failure names the command, and
/// stops the others rather than leaving them running.
fn run_together(commands: Vec<Command>) -> Vec<Measurement> {
    let mut children: Vec<(String, std::process::Child)> = commands
        .into_iter()
        .map(|mut command| {
            let what = format!("{command:?}");
            let child = command
                .stdout(std::process::Stdio::piped())
                .spawn()
                .unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
            (what, child)
        })
        .collect();
    let mut measurements = Vec::new();
    while !children.is_empty() {
        let (what, child) = children.remove(0);
        let parsed = child
            .wait_with_output()
            .map_err(|e| e.to_string())
            .and_then(|output| {
                if !output.status.success() {
                    return Err(format!("exited with {}", output.status));
                }
                let text = String::from_utf8_lossy(&output.stdout).to_string();
                let line = text.lines().last().unwrap_or_default().to_string();
                serde_json::from_str::<Measurement>(&line).map_err(|e| format!("{e}: {line:?}"))
            });
        match parsed {
            Ok(measurement) => measurements.push(measurement),
            Err(why) => {
                for (_, mut other) in children {
                    let _ = other.kill();
                    let _ = other.wait();
                }
                panic!("{what}: {why}");
            }
        }
    }
    measurements
}

fn run_one(command: Command) -> Measurement {
    run_together(vec![command]).remove(0)
}

/// The suite's training section: every set-up twice each, ours and PyTorch's in the order
/// A B B A, one process at a time
/// (each has the machine to itself), then the two-at-once rows.
pub struct Results {
    pub rows: Vec<(Measurement, Option<Measurement>)>,
    /// (model, ours: 2 runs × 1 thread at once, summed; PyTorch's the same), `cpu` preset.
    pub parallel: Vec<(String, f64, Option<f64>)>,
    /// sgemm GFLOP/s (n = 2048) at 1 and 2 threads: PyTorch's (MKL: the machine's practical
    /// peak) and burn's.
    pub peak_gflops: Vec<(usize, f64)>,
    pub burn_gflops: Vec<(usize, f64)>,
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
                // In the order ours, PyTorch's, PyTorch's, ours, each side's figures the mean of
                // its two runs: the machine is shared, and a phase of it running slower or
                // faster through the row then shifts both sides alike.
                let first = run_one(ours_command(model, preset, threads));
                let torch = python.as_ref().map(|p| {
                    let first = run_one(torch_command(p, model, preset, threads));
                    first.mean_with(run_one(torch_command(p, model, preset, threads)))
                });
                let ours = first.mean_with(run_one(ours_command(model, preset, threads)));
                let of_torch = |f: fn(&Measurement) -> f64| torch.as_ref().map_or(f64::NAN, f);
                println!(
                    "  {:<10} {:<6} {:>3} {:>10} {:>12.1} {:>12.1} {:>7.2} {:>12.1} {:>12.1} {:>8.0} {:>8.0}",
                    model,
                    preset,
                    threads,
                    ours.params,
                    ours.train_windows_per_s,
                    of_torch(|t| t.train_windows_per_s),
                    ours.train_windows_per_s / of_torch(|t| t.train_windows_per_s),
                    ours.inference_windows_per_s,
                    of_torch(|t| t.inference_windows_per_s),
                    ours.peak_rss_mib,
                    of_torch(|t| t.peak_rss_mib),
                );
                rows.push((ours, torch));
            }
        }
    }
    // Two 1-thread runs at once (what a sweep with the default `threads: 1` does on 2 cores),
    // against one 2-thread run (above). Both start together and warm up for two steps first;
    // each side's figure is the mean of two such pairs, in the order A B B A.
    let mut parallel = Vec::new();
    for model in MODELS {
        let together = |commands: Vec<Command>| -> f64 {
            run_together(commands)
                .iter()
                .map(|m| m.train_windows_per_s)
                .sum()
        };
        let ours_pair = || {
            together(vec![
                ours_command(model, "cpu", 1),
                ours_command(model, "cpu", 1),
            ])
        };
        let torch_pair = |p: &PathBuf| {
            together(vec![
                torch_command(p, model, "cpu", 1),
                torch_command(p, model, "cpu", 1),
            ])
        };
        // A B B A, as the rows above.
        let first = ours_pair();
        let torch = python
            .as_ref()
            .map(|p| (torch_pair(p) + torch_pair(p)) / 2.0);
        let ours = (first + ours_pair()) / 2.0;
        println!(
            "  {model} cpu, 2 runs x 1 thread at once: ours {ours:.1} windows/s, PyTorch {:.1}",
            torch.unwrap_or(f64::NAN)
        );
        parallel.push((model.to_string(), ours, torch));
    }
    let mut peak_gflops = Vec::new();
    let mut torch_version = None;
    if let Some(python) = &python {
        for threads in [1, 2] {
            let output = python_command(python, threads)
                .arg("--peak-gflops")
                .output()
                .expect("start PyTorch's sgemm measurement");
            assert!(
                output.status.success(),
                "PyTorch's sgemm measurement failed"
            );
            let value: serde_json::Value =
                serde_json::from_slice(&output.stdout).expect("sgemm JSON");
            peak_gflops.push((threads, value["gflops"].as_f64().unwrap_or(f64::NAN)));
            torch_version = value["torch"].as_str().map(str::to_string);
        }
        println!("  sgemm (PyTorch, n = 2048): {peak_gflops:?} GFLOP/s");
    }
    let burn_gflops: Vec<(usize, f64)> = [1, 2].map(|t| (t, burn_gflops(t))).to_vec();
    println!("  sgemm (burn, n = 2048): {burn_gflops:?} GFLOP/s");
    Results {
        rows,
        parallel,
        peak_gflops,
        burn_gflops,
        torch_version,
    }
}

/// FLOPs of one training step, counted analytically: the forward pass of every window of the
/// batch (`Network::flops`: 2 × the multiply-adds of the convolutions, matrix products and LSTM
/// gates; element-wise work is not counted), times 3 for forward + backward (the backward pass
/// costs two forward passes, the gradients of the inputs and of the weights; the first layer's
/// input gradient, which nothing needs, is counted too).
pub fn step_flops(model: &str, preset: &str) -> f64 {
    let spec = spec_of(model, preset, 1);
    let forward = ctin_exp::model::Network::flops(&spec.model, WINDOW).expect("a network") as f64;
    3.0 * forward * BATCH as f64
}

/// The quick mode (`cargo bench --bench suite -- --quick`): each network at the `cpu` preset, 1
/// and 2 threads, one run per side (ours, then PyTorch's) with fewer timed steps, the ratios
/// printed beside the last BENCHMARKS.md's. A check that a change did not slow a network, in a
/// few minutes; the full suite stays the source of BENCHMARKS.md.
pub fn quick(last: &str) -> Vec<(Measurement, Option<Measurement>)> {
    let python = torch_python();
    if python.is_none() {
        println!("quick: no Python with torch (sh tests/bench/reference/setup.sh): ctin-exp alone");
    }
    let last_ratios = crate::machines::training_ratios(last);
    println!(
        "  {:<14} {:>3} {:>10} {:>10} {:>7} {:>9} {:>10} {:>10} {:>7} {:>9}",
        "model",
        "thr",
        "train w/s",
        "torch",
        "ratio",
        "last",
        "infer w/s",
        "torch",
        "ratio",
        "last"
    );
    let mut rows = Vec::new();
    for model in MODELS {
        for threads in [1, 2] {
            let ours = run_one(ours_quick(model, threads));
            let torch = python.as_ref().map(|p| {
                let mut command = torch_command(p, model, "cpu", threads);
                command.arg("--quick");
                run_one(command)
            });
            let ratio =
                |f: fn(&Measurement) -> f64| torch.as_ref().map_or(f64::NAN, |t| f(&ours) / f(t));
            let last = |column: usize| {
                last_ratios
                    .get(&(model.to_string(), "cpu".to_string(), threads))
                    .map_or("—".to_string(), |r| format!("{:.2}", r[column]))
            };
            println!(
                "  {:<14} {:>3} {:>10.1} {:>10.1} {:>7.2} {:>9} {:>10.1} {:>10.1} {:>7.2} {:>9}",
                model,
                threads,
                ours.train_windows_per_s,
                torch.as_ref().map_or(f64::NAN, |t| t.train_windows_per_s),
                ratio(|m| m.train_windows_per_s),
                last(0),
                ours.inference_windows_per_s,
                torch
                    .as_ref()
                    .map_or(f64::NAN, |t| t.inference_windows_per_s),
                ratio(|m| m.inference_windows_per_s),
                last(1),
            );
            rows.push((ours, torch));
        }
    }
    rows
}
