//! `ctin-exp data synth | inspect | list`: the synthetic dataset written out, a recording or
//! dataset root checked, the dataset manifests listed.

use super::AppError;
use crate::spec::Grid;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes the synthetic dataset to `out` in the RoNIN layout: into a temporary sibling folder
/// first, renamed into place at the end, so an interrupted run leaves no partial dataset.
pub(super) fn data_synth(
    out: &Path,
    grid: Option<&Path>,
    seed: Option<u64>,
) -> Result<(), AppError> {
    if out.exists() {
        return Err(AppError::Usage(format!(
            "{} exists; choose a new folder",
            out.display()
        )));
    }
    let grid = match grid {
        Some(file) => Grid::load(file)?,
        None => Grid::parse(Path::new("<defaults>"), "name: synth\n".into())?,
    };
    let mut spec = grid.resolve(&vec![0; grid.axes.len()], 0)?.dataset;
    if spec.format != crate::spec::DatasetFormat::Synthetic {
        return Err(AppError::Usage(format!(
            "the grid's dataset is {}, not synthetic",
            spec.format.name()
        )));
    }
    if let Some(seed) = seed {
        spec.seed = seed;
    }
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("synthetic");
    let partial = out.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let sequences = crate::data::synthetic::generate(&spec);
    for sequence in &sequences {
        crate::data::ronin::write(&partial.join(&sequence.name), sequence)?;
    }
    std::fs::rename(&partial, out).map_err(|source| AppError::System {
        what: format!("failed to move {} to {}", partial.display(), out.display()),
        source,
    })?;
    let mut stdout = std::io::stdout().lock();
    let seen: Vec<String> = crate::data::synthetic::subjects(&spec)
        .into_iter()
        .take(spec.seen_subjects)
        .map(|s| s.name)
        .collect();
    writeln!(
        stdout,
        "wrote {} sequences of {} s to {} (RoNIN layout); seen subjects: {}; use it with\n  dataset: {{ format: ronin, root: {}, unseen_subjects: [...] }}",
        sequences.len(),
        spec.duration_s,
        out.display(),
        seen.join(", "),
        out.display()
    )?;
    Ok(())
}

/// Inspects one recording or a dataset root; exits with INVALID_INPUT if any check fails.
///
/// (Long: the inspect command's checks and output in the order printed.)
pub(super) fn data_inspect(path: &Path, subject_pattern: Option<&str>) -> Result<(), AppError> {
    use crate::data::{asl, source};
    let Some((format, recordings)) = source::detect(path) else {
        let expected: Vec<String> = source::FILE_FORMATS
            .iter()
            .map(|f| format!("{} ({})", f.format().name(), f.facts().layout))
            .collect();
        return Err(AppError::Data(format!(
            "{}: no recording found; expected one of: {}",
            path.display(),
            expected.join("; ")
        )));
    };
    let pattern = subject_pattern.unwrap_or(format.facts().default_subject_pattern);
    let pattern = regex::Regex::new(pattern)
        .map_err(|e| AppError::Usage(format!("--subject-pattern: {e}")))?;
    let rules = asl::SegmentRules {
        max_gap_s: 0.25,
        min_segment_s: 20.0,
    };
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{}: format {}, {} recording(s)",
        path.display(),
        format.format().name(),
        recordings.len()
    )?;
    writeln!(
        out,
        "  {:<28} {:<10} {:>8} {:>8} {:>9} {:>8}  device orientation",
        "sequence", "subject", "samples", "rate Hz", "length s", "path m"
    )?;
    let mut failures = 0;
    let mut subjects = std::collections::BTreeSet::new();
    for recording in &recordings {
        let name = &recording.name;
        let subject = source::subject_of(&pattern, name).unwrap_or_else(|| name.clone());
        match format.load(recording, &subject, rules) {
            Ok(sequences) => {
                for s in sequences {
                    let path_m: f64 = s
                        .position
                        .windows(2)
                        .map(|w| (w[1] - w[0]).xy().norm())
                        .sum();
                    let device = if s.orientation_device.is_some() {
                        "yes"
                    } else {
                        "no"
                    };
                    writeln!(
                        out,
                        "  {:<28} {:<10} {:>8} {:>8.1} {:>9.1} {:>8.1}  {device}",
                        s.name,
                        s.subject,
                        s.len(),
                        s.rate_hz(),
                        s.duration_s(),
                        path_m
                    )?;
                    subjects.insert(s.subject.clone());
                }
            }
            Err(e) => {
                failures += 1;
                writeln!(out, "  {name:<28} FAILED: {e}")?;
            }
        }
    }
    writeln!(
        out,
        "subjects: {}",
        subjects.into_iter().collect::<Vec<_>>().join(", ")
    )?;
    if failures > 0 {
        return Err(AppError::Data(format!(
            "{failures} of {} recording(s) failed the checks (see above)",
            recordings.len()
        )));
    }
    writeln!(
        out,
        "all checks passed: monotonic timestamps, finite values, m/s² units, unit quaternions in the documented order, matching lengths"
    )?;
    Ok(())
}

/// Lists the manifests of `folder` with what is found at their roots, and the cache's contents.
pub(super) fn data_list(folder: &Path, cache: Option<PathBuf>) -> Result<(), AppError> {
    use crate::data::source;
    use crate::spec::manifest;
    let mut out = std::io::stdout().lock();
    let manifests = manifest::list(folder);
    writeln!(
        out,
        "{}: {} dataset manifest(s)",
        folder.display(),
        manifests.len()
    )?;
    writeln!(
        out,
        "  {:<14} {:<9} {:>7} {:>5}  {:<34} root",
        "name", "format", "rate Hz", "step", "orientation train / test"
    )?;
    let mut broken = 0;
    for (file, parsed) in manifests {
        let m = match parsed {
            Ok(m) => m,
            Err(e) => {
                broken += 1;
                writeln!(out, "  INVALID {e}")?;
                continue;
            }
        };
        let orientation = format!(
            "{} / {}",
            crate::spec::spelling(&m.orientation.train),
            crate::spec::spelling(&m.orientation.test)
        );
        let rate = m
            .rate_hz
            .map(|r| format!("{r}"))
            .unwrap_or_else(|| "-".into());
        let root = match &m.root {
            None => "(generated)".to_string(),
            Some(root) => {
                let path = manifest::normalise(&file.parent().unwrap_or(Path::new("")).join(root));
                match source::discover(&path, m.format) {
                    Ok(found) => format!("{} ({} recordings)", path.display(), found.len()),
                    Err(_) if !path.exists() => format!("{} (missing)", path.display()),
                    Err(e) => format!("{} ({})", path.display(), e.message),
                }
            }
        };
        writeln!(
            out,
            "  {:<14} {:<9} {:>7} {:>5}  {:<34} {root}",
            m.name,
            m.format.name(),
            rate,
            m.train_step,
            orientation
        )?;
    }
    match cache {
        None => writeln!(out, "cache: off")?,
        Some(dir) => {
            let entries: Vec<u64> = std::fs::read_dir(&dir)
                .into_iter()
                .flatten()
                .filter_map(Result::ok)
                .filter(|e| e.path().extension().is_some_and(|x| x == "bin"))
                .filter_map(|e| e.metadata().ok().map(|m| m.len()))
                .collect();
            writeln!(
                out,
                "cache: {} ({} decoded dataset(s), {:.1} MiB)",
                dir.display(),
                entries.len(),
                entries.iter().sum::<u64>() as f64 / (1024.0 * 1024.0)
            )?;
        }
    }
    if broken > 0 {
        return Err(AppError::Data(format!(
            "{broken} manifest(s) in {} do not parse (see above)",
            folder.display()
        )));
    }
    Ok(())
}
