//! Dataset manifests in grids, the decoded-dataset cache, and `ctin-exp data list`.

use crate::common::{ctin_exp, stdout, write};
use ctin_exp::data::cache::{self, CacheOutcome, DatasetCache};
use ctin_exp::data::source;
use ctin_exp::spec::{DatasetFormat, Grid, OrientationSource};
use std::path::Path;

#[test]
fn a_grid_names_a_manifest_and_gets_its_format_root_checks_and_preprocessing() {
    let grid = Grid::load(Path::new("experiments/tumvi.yaml")).unwrap();
    let spec = grid.resolve(&[0], 1).unwrap();
    let d = &spec.dataset;
    assert_eq!(d.format, DatasetFormat::Ronin);
    assert_eq!(
        d.root.as_deref(),
        Some("../shared/datasets/tumvi-room-ronin")
    );
    assert_eq!(d.expected_rate_hz, Some(200.0));
    assert_eq!(d.unseen_subjects, vec!["room4"]);
    assert_eq!(
        spec.preprocess.orientation_train,
        OrientationSource::GroundTruth
    );
    assert_eq!(spec.preprocess.orientation_test, OrientationSource::Device);
    // The manifest's checks pass on the real files.
    let loaded = source::load(d).unwrap();
    assert_eq!(loaded.seen_subjects, vec!["room1", "room2", "room3"]);
}

/// A project folder with `datasets/<name>.yaml` manifests and `experiments/`.
fn project() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("datasets")).unwrap();
    std::fs::create_dir_all(dir.path().join("experiments")).unwrap();
    write(
        &dir.path().join("datasets"),
        "walkers.yaml",
        "name: walkers\nformat: synthetic\nrate_hz: 200\norientation: { train: ground_truth, test: ground_truth }\ntrain_step: 25\n",
    );
    write(
        &dir.path().join("datasets"),
        "rooms.yaml",
        "name: rooms\nformat: asl\nroot: rooms\nrate_hz: 100\nsubjects: [room1]\norientation: { train: ground_truth, test: ground_truth }\ntrain_step: 5\n",
    );
    dir
}

#[test]
fn manifests_are_a_layer_under_the_base_and_can_be_an_axis() {
    let dir = project();
    let grid = write(
        &dir.path().join("experiments"),
        "g.yaml",
        "name: g\nbase:\n  preprocess: { eval_step: 7 }\naxes:\n  dataset.manifest: [walkers, rooms]\n",
    );
    let grid = Grid::load(&grid).unwrap();
    let walkers = grid.resolve(&[0], 0).unwrap();
    let rooms = grid.resolve(&[1], 0).unwrap();
    assert_eq!(walkers.dataset.format, DatasetFormat::Synthetic);
    assert_eq!(walkers.preprocess.train_step, 25);
    assert_eq!(rooms.dataset.format, DatasetFormat::Asl);
    assert_eq!(rooms.preprocess.train_step, 5);
    assert_eq!(rooms.preprocess.eval_step, 7);
    let root = rooms.dataset.root.unwrap();
    assert!(
        root.ends_with("datasets/rooms") && !root.contains(".."),
        "{root}"
    );
    assert_eq!(
        rooms.dataset.expected_subjects,
        Some(vec!["room1".to_string()])
    );

    // The base overrides the manifest.
    let grid = write(
        &dir.path().join("experiments"),
        "h.yaml",
        "name: h\nbase:\n  dataset: { manifest: walkers }\n  preprocess: { train_step: 3 }\n",
    );
    let spec = Grid::load(&grid).unwrap().resolve(&[], 0).unwrap();
    assert_eq!(spec.preprocess.train_step, 3);
    assert_eq!(
        spec.preprocess.orientation_test,
        OrientationSource::GroundTruth
    );
}

/// The error of resolving the grid `text`, written as `experiments/<name>` of `project`.
fn resolve_error(project: &Path, name: &str, text: &str) -> String {
    let grid = write(&project.join("experiments"), name, text);
    Grid::load(&grid)
        .unwrap()
        .resolve(&[], 0)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_missing_or_broken_manifest_is_refused_with_file_and_position() {
    let dir = project();
    let e = resolve_error(
        dir.path(),
        "g.yaml",
        "name: g\nbase:\n  dataset:\n    manifest: nowhere\n",
    );
    assert!(
        e.contains("g.yaml:4:") && e.contains("dataset.manifest"),
        "{e}"
    );
    assert!(
        e.contains("no dataset manifest \"nowhere\"") && e.contains("datasets/nowhere.yaml"),
        "{e}"
    );

    write(
        &dir.path().join("datasets"),
        "bad.yaml",
        "name: bad\nformat: ronin\nroot: x\norientation: { train: ground_truth, test: sideways }\ntrain_step: 10\n",
    );
    let e = resolve_error(
        dir.path(),
        "b.yaml",
        "name: b\nbase:\n  dataset: { manifest: bad }\n",
    );
    assert!(
        e.contains("datasets/bad.yaml:4:") && e.contains("orientation.test"),
        "{e}"
    );
    assert!(e.contains("sideways"), "{e}");
}

/// The dataset of `experiments/tumvi.yaml` (the TUM-VI manifest), resolved.
fn tumvi_dataset() -> ctin_exp::spec::DatasetSpec {
    Grid::load(Path::new("experiments/tumvi.yaml"))
        .unwrap()
        .resolve(&[0], 1)
        .unwrap()
        .dataset
}

#[test]
fn a_manifests_rate_and_subjects_are_checked_against_the_files() {
    let mut spec = tumvi_dataset();
    spec.expected_rate_hz = Some(100.0);
    let e = source::load(&spec).unwrap_err().to_string();
    assert!(
        e.contains("dataset.expected_rate_hz") && e.contains("sampled at 199"),
        "{e}"
    );
    spec.expected_rate_hz = Some(200.0);
    spec.expected_subjects = Some(vec!["room1".into(), "room5".into()]);
    let e = source::load(&spec).unwrap_err().to_string();
    assert!(
        e.contains("dataset.expected_subjects") && e.contains("missing: [\"room5\"]"),
        "{e}"
    );
}

fn small_synthetic() -> ctin_exp::spec::DatasetSpec {
    let text = "name: c\nbase:\n  dataset: { subjects: 2, seen_subjects: 2, sequences_per_subject: 2, duration_s: 20.0 }\n";
    Grid::parse(Path::new("c.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset
}

#[test]
fn the_cache_decodes_once_shares_in_memory_and_survives_processes_and_corruption() {
    let dir = tempfile::tempdir().unwrap();
    let spec = small_synthetic();
    let first = DatasetCache::new(Some(dir.path().to_path_buf()));
    let (a, outcome) = first.load(&spec).unwrap();
    assert_eq!(outcome, CacheOutcome::Decoded);
    let (b, outcome) = first.load(&spec).unwrap();
    assert_eq!(outcome, CacheOutcome::Memory);
    assert!(std::sync::Arc::ptr_eq(&a, &b));

    // Another process (a new cache) reads the file, and gets the same sequences.
    let second = DatasetCache::new(Some(dir.path().to_path_buf()));
    let (c, outcome) = second.load(&spec).unwrap();
    assert_eq!(outcome, CacheOutcome::Disk);
    assert_eq!(c.sequences.len(), a.sequences.len());
    for (x, y) in c.sequences.iter().zip(&a.sequences) {
        assert_eq!(
            (&x.name, &x.times, &x.acc, &x.position),
            (&y.name, &y.times, &y.acc, &y.position)
        );
        assert_eq!(x.orientation_device, y.orientation_device);
    }
    assert_eq!(c.seen_subjects, a.seen_subjects);

    // A corrupt file is ignored and rewritten; a changed spec is another key.
    let file = dir
        .path()
        .join(format!("{}.bin", cache::key(&spec).unwrap()));
    let mut bytes = std::fs::read(&file).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&file, &bytes).unwrap();
    assert!(cache::read(&file).is_err());
    let (_, outcome) = DatasetCache::new(Some(dir.path().to_path_buf()))
        .load(&spec)
        .unwrap();
    assert_eq!(outcome, CacheOutcome::Decoded);
    assert!(cache::read(&file).is_ok());
    std::fs::write(&file, &bytes[..100]).unwrap();
    assert!(
        cache::read(&file).is_err(),
        "a truncated cache file never loads"
    );
    let mut other = spec.clone();
    other.seed += 1;
    assert_ne!(cache::key(&other).unwrap(), cache::key(&spec).unwrap());
}

#[test]
fn nothing_is_cached_for_a_dataset_that_fails_its_checks() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = tumvi_dataset();
    spec.expected_subjects = Some(vec!["room9".into()]);
    let cache_dir = dir.path().join("cache");
    assert!(
        DatasetCache::new(Some(cache_dir.clone()))
            .load(&spec)
            .is_err()
    );
    let files = std::fs::read_dir(&cache_dir)
        .map(|d| d.count())
        .unwrap_or(0);
    assert_eq!(files, 0);
}

#[test]
fn data_list_shows_each_manifest_and_what_its_root_holds() {
    let dir = project();
    let cache_dir = dir.path().join("cache");
    let out = ctin_exp(
        Path::new(env!("CARGO_MANIFEST_DIR")),
        &["data", "list", "--cache-dir", cache_dir.to_str().unwrap()],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("tumvi") && text.contains("(10 recordings)"),
        "{text}"
    );
    assert!(
        text.contains("ridi") && text.contains("datasets/ridi (missing)"),
        "{text}"
    );
    assert!(text.contains("0 decoded dataset(s)"), "{text}");

    write(
        &dir.path().join("datasets"),
        "zz.yaml",
        "name: zz\nformat: nope\n",
    );
    let out = ctin_exp(dir.path(), &["data", "list", "--no-cache"]);
    assert_eq!(out.status.code(), Some(2));
    let text = stdout(&out);
    assert!(
        text.contains("INVALID") && text.contains("zz.yaml"),
        "{text}"
    );
    assert!(
        text.contains("walkers") && text.contains("(generated)"),
        "{text}"
    );
}

#[test]
fn a_manifest_of_deeply_nested_brackets_is_refused_where_its_type_is_wrong() {
    // 800 kB of brackets where a list of names belongs: refused at the first inner bracket,
    // without the whole-text scan (quadratic in depth: hours at this size).
    let dir = tempfile::tempdir().unwrap();
    let depth = 400_000;
    // The required fields after the nesting are in the parser's shortened copy too.
    let text = format!(
        "name: deep\nsubjects: {}a{}\nformat: synthetic\nrate_hz: 200\n\
         orientation: {{ train: ground_truth, test: ground_truth }}\ntrain_step: 25\n",
        "[".repeat(depth),
        "]".repeat(depth)
    );
    let file = write(dir.path(), "deep.yaml", &text);
    let error = ctin_exp::spec::manifest::Manifest::load(&file).expect_err("not a list of names");
    assert_eq!(error.position, Some((2, 12)), "{error}");
    assert!(
        error
            .message
            .contains("invalid type: sequence, expected a string"),
        "{error}"
    );
}

#[test]
fn a_valid_manifest_that_fools_the_nesting_pass_still_loads() {
    // A description's continuation line of brackets looks like deep nesting to the lexical
    // pass; the shortened copy must not be refused for the fields after it.
    let dir = tempfile::tempdir().unwrap();
    let brackets = "[".repeat(1500);
    let text = format!(
        "description: walks\n  {brackets}\nname: fooled\nformat: synthetic\nrate_hz: 200\n\
         orientation: {{ train: ground_truth, test: ground_truth }}\ntrain_step: 25\n"
    );
    let excess = ctin_exp::spec::yaml_limits::shortened_past_excess_nesting(&text);
    assert!(excess.is_some_and(|e| !e.rest_kept), "the pass is fooled");
    let file = write(dir.path(), "fooled.yaml", &text);
    let manifest = ctin_exp::spec::manifest::Manifest::load(&file).expect("a valid manifest");
    assert_eq!(manifest.name, "fooled");
    assert_eq!(manifest.description, format!("walks {brackets}"));
    // Balanced brackets: the copy keeps the fields after them (and shortens the description,
    // which the copy's parse accepts, so the whole text is parsed).
    let balanced = format!("{brackets}{}", "]".repeat(1500));
    let text = text.replace(&brackets, &balanced);
    let excess = ctin_exp::spec::yaml_limits::shortened_past_excess_nesting(&text);
    assert!(excess.is_some_and(|e| e.rest_kept), "the pass is fooled");
    let file = write(dir.path(), "fooled.yaml", &text);
    let manifest = ctin_exp::spec::manifest::Manifest::load(&file).expect("a valid manifest");
    assert_eq!(manifest.description, format!("walks {balanced}"));
}
