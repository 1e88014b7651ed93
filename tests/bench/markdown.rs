//! BENCHMARKS.md: the suite's tables, the machine they were measured on, and the commands that
//! reproduce them (the file is generated whole; editing it by hand is pointless).

use crate::training::{self, Measurement};
use std::fmt::Write;

#[derive(Default)]
pub struct Bench {
    pub training: Option<training::Results>,
    pub data: Option<serde_json::Value>,
    pub metrics: Option<serde_json::Value>,
    pub scale: Option<serde_json::Value>,
    /// The last `--nightly` measurement (`reports/bench/nightly.json`), rendered last.
    pub nightly: Option<serde_json::Value>,
    pub seconds: f64,
}

/// Evaluation windows of a 10-minute test sequence at 200 Hz, window 200, step 10.
const SEQUENCE_WINDOWS: f64 = ((600 * 200 - 200) / 10 + 1) as f64;

/// The date and time now, in UTC, as the tables' headers give it.
pub fn utc_now() -> String {
    command_line("date", &["-u", "+%Y-%m-%d %H:%M UTC"])
}

fn command_line(program: &str, args: &[&str]) -> String {
    std::process::Command::new(program)
        .args(args)
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

/// The value of `key: value` in a /proc file (`/proc/cpuinfo`, `/proc/self/status`), trimmed.
pub fn proc_field(file: &str, key: &str) -> String {
    std::fs::read_to_string(file)
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_default()
}

/// The version of a crate in Cargo.lock.
fn locked_version(name: &str) -> String {
    let lock = std::fs::read_to_string("Cargo.lock").unwrap_or_default();
    let needle = format!("name = \"{name}\"\nversion = \"");
    lock.find(&needle)
        .map(|i| {
            let rest = &lock[i + needle.len()..];
            rest[..rest.find('"').unwrap_or(0)].to_string()
        })
        .unwrap_or_default()
}

/// The x86-64 instruction sets the kernels care about that this CPU has.
fn instruction_sets() -> String {
    let mut sets = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            sets.push("AVX-512F");
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            sets.push("AVX2");
        }
        if std::arch::is_x86_feature_detected!("fma") {
            sets.push("FMA");
        }
    }
    if sets.is_empty() {
        "none of AVX-512, AVX2, FMA".into()
    } else {
        sets.join(", ")
    }
}

/// Which code ran: the fused kernels' vector path (`CTIN_EXP_SIMD` or the widest), and the
/// micro-kernels gemm (burn's matrix products) picks for itself: AVX-512 where the CPU has
/// AVX-512F (burn is built with `x86-v4`), else AVX2 + FMA, else its scalar ones.
pub fn kernel_paths() -> String {
    let fused = ctin_exp::model::kernels::vector::vector_path().name();
    #[cfg(target_arch = "x86_64")]
    let gemm = if std::arch::is_x86_feature_detected!("avx512f") {
        "avx512"
    } else if std::arch::is_x86_feature_detected!("fma") {
        "avx2"
    } else {
        "scalar"
    };
    #[cfg(not(target_arch = "x86_64"))]
    let gemm = "its own";
    format!("fused kernels {fused}, gemm {gemm}")
}

/// This machine as the "Machine" table names it (its `CPU` and `code paths` rows): what the
/// other machines' tables are told apart by (`machines.rs`).
pub fn this_machine() -> crate::machines::MachineOf {
    crate::machines::MachineOf {
        cpu: proc_field("/proc/cpuinfo", "model name"),
        paths: kernel_paths(),
        date: utc_now(),
    }
}

/// The machine in one line, for the quick mode's output.
pub fn machine_line() -> String {
    let machine = this_machine();
    format!(
        "{}, {} cores, {}; {}",
        machine.cpu,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        instruction_sets(),
        machine.paths
    )
}

pub fn num(value: f64, digits: usize) -> String {
    if value.is_finite() {
        format!("{value:.digits$}")
    } else {
        "—".into()
    }
}

impl Bench {
    pub fn json(&self) -> serde_json::Value {
        let training = self.training.as_ref().map(|t| {
            serde_json::json!({
                "rows": t.rows.iter().map(|(ours, torch)| serde_json::json!({"ours": ours, "torch": torch})).collect::<Vec<_>>(),
                "parallel_2x1": t.parallel.iter().map(|(m, ours, torch)| serde_json::json!({"model": m, "ours": ours, "torch": torch})).collect::<Vec<_>>(),
                "sgemm_gflops_torch": t.peak_gflops,
                "sgemm_gflops_burn": t.burn_gflops,
                "torch": t.torch_version,
            })
        });
        serde_json::json!({
            "training": training, "data": self.data, "metrics": self.metrics, "scale": self.scale,
            "seconds": self.seconds,
        })
    }

    pub fn markdown(&self) -> String {
        let mut md = String::new();
        let date = utc_now();
        let _ = writeln!(md, "# Benchmarks\n");
        let _ = writeln!(
            md,
            "Generated by `cargo bench --bench suite` on {date} ({:.0} s). To reproduce: \
             `sh tests/bench/reference/setup.sh` once (the PyTorch anchor's venv, about 5 GB: \
             PyTorch's wheel brings its CUDA libraries), then `cargo bench --bench suite`. \
             Every figure below was measured in that one run, on this machine, one process at \
             a time (except the two-at-once rows). The machine is shared with other work: two \
             runs of the suite 35 minutes apart, on the same code, differed by up to 40 % \
             (R-ResNet `cpu`, 1 thread: 267 and 378 windows/s), so compare ratios within one \
             run. For that reason each training row runs ctin-exp, PyTorch, PyTorch, ctin-exp \
             and shows each side's mean of its two runs (peak memory: the larger), so that a \
             slower or faster phase of the machine during a row shifts both sides alike.\n",
            self.seconds
        );
        let _ = writeln!(md, "## Machine\n");
        let _ = writeln!(md, "| | |\n|---|---|");
        let machine = this_machine();
        let _ = writeln!(md, "| CPU | {} |", machine.cpu);
        let _ = writeln!(
            md,
            "| cores | {} |",
            std::thread::available_parallelism().map_or(0, |n| n.get())
        );
        let _ = writeln!(
            md,
            "| memory | {} |",
            proc_field("/proc/meminfo", "MemTotal")
        );
        let _ = writeln!(
            md,
            "| kernel | {} |",
            std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .unwrap_or_default()
                .trim()
        );
        let _ = writeln!(md, "| instruction sets | {} |", instruction_sets());
        let _ = writeln!(md, "| code paths | {} |", machine.paths);
        let _ = writeln!(md, "| Rust | {} |", command_line("rustc", &["-V"]));
        let _ = writeln!(
            md,
            "| burn | {} (CPU backend `flex`) |",
            locked_version("burn")
        );
        let torch = self
            .training
            .as_ref()
            .and_then(|t| t.torch_version.clone())
            .unwrap_or_else(|| "not measured (no venv)".into());
        let _ = writeln!(md, "| PyTorch | {torch} (CPU) |\n");

        if let Some(training) = &self.training {
            self.training_tables(&mut md, training);
        }
        if let Some(data) = &self.data {
            let _ = writeln!(
                md,
                "## Data: decode and windowing\n\nOne 10-minute 200 Hz walk written in each format, then loaded and validated (decode), rotated into the navigation frame (rotate), and cut into every training window of one epoch (window 200, step 10) as model batches; median of 5, ms.\n"
            );
            let _ = writeln!(
                md,
                "| format | file MiB | decode | rotate | epoch windows | total |\n|---|---|---|---|---|---|"
            );
            for row in data["formats"].as_array().into_iter().flatten() {
                let f = |k: &str| row[k].as_f64().unwrap_or(f64::NAN);
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} |",
                    row["format"].as_str().unwrap_or(""),
                    num(f("file_bytes") / 1048576.0, 1),
                    num(f("decode_ms"), 1),
                    num(f("rotate_ms"), 1),
                    num(f("epoch_windows_ms"), 1),
                    num(f("total_ms"), 1)
                );
            }
            let _ = writeln!(md);
        }
        if let Some(metrics) = &self.metrics {
            let _ = writeln!(
                md,
                "## Metrics\n\nATE, T-RTE (60 s), D-RTE (1 m), PDE and velocity MSE of one 1-hour trajectory at 200 Hz ({} samples): **{} ms** (median of 5).\n",
                metrics["samples"],
                num(metrics["ms"].as_f64().unwrap_or(f64::NAN), 1)
            );
        }
        if let Some(scale) = &self.scale {
            let f = |k: &str| scale[k].as_f64().unwrap_or(f64::NAN);
            let _ = writeln!(
                md,
                "## Planning, sweeping and reporting at scale\n\nA grid of {} runs ({} models × {} learning rates × {} seeds), in this process: plan **{} s**; a sweep with the mock executor (lock, execute, commit every result) **{} s**; the rerun that finds every result and skips it **{} s**; the report of all of it ({} rows: every table, bootstrap interval, figure and export) **{} s**.\n",
                scale["runs"],
                scale["models"],
                scale["learning_rates"],
                scale["seeds"],
                num(f("plan_s"), 2),
                num(f("mock_sweep_s"), 2),
                num(f("rerun_s"), 2),
                scale["report_rows"],
                num(f("report_s"), 2)
            );
        }
        match &self.nightly {
            Some(nightly) => {
                // The estimate with this run's ratios (none without its training section).
                let ratios = self
                    .training
                    .as_ref()
                    .map(|t| crate::nightly::ratios_of(&t.parallel))
                    .unwrap_or_default();
                md.push_str(&crate::nightly::section(nightly, &ratios));
            }
            None => {
                let _ = writeln!(
                    md,
                    "{}\n\nNot measured on this machine yet: `cargo bench --bench suite -- --nightly` (about an hour on 2 cores). Another machine's figure, where one was measured, is in its tables in `reports/benchmarks/`.\n",
                    crate::nightly::HEADING
                );
            }
        }
        md
    }

    fn training_tables(&self, md: &mut String, training: &training::Results) {
        let rate = |rates: &[(usize, f64)], threads: usize| {
            rates
                .iter()
                .find(|(t, _)| *t == threads)
                .map_or(f64::NAN, |(_, g)| *g)
        };
        let peak = |threads: usize| rate(&training.peak_gflops, threads);
        let burn_peak = |threads: usize| rate(&training.burn_gflops, threads);
        let torch_of =
            |t: &Option<Measurement>, f: fn(&Measurement) -> f64| t.as_ref().map_or(f64::NAN, f);
        let _ = writeln!(
            md,
            "## Training throughput\n\nWindows per second of one training step: a random batch of {} windows of {} × 6 made for the step, the forward pass with dropout, MSE, the backward pass, Adam with weight decay; ctin-exp (burn) beside PyTorch running the same architecture at the same widths (`tests/bench/reference/models.py`; the parameter counts show they match). Ratio = ctin-exp / PyTorch; above 1 is faster. GFLOP per step counts the convolutions', matrix products' and LSTM gates' multiply-adds × 2, analytically, × 3 for the backward pass, × the batch (element-wise work is not counted). The last two columns are ctin-exp's achieved rate against the sgemm rate of n = 2048 products at the same threads: MKL's (PyTorch; {} / {} GFLOP/s at 1 / 2 threads), the machine's practical peak, and burn's own ({} / {} GFLOP/s).\n",
            training::BATCH,
            training::WINDOW,
            num(peak(1), 0),
            num(peak(2), 0),
            num(burn_peak(1), 0),
            num(burn_peak(2), 0)
        );
        let _ = writeln!(
            md,
            "| model | preset | threads | parameters (ours / PyTorch) | ctin-exp | PyTorch | ratio | GFLOP per step | ctin-exp GFLOP/s | of MKL sgemm | of burn sgemm |\n|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for (ours, torch) in &training.rows {
            let torch_train = torch_of(torch, |m| m.train_windows_per_s);
            let step_gflop = training::step_flops(&ours.model, &ours.preset) / 1e9;
            let achieved = step_gflop * ours.train_windows_per_s / training::BATCH as f64;
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} / {} | {} | {} | **{}** | {} | {} | {} % | {} % |",
                ours.model,
                ours.preset,
                ours.threads,
                ours.params,
                torch
                    .as_ref()
                    .map_or("—".to_string(), |t| t.params.to_string()),
                num(ours.train_windows_per_s, 1),
                num(torch_train, 1),
                num(ours.train_windows_per_s / torch_train, 2),
                num(step_gflop, 1),
                num(achieved, 1),
                num(100.0 * achieved / peak(ours.threads), 1),
                num(100.0 * achieved / burn_peak(ours.threads), 1)
            );
        }
        let _ = writeln!(
            md,
            "\n## Inference\n\nWindows per second of the evaluation's forward pass (batches of 256), and what that makes of one 10-minute test sequence at the evaluation step of 10 ({} windows).\n",
            SEQUENCE_WINDOWS
        );
        let _ = writeln!(
            md,
            "| model | preset | threads | ctin-exp windows/s | PyTorch windows/s | ratio | ctin-exp ms per sequence | PyTorch ms per sequence |\n|---|---|---|---|---|---|---|---|"
        );
        for (ours, torch) in &training.rows {
            let torch_infer = torch_of(torch, |m| m.inference_windows_per_s);
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                ours.model,
                ours.preset,
                ours.threads,
                num(ours.inference_windows_per_s, 1),
                num(torch_infer, 1),
                num(ours.inference_windows_per_s / torch_infer, 2),
                num(1e3 * SEQUENCE_WINDOWS / ours.inference_windows_per_s, 0),
                num(1e3 * SEQUENCE_WINDOWS / torch_infer, 0)
            );
        }
        let _ = writeln!(
            md,
            "\n## Peak memory\n\nPeak resident memory (VmHWM / ru_maxrss) of the process that measured the set-up above, and its growth from before the network was built: the network, its optimizer state, a training batch's activations and gradients, and an inference batch. PyTorch's peak includes its libraries (about 700 MiB with the CUDA wheel), so the growth is the comparable figure.\n"
        );
        let _ = writeln!(
            md,
            "| model | preset | threads | ctin-exp peak MiB | growth | PyTorch peak MiB | growth |\n|---|---|---|---|---|---|---|"
        );
        for (ours, torch) in &training.rows {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} |",
                ours.model,
                ours.preset,
                ours.threads,
                num(ours.peak_rss_mib, 0),
                num(ours.peak_rss_mib - ours.baseline_rss_mib, 0),
                num(torch_of(torch, |m| m.peak_rss_mib), 0),
                num(torch_of(torch, |m| m.peak_rss_mib - m.baseline_rss_mib), 0)
            );
        }
        let _ = writeln!(
            md,
            "\n## Sweep throughput on {} cores\n\nTraining windows per second of the whole machine at the `cpu` preset: one run with 2 threads, against two 1-thread runs started together (their sum; the mean of two such pairs, in the order ctin-exp, PyTorch, PyTorch, ctin-exp). A sweep runs cores / threads-per-run runs at once, and ctin-exp's default is `threads: 1`, i.e. the 2 × 1 column on 2 cores. The ratio compares ctin-exp's better set-up with PyTorch's better one.\n",
            std::thread::available_parallelism().map_or(0, |n| n.get())
        );
        let _ = writeln!(
            md,
            "| model | ctin-exp 1 × 2 threads | ctin-exp 2 × 1 thread | PyTorch 1 × 2 threads | PyTorch 2 × 1 thread | ratio |\n|---|---|---|---|---|---|"
        );
        for (model, ours_2x1, torch_2x1) in &training.parallel {
            let single = |threads: usize, torch: bool| {
                training
                    .rows
                    .iter()
                    .find(|(o, _)| o.model == *model && o.preset == "cpu" && o.threads == threads)
                    .map_or(f64::NAN, |(o, t)| {
                        if torch {
                            torch_of(t, |m| m.train_windows_per_s)
                        } else {
                            o.train_windows_per_s
                        }
                    })
            };
            let ours_best = single(2, false).max(*ours_2x1);
            let torch_2x1 = torch_2x1.unwrap_or(f64::NAN);
            let torch_best = single(2, true).max(torch_2x1);
            let _ = writeln!(
                md,
                "| {model} | {} | {} | {} | {} | **{}** |",
                num(single(2, false), 1),
                num(*ours_2x1, 1),
                num(single(2, true), 1),
                num(torch_2x1, 1),
                num(ours_best / torch_best, 2)
            );
        }
        let _ = writeln!(md);
        goals(md, training);
    }
}

/// The sweep ratio of `model` (ctin-exp's better set-up on the cores against PyTorch's), as the
/// sweep table computes it.
fn sweep_ratio(training: &training::Results, model: &str) -> f64 {
    let (_, ours_2x1, torch_2x1) = match training.parallel.iter().find(|(m, _, _)| m == model) {
        Some(row) => row,
        None => return f64::NAN,
    };
    let two_threads = training
        .rows
        .iter()
        .find(|(o, _)| o.model == model && o.preset == "cpu" && o.threads == 2);
    let ours = two_threads.map_or(f64::NAN, |(o, _)| o.train_windows_per_s);
    let torch = two_threads
        .and_then(|(_, t)| t.as_ref())
        .map_or(f64::NAN, |t| t.train_windows_per_s);
    ours.max(*ours_2x1) / torch.max(torch_2x1.unwrap_or(f64::NAN))
}

/// The performance goals (issue 25) against this run's figures: each met, or missed by how much.
fn goals(md: &mut String, training: &training::Results) {
    const RATIO: f64 = 1.5;
    let _ = writeln!(
        md,
        "## Goals

The performance goals (issue 25), from the tables above. A ratio goal missed says by how much: (goal − measured) / goal.
"
    );
    let _ = writeln!(
        md,
        "| goal | met | missed |
|---|---|---|"
    );
    let mut ratio_goal = |what: &str, cases: Vec<(String, f64)>| {
        // A ratio that could not be measured (NaN) counts as missed.
        let reached = |r: f64| r >= RATIO;
        let met = cases.iter().filter(|(_, r)| reached(*r)).count();
        let missed: Vec<String> = cases
            .iter()
            .filter(|(_, r)| !reached(*r))
            .map(|(case, r)| {
                // Whole percents, but a shortfall under one percent keeps a decimal (a 1.49
                // would read "−0 %").
                let shortfall = 100.0 * (RATIO - r) / RATIO;
                let digits = if shortfall < 1.0 { 1 } else { 0 };
                format!("{case} {} (−{} %)", num(*r, 2), num(shortfall, digits))
            })
            .collect();
        let _ = writeln!(
            md,
            "| {what} ≥ {RATIO}× PyTorch | {met} of {} | {} |",
            cases.len(),
            if missed.is_empty() {
                "—".to_string()
            } else {
                missed.join("; ")
            }
        );
    };
    let per_row = |f: fn(&Measurement) -> f64| -> Vec<(String, f64)> {
        training
            .rows
            .iter()
            .map(|(ours, torch)| {
                let ratio = torch.as_ref().map_or(f64::NAN, |t| f(ours) / f(t));
                (
                    format!("{} {} {} thr", ours.model, ours.preset, ours.threads),
                    ratio,
                )
            })
            .collect()
    };
    ratio_goal("training", per_row(|m| m.train_windows_per_s));
    ratio_goal("inference", per_row(|m| m.inference_windows_per_s));
    let models: Vec<String> = training
        .parallel
        .iter()
        .map(|(m, _, _)| m.clone())
        .collect();
    ratio_goal(
        "sweep on the cores",
        models
            .iter()
            .map(|m| (m.clone(), sweep_ratio(training, m)))
            .collect(),
    );
    let ctin = |threads: usize| {
        training
            .rows
            .iter()
            .find(|(o, _)| o.model == "ctin" && o.preset == "paper" && o.threads == threads)
            .map(|(o, _)| o)
    };
    if let (Some(one), Some(two)) = (ctin(1), ctin(2)) {
        let step_gflop = training::step_flops("ctin", "paper") / 1e9;
        let achieved = step_gflop * two.train_windows_per_s / training::BATCH as f64;
        let peak = training
            .peak_gflops
            .iter()
            .find(|(t, _)| *t == 2)
            .map_or(f64::NAN, |(_, g)| *g);
        let share = 100.0 * achieved / peak;
        let scaling = two.train_windows_per_s / one.train_windows_per_s;
        let verdict = |met: bool, text: String| {
            if met {
                ("yes".to_string(), "—".to_string())
            } else {
                ("no".to_string(), text)
            }
        };
        let (met, missed) = verdict(share >= 40.0, format!("{} % of MKL's sgemm", num(share, 1)));
        let _ = writeln!(
            md,
            "| CTIN `paper`, 2 threads ≥ 40 % of the machine's sgemm rate | {met} ({} %) | {missed} |",
            num(share, 1)
        );
        let (met, missed) = verdict(
            scaling >= 1.7,
            format!("{}× its 1-thread rate", num(scaling, 2)),
        );
        let _ = writeln!(
            md,
            "| CTIN `paper`, 2 threads ≥ 1.7× its 1-thread rate | {met} ({}×) | {missed} |",
            num(scaling, 2)
        );
    }
    let _ = writeln!(md);
}
