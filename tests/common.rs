//! Helpers shared by the test modules.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Writes `text` to `dir/name` and returns the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write test file");
    path
}

/// Runs the `ctin-exp` binary in `cwd`, its dataset cache in the system's temporary folder (never
/// the user's own cache).
pub fn ctin_exp(cwd: &Path, args: &[&str]) -> Output {
    ctin_exp_command(cwd, args).output().expect("run ctin-exp")
}

pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

pub fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// A grid that trains in seconds: tiny model, short walks, few epochs.
pub const TINY_GRID: &str = "\
name: tiny
description: smallest real training
base:
  dataset: { subjects: 3, seen_subjects: 2, sequences_per_subject: 4, duration_s: 30.0 }
  preprocess: { train_step: 20, eval_step: 50 }
  model: { preset: tiny }
  train: { epochs: 4, batch_size: 32, patience: 2 }
axes:
  model.name: [r_resnet, r_tcn]
seeds: [1]
";

/// The `ctin-exp` command [`ctin_exp`] runs, to spawn and signal it.
pub fn ctin_exp_command(cwd: &Path, args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_ctin-exp"));
    command
        .args(args)
        .env(
            "XDG_CACHE_HOME",
            std::env::temp_dir().join("ctin-exp-tests"),
        )
        .current_dir(cwd);
    command
}

/// Every variant serde knows of enum `T`, read off its refusal of an unknown name
/// ("unknown variant `x`, expected one of `a`, `b`, …"), so no list is kept by hand.
pub fn serde_variants<T: serde::de::DeserializeOwned + std::fmt::Debug>() -> Vec<String> {
    let refused = serde_json::from_value::<T>("no such variant".into()).unwrap_err();
    let text = refused.to_string();
    let listed = text.split_once("expected").expect("a list of variants").1;
    listed
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// The report of the committed TUM-VI fixture results (`tests/fixtures/tumvi-claims`), rendered
/// without timings into a fresh folder.
pub fn render_fixture_report() -> tempfile::TempDir {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let store = ctin_exp::store::ResultsDir::new(repo.join("tests/fixtures/tumvi-claims"));
    let out = tempfile::tempdir().unwrap();
    let options = ctin_exp::report::ReportOptions {
        without_timings: true,
        ..Default::default()
    };
    ctin_exp::report::render_report(&store, out.path(), &options).unwrap();
    out
}

/// Velocity errors drawn from N(0, diag σ²), one per sample of `sigma` (per-axis σ): what a
/// calibrated uncertainty head's errors look like, for the calibration tests.
pub fn gaussian_errors(sigma: &[[f64; 2]], rng: &mut impl rand::Rng) -> Vec<[f64; 2]> {
    use rand_distr::{Distribution, StandardNormal};
    sigma
        .iter()
        .map(|s| {
            let z: [f64; 2] = [StandardNormal.sample(rng), StandardNormal.sample(rng)];
            [s[0] * z[0], s[1] * z[1]]
        })
        .collect()
}
