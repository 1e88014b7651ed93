//! The fuzz targets: one per entry point, each with valid seeds (real TUM-VI files where the
//! format has them, files our own writers produce otherwise) and the tokens of its format.
//!
//! Every target checks, beyond "no panic": an error names a file of the input it was given (a
//! dataset error a file inside the recording; a grid error its file, with a position inside that
//! file), and whatever loads is usable (a plan serialises and reads back, a dataset passed the
//! loader's own validation).

use super::checks::{
    Verdict, copy_tumvi_head, data_verdict, plan_verdict, reseal, short_walk, spec_verdict,
    unsealed,
};
use super::{Target, check, repo};
use crate::common::{ctin_exp, stderr};
use ctin_exp::data::{asl, cache, idol, oxiod, ridi, ronin};
use ctin_exp::spec::Grid;
use ctin_exp::store::ResultsDir;
use std::path::{Path, PathBuf};

fn shared_datasets() -> PathBuf {
    repo().join("../shared/datasets")
}

/// A target that writes each input over `file` (inside `folder`) and calls `load`.
fn file_target(
    name: &'static str,
    folder: tempfile::TempDir,
    file: PathBuf,
    seeds: Vec<Vec<u8>>,
    dictionary: &'static [&'static str],
    mut load: impl FnMut(&Path) -> Verdict + 'static,
) -> Target {
    Target {
        name,
        seeds,
        dictionary,
        run: Box::new(move |input| {
            std::fs::write(&file, input).expect("write the fuzz input");
            load(folder.path())
        }),
    }
}

const CSV_TOKENS: &[&str] = &[
    ",",
    "\n",
    "\r\n",
    "#",
    "# timestamp",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-",
    ".",
    "e",
    "\"",
    ",,",
    "\u{feff}",
    "0,0,0,0,0,0,0",
    "\n\n",
    " ",
];

const YAML_TOKENS: &[&str] = &[
    "name: ",
    "base:",
    "axes:",
    "seeds: ",
    "zip:",
    "exclude:",
    "include:",
    "extends: ",
    "presets:",
    "preset: ",
    "roots:",
    "policy:",
    "description: ",
    "model.name: ",
    "model:",
    "train:",
    "dataset:",
    "preprocess:",
    "loss:",
    "&a ",
    "*a",
    "<<: *a",
    "[",
    "]",
    "{",
    "}",
    "- ",
    ": ",
    "\n  ",
    "\n    ",
    "!!str ",
    "!!binary ",
    "!!map ",
    "'",
    "\"",
    "? ",
    "|\n",
    ">\n",
    "# ",
    ".nan",
    ".inf",
    "-.inf",
    "~",
    "null",
    "true",
    "0x7fffffffffffffff",
    "ctin",
    "r_resnet",
    "r_lstm",
    "ridi",
    "synthetic",
    "ronin",
    "extends: quick.yaml",
    "extends: fuzz.yaml",
    "extends: /dev/zero",
    "../",
    "%YAML 1.2\n",
    "---\n",
    "...\n",
    "\t",
    "epochs: ",
    "lr: ",
    "window: ",
    "batch_size: ",
    "subjects: ",
    "format: ",
    "root: ",
    "cpu",
    "paper",
    "tiny",
];

/// A YAML "billion laughs": nine levels of nine aliases (10⁹ nodes if expanded).
pub fn billion_laughs() -> String {
    let mut text = String::from("a0: &a0 [\"lol\"]\n");
    for level in 1..10 {
        let previous = format!("*a{}", level - 1);
        let row = vec![previous; 9].join(", ");
        text.push_str(&format!("a{level}: &a{level} [{row}]\n"));
    }
    text.push_str("name: laughs\nbase: *a9\n");
    text
}

fn grid_target() -> Target {
    let folder = tempfile::tempdir().unwrap();
    let mut seeds = Vec::new();
    for entry in std::fs::read_dir(repo().join("experiments")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            std::fs::copy(&path, folder.path().join(path.file_name().unwrap())).unwrap();
            seeds.push(std::fs::read(&path).unwrap());
        }
    }
    seeds.push(crate::common::TINY_GRID.as_bytes().to_vec());
    seeds.push(billion_laughs().into_bytes());
    seeds.push(b"name: n\nbase: &b { model: { name: r_tcn } }\naxes: { seeds: [1] }\n".to_vec());
    let file = folder.path().join("fuzz.yaml");
    Target {
        name: "grid",
        seeds,
        dictionary: YAML_TOKENS,
        run: Box::new(move |input| {
            let _keep = &folder;
            std::fs::write(&file, input).expect("write the fuzz input");
            let grid = match Grid::load(&file) {
                Ok(grid) => grid,
                Err(e) => return spec_verdict(&e),
            };
            plan_verdict(&grid)
        }),
    }
}

fn overrides_target() -> Target {
    let base = Grid::load(&repo().join("experiments/quick.yaml")).unwrap();
    Target {
        name: "overrides",
        seeds: [
            "model.name=ctin,r_resnet\nseeds=1,2",
            "train.lr=1e-3\npreset=paper",
            "roots.synthetic=/tmp\ndataset.duration_s=10",
            "train.epochs=3\nloss.name=ivl_cnl",
            "model.name=r_lstm\nmodel.preset=cpu",
        ]
        .iter()
        .map(|s| s.as_bytes().to_vec())
        .collect(),
        dictionary: &[
            "=", ",", ".", "model.", "train.", "dataset.", "seeds", "preset", "roots.", "+", "~",
            "[", "]", "{", "}", "'", "\"", "null", "\n", "=,", "..", "axes.", "base.", ".nan",
            "-1", "1e400", "r_tcn", "ctin", "paper",
        ],
        run: Box::new(move |input| {
            let overrides: Vec<String> = String::from_utf8_lossy(input)
                .split('\n')
                .map(str::to_string)
                .collect();
            let mut grid = base.clone();
            match grid.apply_overrides(&overrides) {
                Err(e) if e.to_string().trim().is_empty() => Err("an empty error".into()),
                Err(e) => Ok(e.message),
                Ok(()) => plan_verdict(&grid),
            }
        }),
    }
}

fn ronin_folder() -> (tempfile::TempDir, PathBuf) {
    let folder = tempfile::tempdir().unwrap();
    let recording = folder.path().join("seq");
    ronin::write(&recording, &short_walk()).unwrap();
    std::fs::write(
        recording.join("info.json"),
        r#"{"imu_init_gyro_bias": [0, 0, 0], "imu_acce_bias": [0, 0, 0], "imu_acce_scale": [1, 1, 1], "start_frame": 0, "device": "synthetic"}"#,
    )
    .unwrap();
    (folder, recording)
}

fn ronin_target(file_name: &'static str) -> Target {
    let (folder, recording) = ronin_folder();
    let file = recording.join(file_name);
    let real = shared_datasets()
        .join("tumvi-room-ronin/tumvi_room1_seg0")
        .join(file_name);
    let seeds = vec![std::fs::read(&file).unwrap(), std::fs::read(real).unwrap()];
    let (name, dictionary) = if file_name == "info.json" {
        ("ronin_info_json", JSON_TOKENS)
    } else {
        ("ronin_hdf5", HDF5_TOKENS)
    };
    file_target(name, folder, file, seeds, dictionary, move |root| {
        data_verdict(ronin::load(&recording, "seq", "s"), root)
    })
}

/// The first seconds of a real TUM-VI recording in the ASL layout.
fn asl_target(part: &'static str) -> Target {
    let folder = tempfile::tempdir().unwrap();
    let recording = folder.path().join("dataset-room1_512_16");
    let (imu_file, truth_file) = copy_tumvi_head(&recording, 1200, 700);
    let imu = std::fs::read_to_string(&imu_file).unwrap();
    let truth = std::fs::read_to_string(&truth_file).unwrap();
    let (name, file, seed) = match part {
        "imu" => ("asl_imu_csv", imu_file, imu),
        _ => ("asl_truth_csv", truth_file, truth),
    };
    let rules = asl::SegmentRules {
        max_gap_s: 0.1,
        min_segment_s: 1.0,
    };
    file_target(
        name,
        folder,
        file,
        vec![seed.into_bytes()],
        CSV_TOKENS,
        move |root| data_verdict(asl::load(&recording, "room1", "room1", rules), root),
    )
}

fn ridi_target() -> Target {
    let folder = tempfile::tempdir().unwrap();
    let recording = folder.path().join("seq_body");
    ridi::write(&recording, &short_walk()).unwrap();
    let file = ridi::data_file(&recording);
    let seeds = vec![std::fs::read(&file).unwrap()];
    file_target("ridi_csv", folder, file, seeds, CSV_TOKENS, move |root| {
        data_verdict(ridi::load(&recording, "seq_body", "s"), root)
    })
}

fn oxiod_target(file_name: &'static str) -> Target {
    let folder = tempfile::tempdir().unwrap();
    let recording = folder.path().join("handheld/data1");
    oxiod::write(&recording, &short_walk()).unwrap();
    let imu_file = recording.join("syn/imu1.csv");
    let file = recording.join("syn").join(file_name);
    let seeds = vec![std::fs::read(&file).unwrap()];
    let name = if file_name == "imu1.csv" {
        "oxiod_imu_csv"
    } else {
        "oxiod_vicon_csv"
    };
    file_target(name, folder, file, seeds, CSV_TOKENS, move |root| {
        data_verdict(
            oxiod::load(&imu_file, "handheld-data1_imu1", "s", "handheld"),
            root,
        )
    })
}

fn idol_target() -> Target {
    let folder = tempfile::tempdir().unwrap();
    let file = folder.path().join("building1/known/walk1.feather");
    let tilt = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.1);
    idol::write(&file, &short_walk(), tilt).unwrap();
    let seeds = vec![std::fs::read(&file).unwrap()];
    let loaded = file.clone();
    file_target(
        "idol_feather",
        folder,
        file,
        seeds,
        &[
            "ARROW1",
            "ARROW1\0\0",
            "\u{ff}\u{ff}\u{ff}\u{ff}",
            "timestamp",
            "orientW",
            "processedPosX",
        ],
        move |root| {
            data_verdict(
                idol::load(&loaded, "building1-known-walk1", "building1"),
                root,
            )
        },
    )
}

/// The tiny R-ResNet of the test grid, its run id, and a checkpoint of its initial weights.
fn tiny_checkpoint() -> (ctin_exp::model::Network, ctin_exp::plan::RunId, Vec<u8>) {
    use ctin_exp::train::checkpoint::{Checkpoint, Progress};
    let grid = Grid::parse(Path::new("t.yaml"), crate::common::TINY_GRID.into()).unwrap();
    let plan = ctin_exp::plan::expand(&grid).unwrap();
    let run = &plan.runs[0];
    let network = ctin_exp::model::init_network(&run.spec, &burn::tensor::Device::flex()).unwrap();
    let weights = ctin_exp::model::network_bytes(&network).unwrap();
    let checkpoint = Checkpoint {
        progress: Progress {
            run_id: run.id.0.clone(),
            epochs_done: 1,
            batches_done: 0,
            partial_loss_sum: 0.0,
            partial_windows: 0,
            stopper: ctin_exp::train::EarlyStopping::new(2, 0.0),
            schedule: ctin_exp::train::schedule::LrSchedule::new(&run.spec.train),
            best_epoch: Some(1),
            best_val_loss: Some(0.5),
            train_seconds: 1.0,
            sections: [0; 3],
        },
        weights: weights.clone(),
        optimizer: Vec::new(),
        best_weights: weights,
    };
    (network, run.id.clone(), checkpoint.encode())
}

/// Checkpoints as resume reads them: the newest readable one (decoded, weights loaded into the
/// network), the others passed over with a note.
fn checkpoint_target(resealed: bool) -> Target {
    use ctin_exp::model::load_network;
    use ctin_exp::train::checkpoint::load_latest;
    let (network, id, bytes) = tiny_checkpoint();
    let folder = tempfile::tempdir().unwrap();
    let store = ResultsDir::new(folder.path());
    std::fs::create_dir_all(store.run_dir(&id)).unwrap();
    let file = store.checkpoint_path(&id);
    let name = if resealed {
        "checkpoint_contents"
    } else {
        "checkpoint_file"
    };
    let seed = if resealed { unsealed(&bytes) } else { bytes };
    Target {
        name,
        seeds: vec![seed],
        dictionary: &[
            "CTINCKPT",
            "\"epochs_done\":",
            "\"sections\":[",
            "null",
            "1e999",
            "-1",
        ],
        run: Box::new(move |input| {
            let _keep = &folder;
            let bytes = if resealed {
                reseal(input)
            } else {
                input.to_vec()
            };
            std::fs::write(&file, bytes).unwrap();
            let (restored, notes) = load_latest(&store, &id, |c| {
                let weights = load_network(network.clone(), &c.weights)?;
                if !c.best_weights.is_empty() {
                    load_network(network.clone(), &c.best_weights)?;
                }
                Ok((c.progress.epochs_done, weights))
            });
            match (restored, notes.first()) {
                (Some(_), _) => Ok("restored".into()),
                (None, Some(note)) if note.contains("checkpoint.bin") => Ok(note.clone()),
                (None, note) => Err(format!(
                    "a passed-over checkpoint without a note naming it: {note:?}"
                )),
            }
        }),
    }
}

fn dataset_cache_target() -> Target {
    let folder = tempfile::tempdir().unwrap();
    let file = folder.path().join("dataset.bin");
    let dataset = ctin_exp::data::source::LoadedDataset {
        sequences: vec![short_walk()],
        seen_subjects: vec!["s".into()],
    };
    cache::write(&file, &dataset).unwrap();
    let seed = unsealed(&std::fs::read(&file).unwrap());
    Target {
        name: "dataset_cache",
        seeds: vec![seed],
        dictionary: &["\"sequences\":[", "\"len\":", "null", "-1", "1e999", "{}"],
        run: Box::new(move |input| {
            let _keep = &folder;
            std::fs::write(&file, reseal(input)).unwrap();
            match cache::read(&file) {
                Ok(loaded)
                    if loaded
                        .sequences
                        .iter()
                        .any(|s| s.acc.len() != s.times.len()) =>
                {
                    Err("a cached sequence with mismatched lengths was accepted".into())
                }
                Ok(_) => Ok("read".into()),
                Err(e) if e.to_string().trim().is_empty() => Err("an empty error".into()),
                Err(e) => Ok(e.to_string()),
            }
        }),
    }
}

/// A finished mock sweep of the quick grid: its results directory (inside the returned folder).
fn mock_results() -> (tempfile::TempDir, ResultsDir) {
    let folder = tempfile::tempdir().unwrap();
    std::fs::copy(
        repo().join("experiments/quick.yaml"),
        folder.path().join("quick.yaml"),
    )
    .unwrap();
    let output = ctin_exp(folder.path(), &["run", "quick.yaml", "--executor", "mock"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let store = ResultsDir::new(folder.path().join("results/quick"));
    (folder, store)
}

const HDF5_TOKENS: &[&str] = &[
    "HDF",
    "\u{89}HDF\r\n\u{1a}\n",
    "synced",
    "pose",
    "gyro",
    "acce",
];

const JSON_TOKENS: &[&str] = &[
    "\"start_frame\": ",
    "\"imu_acce_scale\": ",
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "null",
    "true",
    "\"\"",
    "1e999",
    "-1",
    "NaN",
    "\"completed\"",
    "\"failed\"",
    "\"<script>\"",
    "\\u0000",
    "\\ud800",
    "18446744073709551616",
];

/// One file of a finished results directory, mutated, then read back through `read`.
fn results_target(
    name: &'static str,
    file_of: fn(&ResultsDir, &ctin_exp::plan::RunId) -> PathBuf,
    read: fn(&ResultsDir, &ctin_exp::plan::RunId, &Path) -> Verdict,
) -> Target {
    let (folder, store) = mock_results();
    let id = store.read_plan().unwrap().runs[0].id.clone();
    let file = file_of(&store, &id);
    let mut seeds = Vec::new();
    if let Ok(bytes) = std::fs::read(&file) {
        seeds.push(bytes);
    }
    if name == "trajectories_json" {
        seeds.push(trajectories_seed());
    }
    let out = folder.path().join("report");
    Target {
        name,
        seeds,
        dictionary: JSON_TOKENS,
        run: Box::new(move |input| {
            let _keep = &folder;
            std::fs::write(&file, input).unwrap();
            read(&store, &id, &out)
        }),
    }
}

fn trajectories_seed() -> Vec<u8> {
    use ctin_exp::store::record::{SequenceTrajectory, TrajectoryFile};
    let file = TrajectoryFile {
        sequences: vec![SequenceTrajectory {
            sequence: "walk".into(),
            group: ctin_exp::data::TestGroup::Seen,
            times: vec![0.0, 0.2, 0.4],
            predicted: vec![[0.0, 0.0], [0.1, 0.0], [0.2, 0.1]],
            truth: vec![[0.0, 0.0], [0.1, 0.1], [0.2, 0.2]],
        }],
    };
    serde_json::to_vec(&file).unwrap()
}

/// A store error must name the file it could not use.
fn store_verdict<T>(
    result: Result<T, ctin_exp::store::StoreError>,
    file: &Path,
    ok: impl FnOnce(T) -> Verdict,
) -> Verdict {
    match result {
        Ok(value) => ok(value),
        Err(e) if !e.to_string().contains(&file.display().to_string()) => {
            Err(format!("the error does not name {}: {e}", file.display()))
        }
        Err(e) => Ok(e.to_string().replace(&file.display().to_string(), "FILE")),
    }
}

fn read_result(store: &ResultsDir, id: &ctin_exp::plan::RunId, _out: &Path) -> Verdict {
    let file = store.result_path(id);
    store_verdict(store.read_result(id), &file, |_| {
        // What reads results for the report: the table and its summary.
        let plan = store.read_plan().map_err(|e| e.to_string())?;
        let (records, _) = ctin_exp::report::html::committed_records(store, &plan, true)
            .map_err(|e| format!("read once, unreadable the second time: {e}"))?;
        let table = ctin_exp::analysis::results_table(&records, &plan.axis_keys);
        match table.and_then(|t| ctin_exp::analysis::summarize(&t)) {
            Ok(_) => Ok("summarised".into()),
            Err(e) => Ok(format!("analysis: {e}")),
        }
    })
}

fn render(store: &ResultsDir, id: &ctin_exp::plan::RunId, out: &Path) -> Verdict {
    let options = ctin_exp::report::html::ReportOptions::default();
    match ctin_exp::report::html::render_report(store, out, &options) {
        Ok(_) => Ok("rendered".into()),
        Err(e) => {
            let file = store.result_path(id).display().to_string();
            if e.to_string().contains(&file) {
                Ok(e.to_string().replace(&file, "FILE"))
            } else {
                Err(format!("a report error that does not name {file}: {e}"))
            }
        }
    }
}

fn read_plan(store: &ResultsDir, _id: &ctin_exp::plan::RunId, _out: &Path) -> Verdict {
    store_verdict(store.read_plan(), &store.plan_path(), |_| Ok("read".into()))
}

fn read_history(store: &ResultsDir, id: &ctin_exp::plan::RunId, _out: &Path) -> Verdict {
    let file = store.history_path(id);
    store_verdict(store.read_history(id), &file, |epochs| {
        let counted = store.history_epochs(id);
        if counted != epochs.len() {
            return Err(format!(
                "history_epochs says {counted}, read_history {}",
                epochs.len()
            ));
        }
        store_verdict(store.truncate_history(id, 1), &file, |_| Ok("read".into()))
    })
}

fn read_trajectories(store: &ResultsDir, id: &ctin_exp::plan::RunId, _out: &Path) -> Verdict {
    store_verdict(
        store.read_trajectories(id),
        &store.trajectories_path(id),
        |_| Ok("read".into()),
    )
}

macro_rules! fuzz_tests {
    ($($test:ident => $target:expr;)*) => {
        $(
            #[test]
            fn $test() {
                check($target);
            }
        )*
    };
}

fuzz_tests! {
    fuzz_grid_yaml => grid_target();
    fuzz_cli_overrides => overrides_target();
    fuzz_ronin_hdf5 => ronin_target("data.hdf5");
    fuzz_ronin_info_json => ronin_target("info.json");
    fuzz_asl_imu_csv => asl_target("imu");
    fuzz_asl_ground_truth_csv => asl_target("truth");
    fuzz_ridi_csv => ridi_target();
    fuzz_oxiod_imu_csv => oxiod_target("imu1.csv");
    fuzz_oxiod_vicon_csv => oxiod_target("vi1.csv");
    fuzz_idol_feather => idol_target();
    fuzz_checkpoint_file => checkpoint_target(false);
    fuzz_checkpoint_contents => checkpoint_target(true);
    fuzz_dataset_cache => dataset_cache_target();
    fuzz_result_json => results_target("result_json", ResultsDir::result_path, read_result);
    fuzz_report_from_results => results_target("report", ResultsDir::result_path, render);
    fuzz_plan_json => results_target("plan_json", |s, _| s.plan_path(), read_plan);
    fuzz_history_jsonl => results_target("history_jsonl", ResultsDir::history_path, read_history);
    fuzz_trajectories_json => results_target("trajectories_json", ResultsDir::trajectories_path, read_trajectories);
}
