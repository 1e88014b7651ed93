//! The libFuzzer targets' feeds: each writes or parses one input the way ctin-exp reads it and
//! returns the verdict of `tests/fuzz/checks.rs`. Templates (a recording folder, a network) are
//! built once per process. Run from the repository root (the grid targets read `datasets/`).

use crate::checks::{
    Verdict, copy_tumvi_head, data_verdict, plan_verdict, reseal, short_walk, spec_verdict,
};
use ctin_exp::data::{asl, cache, idol, oxiod, ridi, ronin};
use ctin_exp::spec::Grid;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// libfuzzer-sys aborts on every panic, even one the code catches: ctin-exp's IDOL loader
/// catches the panics polars' Arrow reader raises on some corrupt files and refuses the file,
/// which is the behaviour under test. So panics are printed but not fatal here; one that
/// escapes the target still is (libfuzzer-sys aborts when the target unwinds).
pub fn report_panics_without_aborting() {
    std::panic::set_hook(Box::new(|info| eprintln!("panic (caught or not): {info}")));
}

/// A violated invariant is a crash for libFuzzer (it saves the input).
pub fn enforce(verdict: Verdict) {
    if let Err(why) = verdict {
        panic!("invariant violated: {why}");
    }
}

/// Written to a file and loaded, as `ctin-exp` reads a grid (so error positions are checked
/// against the file's text).
pub fn grid(data: &[u8]) -> Verdict {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    let file = DIR
        .get_or_init(|| tempfile::tempdir().unwrap())
        .path()
        .join("fuzz.yaml");
    std::fs::write(&file, data).unwrap();
    match Grid::load(&file) {
        Ok(grid) => plan_verdict(&grid),
        Err(e) => spec_verdict(&e),
    }
}

pub fn overrides(data: &[u8]) -> Verdict {
    static BASE: OnceLock<Grid> = OnceLock::new();
    let base = BASE.get_or_init(|| Grid::load(Path::new("experiments/quick.yaml")).unwrap());
    let overrides: Vec<String> = String::from_utf8_lossy(data)
        .split('\n')
        .map(str::to_string)
        .collect();
    let mut grid = base.clone();
    match grid.apply_overrides(&overrides) {
        Err(e) => Ok(e.message),
        Ok(()) => plan_verdict(&grid),
    }
}

/// A folder with one recording written by `write`, kept for the process's life.
struct Template {
    root: tempfile::TempDir,
    recording: PathBuf,
}

fn template(cell: &'static OnceLock<Template>, write: fn(&Path) -> PathBuf) -> &'static Template {
    cell.get_or_init(|| {
        let root = tempfile::tempdir().unwrap();
        let recording = write(root.path());
        Template { root, recording }
    })
}

fn ronin_template() -> &'static Template {
    static CELL: OnceLock<Template> = OnceLock::new();
    template(&CELL, |root| {
        let folder = root.join("seq");
        ronin::write(&folder, &short_walk()).unwrap();
        std::fs::write(
            folder.join("info.json"),
            r#"{"imu_init_gyro_bias": [0, 0, 0], "imu_acce_bias": [0, 0, 0], "imu_acce_scale": [1, 1, 1]}"#,
        )
        .unwrap();
        folder
    })
}

fn ronin_file(data: &[u8], name: &str) -> Verdict {
    let t = ronin_template();
    std::fs::write(t.recording.join(name), data).unwrap();
    data_verdict(ronin::load(&t.recording, "seq", "s"), t.root.path())
}

pub fn ronin_hdf5(data: &[u8]) -> Verdict {
    ronin_file(data, "data.hdf5")
}

pub fn ronin_info_json(data: &[u8]) -> Verdict {
    ronin_file(data, "info.json")
}

pub fn asl_imu_csv(data: &[u8]) -> Verdict {
    static CELL: OnceLock<Template> = OnceLock::new();
    let t = template(&CELL, |root| {
        let folder = root.join("room1");
        copy_tumvi_head(&folder, 1200, 700);
        folder
    });
    std::fs::write(t.recording.join("mav0/imu0/data.csv"), data).unwrap();
    let rules = asl::SegmentRules {
        max_gap_s: 0.1,
        min_segment_s: 1.0,
    };
    data_verdict(
        asl::load(&t.recording, "room1", "room1", rules),
        t.root.path(),
    )
}

pub fn ridi_csv(data: &[u8]) -> Verdict {
    static CELL: OnceLock<Template> = OnceLock::new();
    let t = template(&CELL, |root| {
        let folder = root.join("seq_body");
        ridi::write(&folder, &short_walk()).unwrap();
        folder
    });
    std::fs::write(ridi::data_file(&t.recording), data).unwrap();
    data_verdict(ridi::load(&t.recording, "seq_body", "s"), t.root.path())
}

pub fn oxiod_imu_csv(data: &[u8]) -> Verdict {
    static CELL: OnceLock<Template> = OnceLock::new();
    let t = template(&CELL, |root| {
        let folder = root.join("handheld/data1");
        oxiod::write(&folder, &short_walk()).unwrap();
        folder.join("syn/imu1.csv")
    });
    std::fs::write(&t.recording, data).unwrap();
    data_verdict(
        oxiod::load(&t.recording, "handheld-data1_imu1", "s", "handheld"),
        t.root.path(),
    )
}

pub fn idol_feather(data: &[u8]) -> Verdict {
    static CELL: OnceLock<Template> = OnceLock::new();
    let t = template(&CELL, |root| {
        let file = root.join("building1/known/walk1.feather");
        let tilt = nalgebra::UnitQuaternion::identity();
        idol::write(&file, &short_walk(), tilt).unwrap();
        file
    });
    std::fs::write(&t.recording, data).unwrap();
    data_verdict(
        idol::load(&t.recording, "building1-known-walk1", "building1"),
        t.root.path(),
    )
}

/// A sealed checkpoint body (resealed here): decoded, and its weights loaded into the network.
pub fn checkpoint_contents(data: &[u8]) -> Verdict {
    use ctin_exp::model::{init_network, load_network};
    use ctin_exp::train::checkpoint::Checkpoint;
    static NETWORK: OnceLock<(ctin_exp::model::Network, ctin_exp::plan::RunId)> = OnceLock::new();
    let (network, id) = NETWORK.get_or_init(|| {
        let text = "name: f\nbase:\n  model: { name: r_tcn, preset: tiny }\n";
        let grid = Grid::parse(Path::new("f.yaml"), text.into()).unwrap();
        let run = ctin_exp::plan::expand(&grid).unwrap().runs.remove(0);
        (
            init_network(&run.spec, &burn::tensor::Device::flex()).unwrap(),
            run.id,
        )
    });
    match Checkpoint::decode(&reseal(data), id) {
        Err(why) => Ok(why.to_string()),
        Ok(c) => match load_network(network.clone(), &c.weights) {
            Err(why) => Ok(why.to_string()),
            Ok(_) => Ok("restored".into()),
        },
    }
}

pub fn dataset_cache(data: &[u8]) -> Verdict {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    let file = DIR
        .get_or_init(|| tempfile::tempdir().unwrap())
        .path()
        .join("d.bin");
    std::fs::write(&file, reseal(data)).unwrap();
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
        Err(e) => Ok(e.to_string()),
    }
}

/// A result record as the report reads it: parsed, tabulated, summarised.
pub fn result_json(data: &[u8]) -> Verdict {
    let Ok(record) = serde_json::from_slice::<ctin_exp::store::RunRecord>(data) else {
        return Ok("not a record".into());
    };
    let table = ctin_exp::analysis::results_table(&[record], &[]);
    match table.and_then(|t| ctin_exp::analysis::summarize(&t)) {
        Ok(_) => Ok("summarised".into()),
        Err(e) => Ok(e.to_string()),
    }
}
