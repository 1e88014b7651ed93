//! What every fuzz target checks, shared by the in-process driver (`cargo test fuzz::`) and the
//! coverage-guided libFuzzer targets (`tests/fuzz/libfuzzer/`): beyond "no panic", an error must
//! name a file of the input it was given, and what loads must be usable.

use ctin_exp::data::{Sequence, synthetic};
use ctin_exp::spec::{Grid, SpecError};
use std::path::{Path, PathBuf};

/// What one input did: a normalised outcome name for novelty, or a violated invariant.
pub type Verdict = Result<String, String>;

/// A short synthetic walk (4 s at 100 Hz), epoch-like timestamps as real files have.
pub fn short_walk() -> Sequence {
    let text = "name: d\nbase:\n  dataset: { subjects: 1, seen_subjects: 1 }\n";
    let spec = Grid::parse(Path::new("d.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let subject = synthetic::subjects(&spec).remove(0);
    let mut walk = synthetic::walk(&subject, "w", 4.0, 100.0, 1);
    walk.times = walk.times.iter().map(|t| 1.5e9 + t).collect();
    walk
}

/// A dataset loader's verdict: an error must name a file under `root` and say something.
pub fn data_verdict<T>(result: Result<T, ctin_exp::data::DataError>, root: &Path) -> Verdict {
    match result {
        Ok(_) => Ok("loaded".into()),
        Err(e) if !e.file.starts_with(root) => Err(format!(
            "the error names {}, outside the input {}: {e}",
            e.file.display(),
            root.display()
        )),
        Err(e) if e.message.trim().is_empty() || e.field.trim().is_empty() => {
            Err(format!("an error without field or message: {e:?}"))
        }
        Err(e) => Ok(format!("{}: {}", e.field, e.message)),
    }
}

/// A grid error must name its file, and a position inside that file's text.
pub fn spec_verdict(e: &SpecError) -> Verdict {
    let shown = e.to_string();
    if !shown.starts_with(&e.file.display().to_string()) || e.message.trim().is_empty() {
        return Err(format!(
            "an error that does not start with its file: {shown}"
        ));
    }
    if let (Some((line, column)), Ok(text)) = (e.position, std::fs::read_to_string(&e.file)) {
        let lines = text.lines().count().max(1);
        if line == 0 || line > lines + 1 || column == 0 {
            return Err(format!(
                "position {line}:{column} is outside {} ({lines} lines): {shown}",
                e.file.display()
            ));
        }
    }
    Ok(e.message.clone())
}

/// Expands a grid; what expands must serialise and read back as the same plan.
pub fn plan_verdict(grid: &Grid) -> Verdict {
    match ctin_exp::plan::expand_listing_missing(grid) {
        Err(e) => spec_verdict(&e),
        Ok((plan, _missing)) => {
            let json = serde_json::to_vec(&plan).map_err(|e| format!("plan: {e}"))?;
            let back: ctin_exp::plan::Plan = serde_json::from_slice(&json)
                .map_err(|e| format!("the plan does not read back from plan.json: {e}"))?;
            if back.runs.len() != plan.runs.len() {
                return Err("the plan read back has other runs".into());
            }
            Ok("planned".into())
        }
    }
}

/// A sealed file's body (all but its checksum), so a target can reseal mutated contents and
/// reach the parser behind the checksum.
pub fn unsealed(bytes: &[u8]) -> Vec<u8> {
    bytes[..bytes.len() - 32].to_vec()
}

pub fn reseal(body: &[u8]) -> Vec<u8> {
    let mut bytes = body.to_vec();
    bytes.extend_from_slice(blake3::hash(body).as_bytes());
    bytes
}

/// Copies the first `imu_lines` and `truth_lines` lines of a real TUM-VI recording (room 1, ASL
/// layout, from the workplace's `shared/datasets`) into `recording/mav0/`; returns the IMU and
/// ground-truth files written.
pub fn copy_tumvi_head(
    recording: &Path,
    imu_lines: usize,
    truth_lines: usize,
) -> (PathBuf, PathBuf) {
    // The workplace's `shared/` folder beside the repository (found from either package).
    let real = Path::new(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .map(|a| a.join("shared/datasets/tumvi-room-asl/dataset-room1_512_16/mav0"))
        .find(|p| p.is_dir())
        .expect("the TUM-VI rooms in shared/datasets");
    let mut written = Vec::new();
    for (part, lines) in [("imu0", imu_lines), ("mocap0", truth_lines)] {
        let folder = recording.join("mav0").join(part);
        std::fs::create_dir_all(&folder).unwrap();
        let text: String = std::fs::read_to_string(real.join(part).join("data.csv"))
            .unwrap()
            .lines()
            .take(lines)
            .map(|l| format!("{l}\n"))
            .collect();
        let file = folder.join("data.csv");
        std::fs::write(&file, text).unwrap();
        written.push(file);
    }
    (written[0].clone(), written[1].clone())
}
