//! Grid file v1: a name, a base config, axes expanded as a cartesian product, and seeds.
//!
//! ```text
//! name: quick
//! base: { train: { epochs: 5 } }
//! axes:
//!   model.name: [r_resnet, r_tcn]   # a dotted key path into the run config, and its values
//! seeds: [1, 2]
//! ```

use super::locate::{KeyPath, Segment, key_text, locate};
use super::manifest::{self, Manifest};
use super::{DEFAULTS_NAME, DEFAULTS_YAML, RunSpec, SpecError};
use serde::Deserialize;
use serde_yaml::{Mapping, Value};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The grid file as written (unknown top-level keys rejected).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    base: Option<Mapping>,
    #[serde(default)]
    axes: Option<Mapping>,
    #[serde(default = "default_seeds")]
    seeds: Vec<u64>,
    /// How the sweep is carried out (not part of any RunId).
    #[serde(default)]
    policy: super::Policy,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// One axis: a key path into the run config and the values it takes, in file order.
#[derive(Debug, Clone)]
pub struct Axis {
    /// The key as written, e.g. `model.name`.
    pub key: String,
    pub path: Vec<String>,
    pub values: Vec<Value>,
}

/// A parsed grid: structure checked, values not yet resolved (see [`Grid::resolve`]).
#[derive(Debug, Clone)]
pub struct Grid {
    pub file: PathBuf,
    pub source: String,
    pub name: String,
    pub description: String,
    pub base: Value,
    pub axes: Vec<Axis>,
    pub seeds: Vec<u64>,
    pub policy: super::Policy,
    /// Dataset manifests already read, as config layers, by reference: a 10,000-run plan
    /// resolves 10,000 times and reads each manifest once.
    manifests: Arc<Mutex<HashMap<String, Value>>>,
}

impl Grid {
    /// Reads and parses a grid file.
    pub fn load(file: &Path) -> Result<Grid, SpecError> {
        let source = std::fs::read_to_string(file).map_err(|e| {
            SpecError::new(
                file,
                None,
                KeyPath::default(),
                format!("failed to read the grid file: {e}"),
            )
        })?;
        Grid::parse(file, source)
    }

    /// Parses grid text; `file` is only used to name the source in errors.
    pub fn parse(file: &Path, source: String) -> Result<Grid, SpecError> {
        let deserializer = serde_yaml::Deserializer::from_str(&source);
        let wire: GridFile = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let key_path = KeyPath::from_serde_path(e.path());
            let inner = e.into_inner();
            let position = inner.location().map(|l| (l.line(), l.column()));
            SpecError::new(file, position, key_path, strip_position(&inner.to_string()))
        })?;
        let at = |path: KeyPath, message: String| {
            let position = locate(&source, &path);
            SpecError::new(file, position, path, message)
        };

        if !is_safe_name(&wire.name) {
            return Err(at(
                KeyPath::keys(["name"]),
                format!(
                    "expected a name of letters, digits, '_', '-' or '.' (not starting with '.'), got {:?}; \
                     it names the results and report directories",
                    wire.name
                ),
            ));
        }
        if wire.seeds.is_empty() {
            return Err(at(
                KeyPath::keys(["seeds"]),
                "expected at least one seed".into(),
            ));
        }
        for (i, seed) in wire.seeds.iter().enumerate() {
            if wire.seeds[..i].contains(seed) {
                let path = KeyPath::keys(["seeds"]).child(Segment::Index(i));
                return Err(at(path, format!("seed {seed} is listed twice")));
            }
        }

        let mut axes = Vec::new();
        for (key, values) in wire.axes.unwrap_or_default() {
            let Some(key) = key_text(&key) else {
                return Err(at(
                    KeyPath::keys(["axes"]),
                    "expected axis names to be dotted key paths".into(),
                ));
            };
            let axis_path = KeyPath::keys(["axes", key.as_str()]);
            let path: Vec<String> = key.split('.').map(str::to_string).collect();
            if path.iter().any(|p| p.is_empty()) || key == "seed" {
                let why = if key == "seed" {
                    "the seed is not an axis: list seeds under `seeds:`".to_string()
                } else {
                    format!("expected a dotted key path such as `model.name`, got {key:?}")
                };
                return Err(at(axis_path, why));
            }
            let Value::Sequence(values) = values else {
                return Err(at(
                    axis_path,
                    "expected a list of values for this axis".into(),
                ));
            };
            if values.is_empty() {
                return Err(at(
                    axis_path,
                    "this axis has no values: an empty axis would plan no runs".into(),
                ));
            }
            axes.push(Axis { key, path, values });
        }

        Ok(Grid {
            file: file.to_path_buf(),
            name: wire.name,
            description: wire.description,
            base: Value::Mapping(wire.base.unwrap_or_default()),
            axes,
            seeds: wire.seeds,
            policy: wire.policy,
            source,
            manifests: Arc::default(),
        })
    }

    /// Resolves one point of the grid: defaults ⊕ base ⊕ the chosen value of each axis ⊕ seed.
    /// `choice[i]` indexes `self.axes[i].values`.
    /// A `dataset.manifest` chosen by the base or an axis adds the manifest's layer between the
    /// defaults and the base.
    pub fn resolve(&self, choice: &[usize], seed: u64) -> Result<RunSpec, SpecError> {
        let mut config = self.layers(None, choice, seed);
        let reference = config
            .get("dataset")
            .and_then(|d| d.get("manifest"))
            .and_then(Value::as_str)
            .map(str::to_string);
        if let Some(reference) = reference {
            let layer = self.manifest_layer(&reference, choice)?;
            config = self.layers(Some(layer), choice, seed);
        }

        let spec: RunSpec = serde_path_to_error::deserialize(config).map_err(|e| {
            let path = KeyPath::from_serde_path(e.path());
            self.error_at(choice, path, strip_position(&e.into_inner().to_string()))
        })?;
        spec.validate().map_err(|e| {
            let path = KeyPath(
                e.path
                    .split('.')
                    .map(|k| Segment::Key(k.to_string()))
                    .collect(),
            );
            self.error_at(choice, path, e.message)
        })?;
        Ok(spec)
    }

    /// defaults ⊕ manifest ⊕ base ⊕ axis values ⊕ seed.
    fn layers(&self, manifest: Option<Value>, choice: &[usize], seed: u64) -> Value {
        let mut config = defaults_value();
        if let Some(layer) = manifest {
            merge(&mut config, layer);
        }
        merge(&mut config, self.base.clone());
        for (axis, &index) in self.axes.iter().zip(choice) {
            set_path(&mut config, &axis.path, axis.values[index].clone());
        }
        set_path(
            &mut config,
            &["seed".to_string()],
            Value::Number(seed.into()),
        );
        config
    }

    /// The config layer of the manifest `reference`, read once per grid.
    fn manifest_layer(&self, reference: &str, choice: &[usize]) -> Result<Value, SpecError> {
        let mut cache = self.manifests.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(layer) = cache.get(reference) {
            return Ok(layer.clone());
        }
        let file = manifest::find(reference, &self.file).map_err(|message| {
            self.error_at(choice, KeyPath::keys(["dataset", "manifest"]), message)
        })?;
        let parsed = Manifest::load(&file)?;
        let layer = parsed.overlay(file.parent().unwrap_or(Path::new("")));
        cache.insert(reference.to_string(), layer.clone());
        Ok(layer)
    }

    /// Maps a path in the resolved run config back to where the user wrote that value: an axis
    /// value if an axis set it, else the grid's base, else the key's parent in the file.
    pub fn error_at(&self, choice: &[usize], run_path: KeyPath, message: String) -> SpecError {
        let keys: Vec<&str> = run_path
            .0
            .iter()
            .map_while(|s| match s {
                Segment::Key(k) => Some(k.as_str()),
                Segment::Index(_) => None,
            })
            .collect();
        // Later axes win over earlier ones in `resolve`, so look for the last axis that covers it.
        for (axis, &index) in self.axes.iter().zip(choice).rev() {
            let covers =
                axis.path.len() <= keys.len() && axis.path.iter().zip(&keys).all(|(a, b)| a == b);
            if covers {
                let rest = KeyPath(run_path.0[axis.path.len()..].to_vec());
                let in_file = KeyPath::keys(["axes", axis.key.as_str()])
                    .child(Segment::Index(index))
                    .join(&rest);
                let position = locate(&self.source, &in_file);
                return SpecError::new(&self.file, position, in_file, message);
            }
        }
        let in_file = KeyPath::keys(["base"]).join(&run_path);
        let position = locate(&self.source, &in_file);
        SpecError::new(&self.file, position, in_file, message)
    }
}

/// The embedded defaults as a YAML tree, parsed once per process (a 10,000-run plan resolves
/// 10,000 times). A parse failure is caught by the test suite (`defaults_parse_and_validate`).
pub fn defaults_value() -> Value {
    static DEFAULTS: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    DEFAULTS
        .get_or_init(|| {
            serde_yaml::from_str(DEFAULTS_YAML)
                .unwrap_or_else(|e| panic!("{DEFAULTS_NAME} does not parse: {e}"))
        })
        .clone()
}

/// Deep merge: mappings merge key by key, anything else replaces.
pub fn merge(target: &mut Value, overlay: Value) {
    match (target, overlay) {
        (Value::Mapping(target), Value::Mapping(overlay)) => {
            for (key, value) in overlay {
                match target.get_mut(&key) {
                    Some(existing) => merge(existing, value),
                    None => {
                        target.insert(key, value);
                    }
                }
            }
        }
        (target, overlay) => *target = overlay,
    }
}

/// Merges `value` at a dotted path, creating mappings on the way (so an axis value that is a
/// mapping merges into the defaults instead of replacing them).
pub fn set_path(root: &mut Value, path: &[String], value: Value) {
    let mut node = root;
    for key in path {
        if !node.is_mapping() {
            *node = Value::Mapping(Mapping::new());
        }
        let Value::Mapping(map) = node else {
            unreachable!()
        };
        node = map.entry(Value::String(key.clone())).or_insert(Value::Null);
    }
    if node.is_null() {
        *node = value;
    } else {
        merge(node, value);
    }
}

/// serde_yaml appends " at line X column Y" to messages; we print the position ourselves.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

/// A name that is safe as a single path component.
pub fn is_safe_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 100
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}
