//! Dataset manifests (`datasets/<name>.yaml`): what a dataset is (format, where its files are,
//! its rate and subjects) and how the paper prepares it (orientation source per split, training
//! window step). A grid names one with `dataset.manifest`; the manifest becomes a layer of the
//! run config between the embedded defaults and the grid's base.
//!
//! ```text
//! name: ridi
//! format: ridi
//! root: ridi                 # relative to this file's folder
//! rate_hz: 200
//! orientation: { train: device, test: device }
//! train_step: 50
//! ```

use super::locate::KeyPath;
use super::yaml_limits;
use super::{DatasetFormat, OrientationSource, SpecError};
use serde::Deserialize;
use serde_yaml::{Mapping, Value};
use std::path::{Component, Path, PathBuf};

/// The orientation source per split (the paper's Rotation Matrix Selector).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrientationRule {
    pub train: OrientationSource,
    pub test: OrientationSource,
}

/// One manifest file as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub format: DatasetFormat,
    /// Relative to the manifest's folder; `null` for the synthetic source.
    #[serde(default)]
    pub root: Option<String>,
    /// The rate the files' timestamps must show; `null` for no check.
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// The subjects the files must give; `null` for no check.
    #[serde(default)]
    pub subjects: Option<Vec<String>>,
    #[serde(default)]
    pub unseen_subjects: Vec<String>,
    #[serde(default)]
    pub subject_pattern: Option<String>,
    /// RoNIN-style split lists, relative to the manifest's folder.
    #[serde(default)]
    pub split_lists: Option<String>,
    /// The distribution's own split files (OxIOD's Train.txt / Test.txt).
    #[serde(default)]
    pub official_split: bool,
    pub orientation: OrientationRule,
    pub train_step: usize,
}

impl Manifest {
    /// Reads and parses a manifest; errors name the file, line and key.
    pub fn load(file: &Path) -> Result<Manifest, SpecError> {
        let text = super::locate::read_spec_file(file, "dataset manifest")?;
        let manifest: Manifest = yaml_limits::deserialize(&text).map_err(|e| {
            let key_path = KeyPath::from_serde_path(e.path());
            let inner = e.into_inner();
            let position = inner.location().map(|l| (l.line(), l.column()));
            let message = yaml_limits::error_text(&inner.to_string());
            let message = yaml_limits::explain_limit(&message, "manifest");
            SpecError::new(file, position, key_path, message)
        })?;
        if manifest.train_step == 0 {
            return Err(SpecError::new(
                file,
                None,
                KeyPath::keys(["train_step"]),
                "expected a window step of at least 1 sample",
            ));
        }
        Ok(manifest)
    }

    /// The manifest as a run-config layer; relative paths become relative to the current
    /// directory by way of `folder` (the manifest's folder).
    pub fn overlay(&self, folder: &Path) -> Value {
        let relative = |p: &str| Value::String(normalise(&folder.join(p)).display().to_string());
        let mut dataset = Mapping::new();
        let put = |map: &mut Mapping, key: &str, value: Value| {
            map.insert(Value::String(key.into()), value);
        };
        put(
            &mut dataset,
            "format",
            Value::String(self.format.name().into()),
        );
        put(
            &mut dataset,
            "root",
            self.root.as_deref().map(relative).unwrap_or(Value::Null),
        );
        put(
            &mut dataset,
            "expected_rate_hz",
            self.rate_hz.map(Value::from).unwrap_or(Value::Null),
        );
        put(
            &mut dataset,
            "expected_subjects",
            match &self.subjects {
                Some(list) => {
                    Value::Sequence(list.iter().map(|s| Value::from(s.as_str())).collect())
                }
                None => Value::Null,
            },
        );
        put(
            &mut dataset,
            "unseen_subjects",
            Value::Sequence(
                self.unseen_subjects
                    .iter()
                    .map(|s| Value::from(s.as_str()))
                    .collect(),
            ),
        );
        if let Some(pattern) = &self.subject_pattern {
            put(
                &mut dataset,
                "subject_pattern",
                Value::from(pattern.as_str()),
            );
        }
        if let Some(lists) = &self.split_lists {
            put(&mut dataset, "split_lists", relative(lists));
        }
        if self.official_split {
            put(&mut dataset, "official_split", Value::Bool(true));
        }
        let source =
            |s: OrientationSource| serde_yaml::to_value(s).expect("an enum serialises to a string");
        let mut preprocess = Mapping::new();
        put(
            &mut preprocess,
            "orientation_train",
            source(self.orientation.train),
        );
        put(
            &mut preprocess,
            "orientation_test",
            source(self.orientation.test),
        );
        put(&mut preprocess, "train_step", Value::from(self.train_step));
        let mut layer = Mapping::new();
        put(&mut layer, "dataset", Value::Mapping(dataset));
        put(&mut layer, "preprocess", Value::Mapping(preprocess));
        Value::Mapping(layer)
    }
}

/// Where `dataset.manifest: <reference>` points, for a grid in `grid_file`: a path (containing
/// `/` or ending in `.yaml`) relative to the grid's folder, or a name looked up as
/// `<grid folder>/../datasets/<name>.yaml`, then `./datasets/<name>.yaml`.
pub fn find(reference: &str, grid_file: &Path) -> Result<PathBuf, ManifestNotFound> {
    let grid_folder = grid_file.parent().unwrap_or(Path::new(""));
    // A manifest is a YAML file: anything else (`/etc/passwd`) is refused before it is read,
    // so that no error can quote it.
    let named_by_path = reference.contains('/') || reference.contains('.');
    if named_by_path && !(reference.ends_with(".yaml") || reference.ends_with(".yml")) {
        return Err(ManifestNotFound::NotYaml(reference.to_string()));
    }
    let candidates: Vec<PathBuf> = if named_by_path {
        vec![grid_folder.join(reference)]
    } else {
        let file = format!("{reference}.yaml");
        vec![
            grid_folder.join("..").join("datasets").join(&file),
            Path::new("datasets").join(&file),
        ]
    };
    let mut tried: Vec<PathBuf> = candidates.iter().map(|c| normalise(c)).collect();
    // A grid in `experiments/` run from the project's folder: both places are one.
    tried.dedup();
    match tried.iter().find(|c| c.is_file()) {
        Some(found) => Ok(found.clone()),
        None => Err(ManifestNotFound::Missing {
            reference: reference.to_string(),
            tried,
        }),
    }
}

/// A `dataset.manifest` reference that names no manifest file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ManifestNotFound {
    #[error(
        "dataset manifest {0:?} is not a .yaml or .yml file: expected a manifest's name (`ridi`) \
         or the path of one (`datasets/ridi.yaml`)"
    )]
    NotYaml(String),
    #[error(
        "no dataset manifest {reference:?}; looked for {} (`ctin-exp data list` shows the manifests)",
        tried.iter().map(|t| t.display().to_string()).collect::<Vec<_>>().join(" and ")
    )]
    Missing {
        reference: String,
        tried: Vec<PathBuf>,
    },
}

/// The manifests in `folder` (`*.yaml`), sorted by file name, each parsed or with its error.
pub fn list(folder: &Path) -> Vec<(PathBuf, Result<Manifest, SpecError>)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(folder)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let parsed = Manifest::load(&f);
            (f, parsed)
        })
        .collect()
}

/// `a/b/../c/./d` → `a/c/d`, without touching the file system (the path may not exist yet, and
/// a canonical absolute path would make run ids depend on where the project is checked out).
pub fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                let can_pop = matches!(out.components().next_back(), Some(Component::Normal(_)));
                if can_pop {
                    out.pop();
                } else {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    out
}
