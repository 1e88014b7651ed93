//! The broken-input corpus (`tests/corpus/`): one case per failure class, each with the exact
//! message a user must see.
//!
//! - `tests/corpus/data/<class>/data/` is a dataset folder; `ctin-exp data inspect data` in the
//!   case folder must exit 2 and print `expected.txt` (its `FAILED` lines, then its error).
//! - `tests/corpus/grids/<class>.yaml`: `ctin-exp plan <class>.yaml` must exit 2 and print
//!   `<class>.expected`.
//!
//! `CTIN_EXP_BLESS=1 cargo test corpus::` rewrites the data cases from their generators and
//! every expected message from what the binary prints now (review the diff before committing).

use crate::common::{ctin_exp, stderr, stdout};
use crate::fuzz::checks::{copy_tumvi_head, short_walk};
use ctin_exp::data::{oxiod, ridi, ronin};
use std::path::{Path, PathBuf};

fn corpus() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/corpus")
}

fn blessing() -> bool {
    std::env::var("CTIN_EXP_BLESS").is_ok_and(|v| v == "1")
}

const INFO: &str = r#"{"imu_init_gyro_bias": [0, 0, 0], "imu_acce_bias": [0, 0, 0], "imu_acce_scale": [1, 1, 1], "start_frame": 0}"#;

/// Edits line `n` (0-based) of a text file.
fn edit_line(file: &Path, n: usize, edit: impl Fn(&str) -> String) {
    let text = std::fs::read_to_string(file).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[n] = edit(&lines[n]);
    std::fs::write(file, lines.join("\n") + "\n").unwrap();
}

/// Replaces CSV column `column` of line `n`.
fn set_cell(file: &Path, n: usize, column: usize, value: &str) {
    edit_line(file, n, |line| {
        let mut cells: Vec<&str> = line.split(',').collect();
        cells[column] = value;
        cells.join(",")
    });
}

fn ridi_case(data: &Path, edit: impl Fn(&Path)) {
    let folder = data.join("s1_body");
    ridi::write(&folder, &short_walk()).unwrap();
    edit(&ridi::data_file(&folder));
}

fn ronin_case(data: &Path, edit: impl Fn(&Path)) {
    let folder = data.join("a001_1");
    ronin::write(&folder, &short_walk()).unwrap();
    std::fs::write(folder.join("info.json"), INFO).unwrap();
    edit(&folder);
}

/// The first seconds of a real TUM-VI recording in the ASL layout (long enough for one
/// 20 s segment, the minimum `data inspect` keeps).
fn asl_case(data: &Path, edit: impl Fn(&Path, &Path)) {
    let (imu, truth) = copy_tumvi_head(&data.join("dataset-room1_512_16"), 4600, 2800);
    edit(&imu, &truth);
}

/// Random bytes, the same on every blessing.
fn garbage(len: usize) -> Vec<u8> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    (0..len).map(|_| rng.random()).collect()
}

/// Writes a broken dataset under the folder it is given.
type WriteCase = Box<dyn Fn(&Path)>;

/// The data cases: name, and how to write the broken dataset under `data/`.
fn data_cases() -> Vec<(&'static str, WriteCase)> {
    vec![
        (
            "truncated-hdf5",
            Box::new(|d| {
                ronin_case(d, |f| {
                    let file = f.join("data.hdf5");
                    let bytes = std::fs::read(&file).unwrap();
                    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
                })
            }),
        ),
        (
            "truncated-csv",
            Box::new(|d| {
                ridi_case(d, |f| {
                    let text = std::fs::read_to_string(f).unwrap();
                    std::fs::write(f, &text[..text.len() * 2 / 3]).unwrap();
                })
            }),
        ),
        (
            "nan",
            Box::new(|d| ridi_case(d, |f| set_cell(f, 120, 5, "NaN"))),
        ),
        (
            "inf",
            Box::new(|d| asl_case(d, |imu, _| set_cell(imu, 300, 2, "inf"))),
        ),
        (
            "wrong-units",
            Box::new(|d| {
                let mut w = short_walk();
                w.acc.iter_mut().for_each(|a| *a /= 9.80665);
                let folder = d.join("s1_body");
                ridi::write(&folder, &w).unwrap();
            }),
        ),
        (
            "non-monotonic-timestamps",
            Box::new(|d| {
                asl_case(d, |imu, _| {
                    let text = std::fs::read_to_string(imu).unwrap();
                    let mut lines: Vec<&str> = text.lines().collect();
                    lines.swap(500, 501);
                    std::fs::write(imu, lines.join("\n") + "\n").unwrap();
                })
            }),
        ),
        (
            "wrong-quaternion-order",
            Box::new(|d| {
                // Written x, y, z, w where RoNIN's files store w, x, y, z.
                let mut w = short_walk();
                let reorder = |q: &nalgebra::UnitQuaternion<f64>| {
                    nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                        q.i, q.j, q.k, q.w,
                    ))
                };
                w.orientation_truth = w.orientation_truth.iter().map(reorder).collect();
                w.orientation_device = w
                    .orientation_device
                    .as_ref()
                    .map(|d| d.iter().map(reorder).collect());
                let folder = d.join("a001_1");
                ronin::write(&folder, &w).unwrap();
                std::fs::write(folder.join("info.json"), INFO).unwrap();
            }),
        ),
        (
            "empty",
            Box::new(|d| ridi_case(d, |f| std::fs::write(f, "").unwrap())),
        ),
        (
            "binary-garbage",
            Box::new(|d| {
                ronin_case(d, |f| {
                    std::fs::write(f.join("data.hdf5"), garbage(4096)).unwrap()
                })
            }),
        ),
        (
            "huge-values",
            Box::new(|d| ridi_case(d, |f| set_cell(f, 200, 6, "1e300"))),
        ),
        (
            "mismatched-lengths",
            Box::new(|d| {
                let folder = d.join("handheld/data1");
                oxiod::write(&folder, &short_walk()).unwrap();
                let vi = folder.join("syn/vi1.csv");
                let text = std::fs::read_to_string(&vi).unwrap();
                let kept: Vec<&str> = text.lines().take(250).collect();
                std::fs::write(&vi, kept.join("\n") + "\n").unwrap();
            }),
        ),
        (
            "malformed-info-json",
            Box::new(|d| {
                ronin_case(d, |f| {
                    std::fs::write(f.join("info.json"), r#"{"imu_init_gyro_bias": [0, 0]}"#)
                        .unwrap()
                })
            }),
        ),
    ]
}

/// What `data inspect` told the user: its FAILED lines, then its error.
fn inspect(case: &Path) -> (Option<i32>, String) {
    let output = ctin_exp(case, &["data", "inspect", "data"]);
    let failed: Vec<String> = stdout(&output)
        .lines()
        .filter(|l| l.contains("FAILED"))
        .map(|l| l.trim().to_string())
        .collect();
    let told = format!(
        "{}{}",
        failed.iter().map(|l| format!("{l}\n")).collect::<String>(),
        stderr(&output)
    );
    (output.status.code(), told)
}

#[test]
fn every_broken_dataset_in_the_corpus_is_refused_with_its_exact_message() {
    let root = corpus().join("data");
    let cases = data_cases();
    if blessing() {
        for (name, write) in &cases {
            let data = root.join(name).join("data");
            let _ = std::fs::remove_dir_all(&data);
            std::fs::create_dir_all(&data).unwrap();
            write(&data);
        }
    }
    let on_disk = std::fs::read_dir(&root).unwrap().count();
    assert_eq!(
        on_disk,
        cases.len(),
        "one folder per case in {}",
        root.display()
    );
    for (name, _) in &cases {
        let case = root.join(name);
        let (code, told) = inspect(&case);
        let expected = case.join("expected.txt");
        if blessing() {
            std::fs::write(&expected, &told).unwrap();
        }
        assert_eq!(code, Some(2), "{name}: {told}");
        assert_eq!(told, std::fs::read_to_string(&expected).unwrap(), "{name}");
    }
}

#[test]
fn every_broken_grid_in_the_corpus_is_refused_with_its_exact_message() {
    let root = corpus().join("grids");
    let mut cases: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    cases.sort();
    assert!(cases.len() >= 10, "{cases:?}");
    for case in cases {
        let name = case.file_name().unwrap().to_str().unwrap();
        let started = std::time::Instant::now();
        let output = ctin_exp(&root, &["plan", "--no-estimate", name]);
        let took = started.elapsed();
        let told = stderr(&output);
        let expected = case.with_extension("expected");
        if blessing() {
            std::fs::write(&expected, &told).unwrap();
        }
        assert_eq!(output.status.code(), Some(2), "{name}: {told}");
        assert_eq!(told, std::fs::read_to_string(&expected).unwrap(), "{name}");
        // A process start and a refusal: 10–25 ms measured (deep-nesting.yaml too, since the
        // nesting check reads it in linear time; it took 1–2 s before); 5 s is a hang guard.
        assert!(took.as_secs() < 5, "{name} took {took:?} to refuse");
    }
}
