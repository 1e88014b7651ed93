//! Grid files: a name, a base config, axes expanded as a cartesian product, zip groups (lists
//! that advance together), exclude and include rules, seeds, `extends:` another grid file, and
//! `key=value` overrides from the command line.
//!
//! ```text
//! extends: base.yaml                # optional: start from that grid (this file wins)
//! name: quick
//! base: { train: { epochs: 5 } }
//! axes:
//!   model.name: [r_resnet, r_tcn]   # a dotted key path into the run config, and its values
//! zip:                              # each group is one axis whose lists advance together
//!   - { train.lr: [1e-3, 5e-4], train.batch_size: [64, 128] }
//! exclude:                          # drop the combinations that match every key of a rule
//!   - { model.name: r_tcn, train.lr: 1e-3 }
//!   - { model.name: [sins, pdr], loss: [ivl, cnl] }   # a list matches any of its values
//! include:                          # add runs: base ⊕ these values (× every seed)
//!   - { model.name: ctin, loss: ivl_cnl }
//! presets:                          # named bundles of settings, selected by `preset:`
//!   short: { train: { epochs: 5 } }
//! roots: { ridi: /data/RIDI }       # where a manifest's dataset lives on this machine
//! seeds: [1, 2]
//! ```
//!
//! Layers of one run, last wins: defaults, the dataset manifest, the selected presets, the base,
//! the run's axis (or include) values, its seed.

use super::locate::{KeyPath, Segment, key_text, locate};
use super::manifest::{self, Manifest};
use super::yaml_limits::{self, error_text};
use super::{DEFAULTS_NAME, DEFAULTS_YAML, PRESETS_NAME, PRESETS_YAML, RunSpec, SpecError};
use serde::Deserialize;
use serde_yaml::{Mapping, Value};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The grid file as written (unknown top-level keys rejected).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    /// Another grid file this one builds on (relative to this file's folder).
    #[serde(default)]
    extends: Option<String>,
    /// Required unless the extended grid has one.
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    description: String,
    #[serde(default)]
    base: Option<Mapping>,
    #[serde(default)]
    axes: Option<Mapping>,
    #[serde(default)]
    zip: Vec<Mapping>,
    #[serde(default)]
    exclude: Vec<Mapping>,
    #[serde(default)]
    include: Vec<Mapping>,
    /// Named presets (name → settings), added to the built-in ones and the extended grid's.
    #[serde(default)]
    presets: Option<Mapping>,
    /// Dataset roots by manifest name, replacing the manifests' own `root:` on this machine.
    #[serde(default)]
    roots: Option<BTreeMap<String, String>>,
    /// Default `[0]` (or the extended grid's).
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    /// How the sweep is carried out (not part of any RunId); default the extended grid's.
    #[serde(default)]
    policy: Option<super::Policy>,
    /// Conclusions to check (see `spec::claims`), after the extended grid's.
    #[serde(default)]
    claims: Vec<super::ClaimSpec>,
}

/// A grid file's path and text, to point errors at what was written where.
#[derive(Debug)]
pub struct GridSource {
    pub file: PathBuf,
    pub text: String,
}

/// How many grids an `extends:` chain may stack (a cycle is refused before this).
const MAX_EXTENDS: usize = 16;

/// One axis: a key path into the run config and the values it takes, in file order.
#[derive(Debug, Clone)]
pub struct Axis {
    /// The key as written, e.g. `model.name`.
    pub key: String,
    pub path: Vec<String>,
    pub values: Vec<Value>,
    /// Where its list is written (`axes.model.name`, `zip[0].train.lr`); `None` when it came
    /// from a command-line override.
    pub origin: Option<KeyPath>,
    /// The grid file that wrote it (this one, or one it extends).
    pub written_in: Arc<GridSource>,
    /// The zip group it advances with, if any.
    pub zip_group: Option<usize>,
}

/// An `include:` entry: extra runs with these values over the base.
#[derive(Debug, Clone)]
pub struct Include {
    /// (key as written, its path, value), in file order.
    pub values: Vec<(String, Vec<String>, Value)>,
    /// Its index under `include:` in the file that wrote it.
    pub index: usize,
    pub written_in: Arc<GridSource>,
}

/// A named preset: a config layer selected by `preset: NAME`.
#[derive(Debug, Clone)]
pub struct Preset {
    pub layer: Value,
    /// The grid file that defined it; `None` for a built-in one.
    pub written_in: Option<Arc<GridSource>>,
}

/// A dataset folder given for a manifest (`roots:` or `roots.NAME=PATH`).
#[derive(Debug, Clone)]
pub struct Root {
    pub path: String,
    /// The grid file that gave it; `None` for the command line.
    pub written_in: Option<Arc<GridSource>>,
}

/// The config key that selects presets (a name or a list of names); never part of a RunSpec.
pub const PRESET_KEY: &str = "preset";

/// A value set on the command line (`key=value`), for error messages.
#[derive(Debug, Clone)]
struct Override {
    path: Vec<String>,
    text: String,
}

/// Where command-line overrides are reported from.
pub const COMMAND_LINE: &str = "<command line>";

/// A parsed grid: structure checked, values not yet resolved (see [`Grid::resolve`]).
#[derive(Debug, Clone)]
pub struct Grid {
    pub file: PathBuf,
    pub source: String,
    pub name: String,
    pub description: String,
    pub base: Value,
    pub axes: Vec<Axis>,
    /// `exclude:` rules: conditions (axis index, the values that match) that all hold.
    pub excludes: Vec<Vec<(usize, Vec<Value>)>>,
    pub includes: Vec<Include>,
    pub seeds: Vec<u64>,
    pub policy: super::Policy,
    /// The claims to give a verdict in the report: the extended grid's, then this one's.
    pub claims: Vec<super::ClaimSpec>,
    /// Every preset this grid can select: built-in, inherited, its own.
    pub presets: BTreeMap<String, Preset>,
    /// Dataset roots by manifest name (grid `roots:` and `roots.NAME=PATH` overrides).
    pub roots: BTreeMap<String, Root>,
    overrides: Vec<Override>,
    /// The `base:` this file wrote (without what it inherited), and the grid it extends: a
    /// base value's error points at the file that set it.
    own_base: Value,
    parent: Option<Arc<Grid>>,
    /// Dataset manifests already read, as config layers, by reference: a 10,000-run plan
    /// resolves 10,000 times and reads each manifest once.
    manifests: Arc<Mutex<HashMap<String, Value>>>,
}

impl Grid {
    /// Reads and parses a grid file.
    pub fn load(file: &Path) -> Result<Grid, SpecError> {
        Grid::load_in_chain(file, &[])
    }

    /// `chain`: the files that extend this one, innermost last (to refuse cycles).
    fn load_in_chain(file: &Path, chain: &[PathBuf]) -> Result<Grid, SpecError> {
        let source = super::locate::read_spec_file(file, "grid file")?;
        Grid::parse_in_chain(file, source, chain)
    }

    /// Parses grid text; `file` names the source in errors and anchors `extends:`.
    pub fn parse(file: &Path, source: String) -> Result<Grid, SpecError> {
        Grid::parse_in_chain(file, source, &[])
    }

    fn parse_in_chain(file: &Path, source: String, chain: &[PathBuf]) -> Result<Grid, SpecError> {
        super::locate::refuse_foreign_line_breaks(file, &source)?;
        let wire: GridFile = yaml_limits::deserialize(&source).map_err(|e| {
            let mut key_path = KeyPath::from_serde_path(e.path());
            // A key path as deep as the nesting limit says nothing a shorter one does not.
            key_path.0.truncate(MAX_SHOWN_DEPTH);
            let inner = e.into_inner();
            let position = inner
                .location()
                .map(|l| (l.line(), l.column()))
                .or_else(|| {
                    // Limit errors come without a position: that of the key's first two levels.
                    let outer = KeyPath(key_path.0.iter().take(2).cloned().collect());
                    (!outer.0.is_empty())
                        .then(|| locate(&source, &outer))
                        .flatten()
                });
            SpecError::new(
                file,
                position,
                key_path,
                yaml_limits::explain_limit(&error_text(&inner.to_string()), "grid"),
            )
        })?;
        let at = |path: KeyPath, message: String| {
            let position = locate(&source, &path);
            SpecError::new(file, position, path, message)
        };

        let parent = match &wire.extends {
            None => None,
            Some(reference) => {
                let parent_file = file.parent().unwrap_or(Path::new("")).join(reference);
                let here = file.canonicalize().unwrap_or_else(|_| file.to_path_buf());
                let there = parent_file
                    .canonicalize()
                    .unwrap_or_else(|_| parent_file.clone());
                if there == here || chain.contains(&there) {
                    return Err(at(
                        KeyPath::keys(["extends"]),
                        format!(
                            "{} extends itself (through {})",
                            parent_file.display(),
                            reference
                        ),
                    ));
                }
                if chain.len() >= MAX_EXTENDS {
                    return Err(at(
                        KeyPath::keys(["extends"]),
                        format!("more than {MAX_EXTENDS} grids extend one another"),
                    ));
                }
                let mut longer = chain.to_vec();
                longer.push(here);
                Some(Arc::new(Grid::load_in_chain(&parent_file, &longer)?))
            }
        };
        let name = match (wire.name, &parent) {
            (Some(name), _) => name,
            (None, Some(parent)) => parent.name.clone(),
            (None, None) => {
                return Err(at(KeyPath::default(), "missing field `name`".into()));
            }
        };
        let seeds = wire
            .seeds
            .or_else(|| parent.as_ref().map(|p| p.seeds.clone()))
            .unwrap_or_else(|| vec![0]);
        let policy = wire
            .policy
            .or_else(|| parent.as_ref().map(|p| p.policy.clone()))
            .unwrap_or_default();
        if let Err((key, message)) = policy.validate() {
            return Err(at(KeyPath::keys(["policy", key]), message));
        }
        let own_claims = wire.claims.len();
        let mut claims = parent
            .as_ref()
            .map(|p| p.claims.clone())
            .unwrap_or_default();
        claims.extend(wire.claims.iter().cloned());
        let written_in = Arc::new(GridSource {
            file: file.to_path_buf(),
            text: source.clone(),
        });

        if !is_safe_name(&name) {
            return Err(at(
                KeyPath::keys(["name"]),
                format!(
                    "expected a name of letters, digits, '_', '-' or '.' (not starting with '.'), got {:?}; \
                     it names the results and report directories",
                    name
                ),
            ));
        }
        if seeds.is_empty() {
            return Err(at(
                KeyPath::keys(["seeds"]),
                "expected at least one seed".into(),
            ));
        }
        for (i, seed) in seeds.iter().enumerate() {
            if seeds[..i].contains(seed) {
                let path = KeyPath::keys(["seeds"]).child(Segment::Index(i));
                return Err(at(path, format!("seed {seed} is listed twice")));
            }
        }

        // An extending grid starts from its parent's axes and rules; an axis of the same key
        // replaces the parent's in place.
        let mut axes: Vec<Axis> = parent.as_ref().map(|p| p.axes.clone()).unwrap_or_default();
        let mut inherited: Vec<bool> = vec![true; axes.len()];
        let zip_offset = axes
            .iter()
            .filter_map(|a| a.zip_group)
            .max()
            .map_or(0, |g| g + 1);
        let add_axis = |axes: &mut Vec<Axis>,
                        inherited: &mut Vec<bool>,
                        key: &Value,
                        values: Value,
                        origin: KeyPath,
                        zip_group: Option<usize>|
         -> Result<(), SpecError> {
            let Some(key) = key_text(key) else {
                return Err(at(
                    origin,
                    "expected axis names to be dotted key paths".into(),
                ));
            };
            let axis_path = origin.clone().join(&KeyPath::keys([key.as_str()]));
            let path = axis_key_path(&key).map_err(|why| at(axis_path.clone(), why))?;
            let existing = axes.iter().position(|a| a.key == key);
            if let Some(i) = existing
                && !inherited[i]
            {
                return Err(at(axis_path, format!("`{key}` is already an axis")));
            }
            if let Some(i) = existing
                && (axes[i].zip_group.is_some() || zip_group.is_some())
            {
                return Err(at(
                    axis_path,
                    format!(
                        "`{key}` is an axis of the extended grid; a zip group can neither take it over nor be overridden here"
                    ),
                ));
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
            let axis = Axis {
                key,
                path,
                values,
                origin: Some(axis_path),
                written_in: written_in.clone(),
                zip_group,
            };
            match existing {
                Some(i) => {
                    axes[i] = axis;
                    inherited[i] = false;
                }
                None => {
                    axes.push(axis);
                    inherited.push(false);
                }
            }
            Ok(())
        };
        for (key, values) in wire.axes.unwrap_or_default() {
            add_axis(
                &mut axes,
                &mut inherited,
                &key,
                values,
                KeyPath::keys(["axes"]),
                None,
            )?;
        }
        for (g, group) in wire.zip.into_iter().enumerate() {
            let g = g + zip_offset;
            let origin = KeyPath::keys(["zip"]).child(Segment::Index(g));
            if group.is_empty() {
                return Err(at(
                    origin,
                    "expected a zip group of at least one key".into(),
                ));
            }
            for (key, values) in group {
                add_axis(
                    &mut axes,
                    &mut inherited,
                    &key,
                    values,
                    origin.clone(),
                    Some(g),
                )?;
            }
            let members: Vec<&Axis> = axes.iter().filter(|a| a.zip_group == Some(g)).collect();
            if let Some(other) = members
                .iter()
                .find(|a| a.values.len() != members[0].values.len())
            {
                return Err(at(
                    other.origin.clone().unwrap_or_default(),
                    format!(
                        "the lists of a zip group advance together and must be as long: `{}` has {} values, `{}` has {}",
                        members[0].key,
                        members[0].values.len(),
                        other.key,
                        other.values.len()
                    ),
                ));
            }
        }

        // The parent's rules still name its axes; values that an axis here no longer has can
        // never match, and a rule left with a condition no value meets goes.
        let mut excludes: Vec<Vec<(usize, Vec<Value>)>> = parent
            .as_ref()
            .map(|p| p.excludes.clone())
            .unwrap_or_default();
        keep_matchable(&mut excludes, &axes);
        for (r, rule) in wire.exclude.into_iter().enumerate() {
            let origin = KeyPath::keys(["exclude"]).child(Segment::Index(r));
            if rule.is_empty() {
                return Err(at(
                    origin,
                    "an empty exclude rule would drop every run".into(),
                ));
            }
            let mut conditions = Vec::new();
            for (key, value) in rule {
                let key = key_text(&key).unwrap_or_default();
                let path = origin.clone().join(&KeyPath::keys([key.as_str()]));
                let Some(index) = axes.iter().position(|a| a.key == key) else {
                    return Err(at(
                        path,
                        format!("`{key}` is not an axis: an exclude rule names axis values"),
                    ));
                };
                // A list matches any of its values, unless the list is itself a value of the
                // axis (an axis over lists, such as `model.r_tcn.channels`).
                let values = match value {
                    Value::Sequence(items)
                        if !axes[index].values.contains(&Value::Sequence(items.clone())) =>
                    {
                        items
                    }
                    value => vec![value],
                };
                if values.is_empty() {
                    return Err(at(path, "an empty list matches no value".into()));
                }
                if let Some(stray) = values.iter().find(|v| !axes[index].values.contains(v)) {
                    return Err(at(
                        path,
                        format!(
                            "{} is not one of the values of axis `{key}`, so this rule would never match it",
                            super::value_text(stray)
                        ),
                    ));
                }
                conditions.push((index, values));
            }
            excludes.push(conditions);
        }

        let mut includes: Vec<Include> = parent
            .as_ref()
            .map(|p| p.includes.clone())
            .unwrap_or_default();
        for (i, entry) in wire.include.into_iter().enumerate() {
            let origin = KeyPath::keys(["include"]).child(Segment::Index(i));
            if entry.is_empty() {
                return Err(at(origin, "expected the values of the runs to add".into()));
            }
            let mut values = Vec::new();
            for (key, value) in entry {
                let key = key_text(&key).unwrap_or_default();
                let path = axis_key_path(&key)
                    .map_err(|why| at(origin.clone().join(&KeyPath::keys([key.as_str()])), why))?;
                values.push((key, path, value));
            }
            includes.push(Include {
                values,
                index: i,
                written_in: written_in.clone(),
            });
        }

        let mut presets = parent
            .as_ref()
            .map(|p| p.presets.clone())
            .unwrap_or_else(builtin_presets);
        for (name, layer) in wire.presets.unwrap_or_default() {
            let origin = KeyPath::keys(["presets"]);
            let Some(name) = key_text(&name).filter(|n| is_safe_name(n)) else {
                return Err(at(
                    origin,
                    "expected preset names of letters, digits, '_', '-' or '.'".into(),
                ));
            };
            let path = origin.join(&KeyPath::keys([name.as_str()]));
            check_preset(&layer).map_err(|(inner, message)| at(path.join(&inner), message))?;
            presets.insert(
                name,
                Preset {
                    layer,
                    written_in: Some(written_in.clone()),
                },
            );
        }
        let mut roots = parent.as_ref().map(|p| p.roots.clone()).unwrap_or_default();
        roots.extend(
            wire.roots
                .unwrap_or_default()
                .into_iter()
                .map(|(name, path)| {
                    let root = Root {
                        path,
                        written_in: Some(written_in.clone()),
                    };
                    (name, root)
                }),
        );

        let own_base = Value::Mapping(wire.base.unwrap_or_default());
        let mut base = parent
            .as_ref()
            .map(|p| p.base.clone())
            .unwrap_or_else(|| Value::Mapping(Mapping::new()));
        merge(&mut base, own_base.clone());
        let description = match (wire.description.is_empty(), &parent) {
            (true, Some(parent)) => parent.description.clone(),
            _ => wire.description,
        };
        let grid = Grid {
            file: file.to_path_buf(),
            name,
            description,
            base,
            axes,
            excludes,
            includes,
            seeds,
            policy,
            claims,
            presets,
            roots,
            overrides: Vec::new(),
            own_base,
            parent,
            source,
            manifests: Arc::default(),
        };
        grid.check_claims(own_claims)?;
        Ok(grid)
    }

    /// Checks this file's own claims (the last `own` of [`Grid::claims`]): their keys against
    /// the config language, their values against the grid's first run config, so that
    /// `model.name=ctn` is refused here, not silently matched by nothing. (Where that run does
    /// not resolve, the plan refuses the grid for it; the keys are still checked.)
    fn check_claims(&self, own: usize) -> Result<(), SpecError> {
        let first = vec![0; self.axes.len()];
        let sample = self.resolve(&first, self.seeds[0]).ok();
        let inherited = self.claims.len() - own;
        for (i, claim) in self.claims.iter().enumerate().skip(inherited) {
            if let Err((path, message)) = super::claims::check(claim, sample.as_ref()) {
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

        let spec: RunSpec = serde_path_to_error::deserialize(config).map_err(|e| {
            let path = KeyPath::from_serde_path(e.path());
            error_at(path, error_text(&e.into_inner().to_string()))
        })?;
        spec.validate()
            .map_err(|e| error_at(KeyPath::keys(e.path.split('.')), e.message))?;
        Ok(spec)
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
    fn manifest_layer(
        &self,
        reference: &str,
        error_at: &dyn Fn(KeyPath, String) -> SpecError,
    ) -> Result<Value, SpecError> {
        let mut cache = self.manifests.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(layer) = cache.get(reference) {
            return Ok(layer.clone());
        }
        let file = manifest::find(reference, &self.file)
            .map_err(|message| error_at(KeyPath::keys(["dataset", "manifest"]), message))?;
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

    /// The dimensions the plan iterates, in order: each free axis alone, each zip group as one
    /// (its axes' indexes into `self.axes`).
    pub fn dimensions(&self) -> Vec<Vec<usize>> {
        let mut dimensions: Vec<Vec<usize>> = Vec::new();
        let mut groups: Vec<(usize, usize)> = Vec::new(); // (zip group, dimension)
        for (i, axis) in self.axes.iter().enumerate() {
            match axis.zip_group {
                None => dimensions.push(vec![i]),
                Some(g) => match groups.iter().find(|(group, _)| *group == g) {
                    Some(&(_, d)) => dimensions[d].push(i),
                    None => {
                        groups.push((g, dimensions.len()));
                        dimensions.push(vec![i]);
                    }
                },
            }
        }
        dimensions
    }

    /// True if an `exclude:` rule drops this choice of axis values.
    pub fn is_excluded(&self, choice: &[usize]) -> bool {
        self.excludes.iter().any(|rule| {
            rule.iter()
                .all(|(axis, values)| values.contains(&self.axes[*axis].values[choice[*axis]]))
        })
    }

    /// Applies `key=value` overrides (Hydra style): `key=a,b` sweeps (an axis, replacing one of
    /// the same key), `key=value` sets the base (and retires an axis of that key), `seeds=1,2`
    /// sets the seeds. Values are YAML scalars (`1e-4`, `true`, `ctin`) or a flow list / mapping
    /// in brackets.
    pub fn apply_overrides(&mut self, overrides: &[String]) -> Result<(), SpecError> {
        for text in overrides {
            let fail = |key: &str, message: String| {
                let path = if key.is_empty() {
                    KeyPath::default()
                } else {
                    KeyPath::keys([key])
                };
                SpecError::new(
                    Path::new(COMMAND_LINE),
                    None,
                    path,
                    format!("`{text}`: {message}"),
                )
            };
            let Some((key, value)) = text.split_once('=') else {
                return Err(fail("", "expected key=value (or key=a,b to sweep)".into()));
            };
            let key = key.trim();
            if let Some(name) = key.strip_prefix("roots.") {
                if !is_safe_name(name) || value.trim().is_empty() {
                    return Err(fail(
                        key,
                        "expected roots.MANIFEST=PATH, e.g. roots.ridi=/data/RIDI".into(),
                    ));
                }
                let root = Root {
                    path: value.trim().to_string(),
                    written_in: None,
                };
                self.roots.insert(name.to_string(), root);
                // Manifest layers already read carry the old root.
                self.manifests
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .clear();
                continue;
            }
            let values = override_values(value).map_err(|why| fail(key, why))?;
            if key == "seeds" {
                let seeds: Option<Vec<u64>> = values.iter().map(Value::as_u64).collect();
                match seeds {
                    Some(seeds) if !seeds.is_empty() => self.seeds = seeds,
                    _ => {
                        return Err(fail(
                            key,
                            "expected seeds as whole numbers, e.g. seeds=1,2,3".into(),
                        ));
                    }
                }
                continue;
            }
            let path = axis_key_path(key).map_err(|why| fail(key, why))?;
            let existing = self.axes.iter().position(|a| a.key == key);
            if let Some(index) = existing
                && self.axes[index].zip_group.is_some()
            {
                return Err(fail(
                    key,
                    "this key is in a zip group; change the group's lists in the grid file".into(),
                ));
            }
            if values.len() > 1 {
                let axis = Axis {
                    key: key.to_string(),
                    path,
                    values,
                    origin: None,
                    written_in: Arc::new(GridSource {
                        file: PathBuf::from(COMMAND_LINE),
                        text: String::new(),
                    }),
                    zip_group: None,
                };
                match existing {
                    Some(index) => {
                        self.axes[index] = axis;
                        // Exclude rules on old values that the new ones lack can never match.
                        keep_matchable(&mut self.excludes, &self.axes);
                    }
                    None => self.axes.push(axis),
                }
            } else {
                let value = values.into_iter().next().expect("one value");
                if let Some(index) = existing {
                    self.retire_axis(index, &value);
                }
                set_path(&mut self.base, &path, value);
                self.overrides.push(Override {
                    path,
                    text: text.clone(),
                });
            }
        }
        if self.excludes.iter().any(Vec::is_empty) {
            return Err(SpecError::new(
                Path::new(COMMAND_LINE),
                None,
                KeyPath::default(),
                "the overrides leave an exclude rule that matches every run",
            ));
        }
        Ok(())
    }

    /// Removes axis `index`, now fixed at `value`: exclude conditions on it hold or never do.
    fn retire_axis(&mut self, index: usize, value: &Value) {
        self.excludes
            .retain(|rule| rule.iter().all(|(a, v)| *a != index || v.contains(value)));
        for rule in &mut self.excludes {
            rule.retain(|(a, _)| *a != index);
            for (a, _) in rule.iter_mut() {
                if *a > index {
                    *a -= 1;
                }
            }
        }
        self.axes.remove(index);
    }

    /// A value set on the command line that covers `keys`, if any.
    fn override_covering(&self, keys: &[&str]) -> Option<&Override> {
        self.overrides
            .iter()
            .rev()
            .find(|o| o.path.len() <= keys.len() && o.path.iter().zip(keys).all(|(a, b)| a == b))
    }

    /// Maps a path in the resolved run config back to where the user wrote that value: an axis
    /// value if an axis set it, else a command-line override, else the grid's base, else the
    /// key's parent in the file.
    pub fn error_at(&self, choice: &[usize], run_path: KeyPath, message: String) -> SpecError {
        let keys = leading_keys(&run_path);
        // Later axes win over earlier ones in `resolve`, so look for the last axis that covers it.
        for (axis, &index) in self.axes.iter().zip(choice).rev() {
            let covers =
                axis.path.len() <= keys.len() && axis.path.iter().zip(&keys).all(|(a, b)| a == b);
            if covers {
                let Some(origin) = &axis.origin else {
                    return SpecError::new(
                        Path::new(COMMAND_LINE),
                        None,
                        run_path.clone(),
                        format!(
                            "`{}={}`: {message}",
                            axis.key,
                            super::value_text(&axis.values[index])
                        ),
                    );
                };
                let rest = KeyPath(run_path.0[axis.path.len()..].to_vec());
                let in_file = origin.clone().child(Segment::Index(index)).join(&rest);
                let written = &axis.written_in;
                let position = locate(&written.text, &in_file);
                return SpecError::new(&written.file, position, in_file, message);
            }
        }
        self.base_error_at(run_path, message)
    }

    /// Like [`Grid::error_at`], for the runs of `include[index]`.
    pub fn include_error_at(&self, index: usize, run_path: KeyPath, message: String) -> SpecError {
        let keys = leading_keys(&run_path);
        let include = &self.includes[index];
        for (key, path, _) in include.values.iter().rev() {
            if path.len() <= keys.len() && path.iter().zip(&keys).all(|(a, b)| a == b) {
                let rest = KeyPath(run_path.0[path.len()..].to_vec());
                let in_file = KeyPath::keys(["include"])
                    .child(Segment::Index(include.index))
                    .join(&KeyPath::keys([key.as_str()]))
                    .join(&rest);
                let written = &include.written_in;
                let position = locate(&written.text, &in_file);
                return SpecError::new(&written.file, position, in_file, message);
            }
        }
        self.base_error_at(run_path, message)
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

    /// The error of a run whose dataset root cannot be read, pointed at where the root came
    /// from: the grid's `roots:` entry, or the manifest's own `root:` (its default) when the
    /// grid left it alone; otherwise `fallback` (the grid's base or axis set it).
    pub fn root_error(&self, spec: &RunSpec, message: &str, fallback: SpecError) -> SpecError {
        let Some(reference) = &spec.dataset.manifest else {
            return fallback;
        };
        let Ok(file) = manifest::find(reference, &self.file) else {
            return fallback;
        };
        let Ok(parsed) = Manifest::load(&file) else {
            return fallback;
        };
        let layer = self.manifest_layer(reference, &|_, m| {
            SpecError::new(&file, None, KeyPath::default(), m)
        });
        let manifest_root = layer
            .ok()
            .and_then(|l| l.get("dataset")?.get("root")?.as_str().map(str::to_string));
        if manifest_root.as_deref() != spec.dataset.root.as_deref() {
            return fallback;
        }
        let name = &parsed.name;
        if let Some(root) = self.roots.get(name) {
            let path = KeyPath::keys(["roots", name.as_str()]);
            let message = format!("{message} (from roots.{name})");
            return match &root.written_in {
                Some(grid) => {
                    let position = locate(&grid.text, &path);
                    SpecError::new(&grid.file, position, path, message)
                }
                None => SpecError::new(Path::new(COMMAND_LINE), None, path, message),
            };
        }
        let text = std::fs::read_to_string(&file).unwrap_or_default();
        let path = KeyPath::keys(["root"]);
        let position = locate(&text, &path);
        SpecError::new(
            &file,
            position,
            path,
            format!(
                "{message}; this is manifest `{name}`'s default folder: put or link your copy \
                 there, or give its folder with roots.{name}=PATH"
            ),
        )
    }

    /// The error of a value no grid file's base sets, pointed at a preset that sets it: one the
    /// base selects if any does, else any preset (`presets.NAME.key` in the file that defined
    /// it, or in the embedded presets).
    fn preset_error_at(&self, run_path: &KeyPath, message: &str) -> Option<SpecError> {
        let keys = leading_keys(run_path);
        let selected: Vec<&str> = match self.base.get(PRESET_KEY) {
            Some(Value::String(name)) => vec![name.as_str()],
            Some(Value::Sequence(names)) => names.iter().filter_map(Value::as_str).collect(),
            _ => Vec::new(),
        };
        let setting = |name: &str| {
            self.presets
                .get(name)
                .is_some_and(|p| sets(&p.layer, &keys))
        };
        let name = selected
            .iter()
            .rev()
            .copied()
            .find(|n| setting(n))
            .or_else(|| self.presets.keys().map(String::as_str).find(|n| setting(n)))?;
        let in_file = KeyPath::keys(["presets", name]).join(run_path);
        Some(match &self.presets[name].written_in {
            Some(grid) => {
                let position = locate(&grid.text, &in_file);
                SpecError::new(&grid.file, position, in_file, message)
            }
            None => {
                let in_builtin = KeyPath::keys([name]).join(run_path);
                let position = locate(PRESETS_YAML, &in_builtin);
                SpecError::new(Path::new(PRESETS_NAME), position, in_builtin, message)
            }
        })
    }

    fn base_error_at(&self, run_path: KeyPath, message: String) -> SpecError {
        let covering = self
            .override_covering(&leading_keys(&run_path))
            .map(|o| o.text.clone());
        if let Some(text) = covering {
            return SpecError::new(
                Path::new(COMMAND_LINE),
                None,
                run_path,
                format!("`{text}`: {message}"),
            );
        }
        // The innermost file whose own base sets the value; else this one.
        let mut level = self;
        while !sets(&level.own_base, &leading_keys(&run_path))
            && let Some(parent) = &level.parent
        {
            level = parent;
        }
        if !sets(&level.own_base, &leading_keys(&run_path)) {
            if let Some(error) = self.preset_error_at(&run_path, &message) {
                return error;
            }
            level = self;
        }
        let in_file = KeyPath::keys(["base"]).join(&run_path);
        let position = locate(&level.source, &in_file);
        SpecError::new(&level.file, position, in_file, message)
    }
}

/// Drops from exclude rules the values their axes no longer have, and the rules left with a
/// condition that no value can meet.
fn keep_matchable(excludes: &mut Vec<Vec<(usize, Vec<Value>)>>, axes: &[Axis]) {
    for rule in excludes.iter_mut() {
        for (axis, values) in rule.iter_mut() {
            values.retain(|v| axes[*axis].values.contains(v));
        }
    }
    excludes.retain(|rule| rule.iter().all(|(_, values)| !values.is_empty()));
}

/// True if `base` (a grid's own `base:`) holds a value at `keys` or at a prefix of them that is
/// not a mapping (which then set everything under it).
fn sets(base: &Value, keys: &[&str]) -> bool {
    let mut node = base;
    for key in keys {
        match node.get(*key) {
            Some(child) => node = child,
            None => return false,
        }
        if !node.is_mapping() {
            return true;
        }
    }
    !keys.is_empty()
}

/// The keys at the start of a path, up to its first list index.
fn leading_keys(path: &KeyPath) -> Vec<&str> {
    path.0
        .iter()
        .map_while(|s| match s {
            Segment::Key(k) => Some(k.as_str()),
            Segment::Index(_) => None,
        })
        .collect()
}

/// A dotted key path (`model.name`) split into its keys; `seed` is refused (seeds are listed
/// under `seeds:`).
fn axis_key_path(key: &str) -> Result<Vec<String>, String> {
    if key == "seed" {
        return Err("the seed is not an axis: list seeds under `seeds:`".into());
    }
    let path: Vec<String> = key.split('.').map(str::to_string).collect();
    if path.iter().any(|p| p.is_empty()) {
        return Err(format!(
            "expected a dotted key path such as `model.name`, got {key:?}"
        ));
    }
    Ok(path)
}

/// The values of a command-line override: `a,b,c` (each a YAML scalar), or one YAML value.
fn override_values(text: &str) -> Result<Vec<Value>, String> {
    let text = text.trim();
    let parse = |item: &str| -> Result<Value, String> {
        serde_yaml::from_str::<Value>(item).map_err(|e| {
            format!(
                "{item:?} is not a YAML value: {}",
                error_text(&e.to_string())
            )
        })
    };
    if text.starts_with('[') || text.starts_with('{') || !text.contains(',') {
        return Ok(vec![parse(text)?]);
    }
    let items: Vec<&str> = text.split(',').map(str::trim).collect();
    if items.iter().any(|i| i.is_empty()) {
        return Err("an empty value in the list".into());
    }
    items.into_iter().map(parse).collect()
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
fn builtin_presets() -> BTreeMap<String, Preset> {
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
fn check_preset(layer: &Value) -> Result<(), (KeyPath, String)> {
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

/// Key path segments shown in a parse error (a 128-level path would fill the screen).
const MAX_SHOWN_DEPTH: usize = 8;

/// A name that is safe as a single path component.
pub fn is_safe_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 100
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}
