//! Resolving one point of a grid into a run config: the layers (defaults, the dataset manifest,
//! the selected presets, the base, the point's values, its seed) merged in order, deserialised
//! and validated.

use super::super::locate::{KeyPath, Segment, locate};
use super::super::manifest::{self, Manifest};
use super::super::yaml_limits::error_text;
use super::super::{DEFAULTS_NAME, DEFAULTS_YAML, PRESETS_NAME, PRESETS_YAML, RunSpec, SpecError};
use super::{Grid, PRESET_KEY, Preset};
use crate::spec::locate::key_text;
use serde_yaml::{Mapping, Value};
use std::collections::BTreeMap;
use std::path::Path;

impl Grid {
    /// Checks this file's own claims (the last `own` of [`Grid::claims`]): their keys against
    /// the config language, their values against the grid's first run config, so that
    /// `model.name=ctn` is refused here, not silently matched by nothing. (Where that run does
    /// not resolve, the plan refuses the grid for it; the keys are still checked.)
    pub(super) fn check_claims(&self, own: usize) -> Result<(), SpecError> {
        let first = vec![0; self.axes.len()];
        let sample = self.resolve(&first, self.seeds[0]).ok();
        let inherited = self.claims.len() - own;
        for (i, claim) in self.claims.iter().enumerate().skip(inherited) {
            if let Err((path, message)) = super::super::claims::check(claim, sample.as_ref()) {
                let in_file = KeyPath::keys(["claims"])
                    .child(Segment::Index(i - inherited))
                    .join(&path);
                let position = locate(&self.source, &in_file);
                return Err(SpecError::new(&self.file, position, in_file, message));
            }
        }
        Ok(())
    }

    /// Resolves one point of the grid: defaults ⊕ base ⊕ the chosen value of each axis ⊕ seed.
    /// `choice[i]` indexes `self.axes[i].values`.
    /// A `dataset.manifest` chosen by the base or an axis adds the manifest's layer between the
    /// defaults and the base.
    pub fn resolve(&self, choice: &[usize], seed: u64) -> Result<RunSpec, SpecError> {
        let values: Vec<(&[String], &Value)> = self
            .axes
            .iter()
            .zip(choice)
            .map(|(axis, &i)| (axis.path.as_slice(), &axis.values[i]))
            .collect();
        self.resolve_values(&values, seed, &|path, message| {
            self.error_at(choice, path, message)
        })
    }

    /// Resolves the runs of `include[index]`: defaults ⊕ base ⊕ the entry's values ⊕ seed.
    pub fn resolve_include(&self, index: usize, seed: u64) -> Result<RunSpec, SpecError> {
        let include = &self.includes[index];
        let values: Vec<(&[String], &Value)> = include
            .values
            .iter()
            .map(|(_, path, value)| (path.as_slice(), value))
            .collect();
        self.resolve_values(&values, seed, &|path, message| {
            self.include_error_at(index, path, message)
        })
    }

    fn resolve_values(
        &self,
        values: &[(&[String], &Value)],
        seed: u64,
        error_at: &dyn Fn(KeyPath, String) -> SpecError,
    ) -> Result<RunSpec, SpecError> {
        // The presets and the manifest are chosen by the upper layers, and a preset may choose
        // the manifest: select the presets first, then the manifest under them.
        let mut config = self.layers(&[], values, seed);
        let mut extra = self.preset_layers(&config, error_at)?;
        if !extra.is_empty() {
            config = self.layers(&extra, values, seed);
        }
        let reference = config
            .get("dataset")
            .and_then(|d| d.get("manifest"))
            .and_then(Value::as_str)
            .map(str::to_string);
        if let Some(reference) = reference {
            extra.insert(0, self.manifest_layer(&reference, error_at)?);
            config = self.layers(&extra, values, seed);
        }
        if let Value::Mapping(map) = &mut config {
            map.remove(PRESET_KEY);
        }
        self.resolve_test_on(&mut config, error_at)?;

        let spec: RunSpec = serde_path_to_error::deserialize(config).map_err(|e| {
            let path = KeyPath::from_serde_path(e.path());
            error_at(path, error_text(&e.into_inner().to_string()))
        })?;
        spec.validate()
            .map_err(|e| error_at(KeyPath::keys(e.path.split('.')), e.message))?;
        if let Some(test) = &spec.test_on {
            // The test dataset's settings are checked as a training dataset's would be.
            let as_trained = RunSpec {
                dataset: test.dataset.clone(),
                test_on: None,
                ..spec.clone()
            };
            as_trained.validate().map_err(|e| {
                error_at(
                    KeyPath::keys(["test_on"]),
                    format!(
                        "the test dataset `{}`: {}: {}",
                        test.manifest, e.path, e.message
                    ),
                )
            })?;
        }
        Ok(spec)
    }

    /// `test_on: NAME` becomes the dataset it names: the manifest's dataset layer over the
    /// defaults' (none of the grid's own `dataset:` settings, which are the training
    /// dataset's), split with the run's `dataset.seed`.
    fn resolve_test_on(
        &self,
        config: &mut Value,
        error_at: &dyn Fn(KeyPath, String) -> SpecError,
    ) -> Result<(), SpecError> {
        let at = || KeyPath::keys(["test_on"]);
        let Some(map) = config.as_mapping_mut() else {
            return Ok(());
        };
        let reference = match map.get("test_on") {
            None | Some(Value::Null) => return Ok(()),
            Some(Value::String(text)) if !text.trim().is_empty() => text.clone(),
            Some(_) => {
                return Err(error_at(
                    at(),
                    "expected the name or path of a dataset manifest (datasets/<name>.yaml), or \
                     null for the training dataset"
                        .into(),
                ));
            }
        };
        let layer = self.manifest_layer_at(&reference, at(), error_at)?;
        let mut dataset = defaults_value()
            .get("dataset")
            .cloned()
            .expect("the defaults have a dataset");
        if let Some(own) = layer.get("dataset") {
            merge(&mut dataset, own.clone());
        }
        let seed = map
            .get("dataset")
            .and_then(|d| d.get("seed"))
            .cloned()
            .unwrap_or(Value::Null);
        if let Some(dataset) = dataset.as_mapping_mut() {
            dataset.insert("manifest".into(), Value::String(reference.clone()));
            dataset.insert("seed".into(), seed);
        }
        let mut test = Mapping::new();
        test.insert("manifest".into(), Value::String(reference));
        test.insert("dataset".into(), dataset);
        map.insert("test_on".into(), Value::Mapping(test));
        Ok(())
    }

    /// defaults ⊕ extra (the manifest, the presets) ⊕ base ⊕ point values ⊕ seed.
    fn layers(&self, extra: &[Value], values: &[(&[String], &Value)], seed: u64) -> Value {
        let mut config = defaults_value();
        for layer in extra {
            merge(&mut config, layer.clone());
        }
        merge(&mut config, self.base.clone());
        for (path, value) in values {
            set_path(&mut config, path, (*value).clone());
        }
        set_path(
            &mut config,
            &["seed".to_string()],
            Value::Number(seed.into()),
        );
        config
    }

    /// The layers of the presets a config selects (`preset: NAME` or a list of names, applied
    /// in order).
    fn preset_layers(
        &self,
        config: &Value,
        error_at: &dyn Fn(KeyPath, String) -> SpecError,
    ) -> Result<Vec<Value>, SpecError> {
        let names: Vec<&Value> = match config.get(PRESET_KEY) {
            None | Some(Value::Null) => return Ok(Vec::new()),
            Some(Value::Sequence(names)) => names.iter().collect(),
            Some(name) => vec![name],
        };
        let known = || self.presets.keys().cloned().collect::<Vec<_>>().join(", ");
        names
            .into_iter()
            .map(|name| {
                let Some(text) = name.as_str() else {
                    return Err(error_at(
                        KeyPath::keys([PRESET_KEY]),
                        format!(
                            "expected a preset name or a list of names; known: {}",
                            known()
                        ),
                    ));
                };
                match self.presets.get(text) {
                    Some(preset) => Ok(preset.layer.clone()),
                    None => Err(error_at(
                        KeyPath::keys([PRESET_KEY]),
                        format!("unknown preset `{text}`; known: {}", known()),
                    )),
                }
            })
            .collect()
    }

    /// The config layer of the manifest `reference`, read once per grid; a `roots:` entry for
    /// the manifest's name replaces its root.
    pub(super) fn manifest_layer(
        &self,
        reference: &str,
        error_at: &dyn Fn(KeyPath, String) -> SpecError,
    ) -> Result<Value, SpecError> {
        self.manifest_layer_at(reference, KeyPath::keys(["dataset", "manifest"]), error_at)
    }

    /// [`Grid::manifest_layer`] for a manifest named at `at` (`dataset.manifest`, `test_on`).
    fn manifest_layer_at(
        &self,
        reference: &str,
        at: KeyPath,
        error_at: &dyn Fn(KeyPath, String) -> SpecError,
    ) -> Result<Value, SpecError> {
        let mut cache = self.manifests.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(layer) = cache.get(reference) {
            return Ok(layer.clone());
        }
        let file =
            manifest::find(reference, &self.file).map_err(|e| error_at(at, e.to_string()))?;
        let parsed = Manifest::load(&file)?;
        let mut layer = parsed.overlay(file.parent().unwrap_or(Path::new("")));
        if let Some(root) = self.roots.get(&parsed.name) {
            set_path(
                &mut layer,
                &["dataset".to_string(), "root".to_string()],
                Value::String(root.path.clone()),
            );
        }
        cache.insert(reference.to_string(), layer.clone());
        Ok(layer)
    }

    /// The `roots:` names (grid or command line) that no run's manifest has: most likely a
    /// misspelt name, which would otherwise be ignored without a word. Also returns the
    /// manifest names the runs use.
    pub fn unused_roots<'a>(
        &self,
        specs: impl IntoIterator<Item = &'a RunSpec>,
    ) -> (Vec<String>, Vec<String>) {
        let mut used: Vec<String> = Vec::new();
        let mut references: Vec<&str> = Vec::new();
        for spec in specs {
            if let Some(reference) = spec.dataset.manifest.as_deref()
                && !references.contains(&reference)
            {
                references.push(reference);
                let name = manifest::find(reference, &self.file)
                    .ok()
                    .and_then(|file| Manifest::load(&file).ok())
                    .map(|m| m.name);
                if let Some(name) = name
                    && !used.contains(&name)
                {
                    used.push(name);
                }
            }
        }
        let unused = self
            .roots
            .keys()
            .filter(|name| !used.contains(name))
            .cloned()
            .collect();
        (unused, used)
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

/// The built-in presets (`src/spec/presets.yaml`), parsed once per process. A parse failure is
/// caught by the test suite.
pub(super) fn builtin_presets() -> BTreeMap<String, Preset> {
    static PRESETS: std::sync::OnceLock<BTreeMap<String, Preset>> = std::sync::OnceLock::new();
    PRESETS
        .get_or_init(|| {
            let map: Mapping = serde_yaml::from_str(PRESETS_YAML)
                .unwrap_or_else(|e| panic!("{PRESETS_NAME} does not parse: {e}"));
            map.into_iter()
                .map(|(name, layer)| {
                    let name = key_text(&name).expect("preset names are strings");
                    if let Err((path, message)) = check_preset(&layer) {
                        panic!("{PRESETS_NAME}: preset `{name}` at `{path}`: {message}");
                    }
                    (
                        name,
                        Preset {
                            layer,
                            written_in: None,
                        },
                    )
                })
                .collect()
        })
        .clone()
}

/// Checks that a preset's keys are config keys with values of the right type: it is laid over
/// the defaults and deserialised. Errors give the path inside the preset.
pub(super) fn check_preset(layer: &Value) -> Result<(), (KeyPath, String)> {
    if !layer.is_mapping() {
        return Err((KeyPath::default(), "expected a mapping of settings".into()));
    }
    if layer.get(PRESET_KEY).is_some() {
        return Err((
            KeyPath::keys([PRESET_KEY]),
            "a preset cannot select other presets; list several in `preset: [a, b]`".into(),
        ));
    }
    let mut config = defaults_value();
    merge(&mut config, layer.clone());
    if let Value::Mapping(map) = &mut config {
        map.remove(PRESET_KEY);
    }
    // Only names and types here: range and combination checks (`loss: ivl` is right for R-TCN,
    // wrong for R-ResNet) wait for the runs that select the preset, whose errors point back at
    // the preset's value (`preset_error_at`).
    serde_path_to_error::deserialize::<_, RunSpec>(config)
        .map(|_| ())
        .map_err(|e| {
            let path = KeyPath::from_serde_path(e.path());
            (path, error_text(&e.into_inner().to_string()))
        })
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
        // Always a mapping here (made one just above); the other arm keeps the node as it is.
        node = match node {
            Value::Mapping(map) => map.entry(Value::String(key.clone())).or_insert(Value::Null),
            other => other,
        };
    }
    if node.is_null() {
        *node = value;
    } else {
        merge(node, value);
    }
}
