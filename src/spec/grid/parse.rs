//! Parsing one grid file: its structure checked key by key, laid over the grid it extends, into
//! a [`Grid`] whose values are not yet resolved.

use super::super::locate::{KeyPath, Segment, key_text, locate};
use super::super::yaml_limits::{self, error_text};
use super::super::{ClaimSpec, Policy, SpecError, value_text};
use super::resolve::{builtin_presets, check_preset, merge};
use super::{Axis, ExcludeRules, Grid, GridSource, Include, Preset, Root, is_safe_name};
use serde::Deserialize;
use serde_yaml::{Mapping, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    policy: Option<Policy>,
    /// Conclusions to check (see `spec::claims`), after the extended grid's.
    #[serde(default)]
    claims: Vec<ClaimSpec>,
    /// The datasets to test on: an axis of `test_on` values (see `spec::evaluation`).
    #[serde(default)]
    test_on: Option<Value>,
}

/// Key path segments shown in a parse error (a 128-level path would fill the screen).
const MAX_SHOWN_DEPTH: usize = 8;

/// The file being parsed, to point an error at a key path in it.
pub(super) struct InFile<'a> {
    pub(super) file: &'a Path,
    pub(super) source: &'a str,
}

impl InFile<'_> {
    pub(super) fn error(&self, path: KeyPath, message: String) -> SpecError {
        let position = locate(self.source, &path);
        SpecError::new(self.file, position, path, message)
    }
}

impl Grid {
    /// `chain`: the files that extend this one, innermost last (to refuse cycles).
    ///
    /// (Long: assembles the Grid field by field from the parsed file and its parent; each part's
    /// checks live in the functions it calls.)
    pub(super) fn parse_in_chain(
        file: &Path,
        source: String,
        chain: &[PathBuf],
    ) -> Result<Grid, SpecError> {
        super::super::locate::refuse_foreign_line_breaks(file, &source)?;
        let wire = read_grid_file(file, &source)?;
        let at = InFile {
            file,
            source: &source,
        };
        let extended = super::extends::load_parent(&at, wire.extends.as_deref(), chain)?;
        let parent = extended.as_deref();
        let name = match (wire.name, parent) {
            (Some(name), _) => name,
            (None, Some(parent)) => parent.name.clone(),
            (None, None) => {
                return Err(at.error(KeyPath::default(), "missing field `name`".into()));
            }
        };
        let seeds = wire
            .seeds
            .or_else(|| parent.map(|p| p.seeds.clone()))
            .unwrap_or_else(|| vec![0]);
        let policy = wire
            .policy
            .or_else(|| parent.map(|p| p.policy.clone()))
            .unwrap_or_default();
        if let Err(e) = policy.validate() {
            let path = KeyPath::keys(["policy"]).join(&KeyPath::keys(e.path.split('.')));
            return Err(at.error(path, e.message));
        }
        check_name_and_seeds(&at, &name, &seeds)?;
        let own_claims = wire.claims.len();
        let mut claims = parent.map(|p| p.claims.clone()).unwrap_or_default();
        claims.extend(wire.claims.iter().cloned());
        let written_in = Arc::new(GridSource {
            file: file.to_path_buf(),
            text: source.clone(),
        });

        let axes = axes_of(
            &at,
            parent,
            wire.axes.unwrap_or_default(),
            wire.test_on,
            wire.zip,
            &written_in,
        )?;
        let excludes = excludes_of(&at, parent, wire.exclude, &axes)?;
        let includes = includes_of(&at, parent, wire.include, &written_in)?;
        let presets = presets_of(&at, parent, wire.presets.unwrap_or_default(), &written_in)?;
        let mut roots = parent.map(|p| p.roots.clone()).unwrap_or_default();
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
            .map(|p| p.base.clone())
            .unwrap_or_else(|| Value::Mapping(Mapping::new()));
        merge(&mut base, own_base.clone());
        let description = match (wire.description.is_empty(), parent) {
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
            parent: extended,
            source,
            manifests: Arc::default(),
        };
        grid.check_claims(own_claims)?;
        Ok(grid)
    }
}

/// Deserialises the file's structure; an error names the key path and, for the limits on size
/// and nesting (which come without one), the position of the key's first two levels.
fn read_grid_file(file: &Path, source: &str) -> Result<GridFile, SpecError> {
    yaml_limits::deserialize(source).map_err(|e| {
        let mut key_path = KeyPath::from_serde_path(e.path());
        // A key path as deep as the nesting limit says nothing a shorter one does not.
        key_path.0.truncate(MAX_SHOWN_DEPTH);
        let inner = e.into_inner();
        let position = inner
            .location()
            .map(|l| (l.line(), l.column()))
            .or_else(|| {
                let outer = KeyPath(key_path.0.iter().take(2).cloned().collect());
                (!outer.0.is_empty())
                    .then(|| locate(source, &outer))
                    .flatten()
            });
        SpecError::new(
            file,
            position,
            key_path,
            yaml_limits::explain_limit(&error_text(&inner.to_string()), "grid"),
        )
    })
}

fn check_name_and_seeds(at: &InFile, name: &str, seeds: &[u64]) -> Result<(), SpecError> {
    if !is_safe_name(name) {
        return Err(at.error(
            KeyPath::keys(["name"]),
            format!(
                "expected a name of letters, digits, '_', '-' or '.' (not starting with '.'), got {:?}; \
                 it names the results and report directories",
                name
            ),
        ));
    }
    if seeds.is_empty() {
        return Err(at.error(
            KeyPath::keys(["seeds"]),
            "expected at least one seed".into(),
        ));
    }
    for (i, seed) in seeds.iter().enumerate() {
        if seeds[..i].contains(seed) {
            let path = KeyPath::keys(["seeds"]).child(Segment::Index(i));
            return Err(at.error(path, format!("seed {seed} is listed twice")));
        }
    }
    Ok(())
}

/// The axes being collected: the parent's (marked inherited, which this file may replace in
/// place once) and this file's own.
struct AxisList<'a> {
    at: &'a InFile<'a>,
    written_in: &'a Arc<GridSource>,
    axes: Vec<Axis>,
    inherited: Vec<bool>,
}

impl AxisList<'_> {
    fn add(
        &mut self,
        key: &Value,
        values: Value,
        origin: KeyPath,
        zip_group: Option<usize>,
    ) -> Result<(), SpecError> {
        let at = self.at;
        let Some(key) = key_text(key) else {
            return Err(at.error(origin, "expected axis names to be dotted key paths".into()));
        };
        let axis_path = origin.clone().join(&KeyPath::keys([key.as_str()]));
        let path =
            axis_key_path(&key).map_err(|why| at.error(axis_path.clone(), why.to_string()))?;
        let existing = self.axes.iter().position(|a| a.key == key);
        if let Some(i) = existing
            && !self.inherited[i]
        {
            return Err(at.error(axis_path, format!("`{key}` is already an axis")));
        }
        if let Some(i) = existing
            && (self.axes[i].zip_group.is_some() || zip_group.is_some())
        {
            return Err(at.error(
                axis_path,
                format!(
                    "`{key}` is an axis of the extended grid; a zip group can neither take it over nor be overridden here"
                ),
            ));
        }
        let Value::Sequence(values) = values else {
            return Err(at.error(axis_path, "expected a list of values for this axis".into()));
        };
        if values.is_empty() {
            return Err(at.error(
                axis_path,
                "this axis has no values: an empty axis would plan no runs".into(),
            ));
        }
        let axis = Axis {
            key,
            path,
            values,
            origin: Some(axis_path),
            written_in: self.written_in.clone(),
            zip_group,
        };
        match existing {
            Some(i) => {
                self.axes[i] = axis;
                self.inherited[i] = false;
            }
            None => {
                self.axes.push(axis);
                self.inherited.push(false);
            }
        }
        Ok(())
    }
}

/// The axes of `axes:` and `zip:` over the parent's: an axis of the same key replaces the
/// parent's in place; a zip group's lists must be as long as one another.
fn axes_of(
    at: &InFile,
    parent: Option<&Grid>,
    own: Mapping,
    test_on: Option<Value>,
    zip: Vec<Mapping>,
    written_in: &Arc<GridSource>,
) -> Result<Vec<Axis>, SpecError> {
    let axes: Vec<Axis> = parent.map(|p| p.axes.clone()).unwrap_or_default();
    let zip_offset = axes
        .iter()
        .filter_map(|a| a.zip_group)
        .max()
        .map_or(0, |g| g + 1);
    let mut list = AxisList {
        at,
        written_in,
        inherited: vec![true; axes.len()],
        axes,
    };
    for (key, values) in own {
        list.add(&key, values, KeyPath::keys(["axes"]), None)?;
    }
    // The top-level `test_on:` list is the axis `test_on`, written where the user wrote it.
    if let Some(values) = test_on {
        list.add(&Value::from("test_on"), values, KeyPath::default(), None)?;
    }
    for (g, group) in zip.into_iter().enumerate() {
        let g = g + zip_offset;
        let origin = KeyPath::keys(["zip"]).child(Segment::Index(g));
        if group.is_empty() {
            return Err(at.error(origin, "expected a zip group of at least one key".into()));
        }
        for (key, values) in group {
            list.add(&key, values, origin.clone(), Some(g))?;
        }
        let members: Vec<&Axis> = list
            .axes
            .iter()
            .filter(|a| a.zip_group == Some(g))
            .collect();
        if let Some(other) = members
            .iter()
            .find(|a| a.values.len() != members[0].values.len())
        {
            return Err(at.error(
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
    Ok(list.axes)
}

/// The `exclude:` rules over the parent's: conditions (axis index, the values that match).
fn excludes_of(
    at: &InFile,
    parent: Option<&Grid>,
    own: Vec<Mapping>,
    axes: &[Axis],
) -> Result<ExcludeRules, SpecError> {
    // The parent's rules still name its axes; values that an axis here no longer has can
    // never match, and a rule left with a condition no value meets goes.
    let mut excludes = parent.map(|p| p.excludes.clone()).unwrap_or_default();
    keep_matchable(&mut excludes, axes);
    for (r, rule) in own.into_iter().enumerate() {
        let origin = KeyPath::keys(["exclude"]).child(Segment::Index(r));
        if rule.is_empty() {
            return Err(at.error(origin, "an empty exclude rule would drop every run".into()));
        }
        let mut conditions = Vec::new();
        for (key, value) in rule {
            let key = key_text(&key).unwrap_or_default();
            let path = origin.clone().join(&KeyPath::keys([key.as_str()]));
            let Some(index) = axes.iter().position(|a| a.key == key) else {
                return Err(at.error(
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
                return Err(at.error(path, "an empty list matches no value".into()));
            }
            if let Some(stray) = values.iter().find(|v| !axes[index].values.contains(v)) {
                return Err(at.error(
                    path,
                    format!(
                        "{} is not one of the values of axis `{key}`, so this rule would never match it",
                        value_text(stray)
                    ),
                ));
            }
            conditions.push((index, values));
        }
        excludes.push(conditions);
    }
    Ok(excludes)
}

/// The `include:` entries after the parent's.
fn includes_of(
    at: &InFile,
    parent: Option<&Grid>,
    own: Vec<Mapping>,
    written_in: &Arc<GridSource>,
) -> Result<Vec<Include>, SpecError> {
    let mut includes = parent.map(|p| p.includes.clone()).unwrap_or_default();
    for (i, entry) in own.into_iter().enumerate() {
        let origin = KeyPath::keys(["include"]).child(Segment::Index(i));
        if entry.is_empty() {
            return Err(at.error(origin, "expected the values of the runs to add".into()));
        }
        let mut values = Vec::new();
        for (key, value) in entry {
            let key = key_text(&key).unwrap_or_default();
            let path = axis_key_path(&key).map_err(|why| {
                let path = origin.clone().join(&KeyPath::keys([key.as_str()]));
                at.error(path, why.to_string())
            })?;
            values.push((key, path, value));
        }
        includes.push(Include {
            values,
            index: i,
            written_in: written_in.clone(),
        });
    }
    Ok(includes)
}

/// Every preset the grid can select: the built-in ones (or the parent's), then this file's.
fn presets_of(
    at: &InFile,
    parent: Option<&Grid>,
    own: Mapping,
    written_in: &Arc<GridSource>,
) -> Result<BTreeMap<String, Preset>, SpecError> {
    let mut presets = parent
        .map(|p| p.presets.clone())
        .unwrap_or_else(builtin_presets);
    for (name, layer) in own {
        let origin = KeyPath::keys(["presets"]);
        let Some(name) = key_text(&name).filter(|n| is_safe_name(n)) else {
            return Err(at.error(
                origin,
                "expected preset names of letters, digits, '_', '-' or '.'".into(),
            ));
        };
        let path = origin.join(&KeyPath::keys([name.as_str()]));
        check_preset(&layer).map_err(|(inner, message)| at.error(path.join(&inner), message))?;
        presets.insert(
            name,
            Preset {
                layer,
                written_in: Some(written_in.clone()),
            },
        );
    }
    Ok(presets)
}

/// Drops from exclude rules the values their axes no longer have, and the rules left with a
/// condition that no value can meet.
pub(super) fn keep_matchable(excludes: &mut ExcludeRules, axes: &[Axis]) {
    for rule in excludes.iter_mut() {
        for (axis, values) in rule.iter_mut() {
            values.retain(|v| axes[*axis].values.contains(v));
        }
    }
    excludes.retain(|rule| rule.iter().all(|(_, values)| !values.is_empty()));
}

/// A dotted key path (`model.name`) split into its keys; `seed` is refused (seeds are listed
/// under `seeds:`).
pub(super) fn axis_key_path(key: &str) -> Result<Vec<String>, KeyPathError> {
    if key == "seed" {
        return Err(KeyPathError::Seed);
    }
    let path: Vec<String> = key.split('.').map(str::to_string).collect();
    if path.iter().any(|p| p.is_empty()) {
        return Err(KeyPathError::Malformed(key.to_string()));
    }
    Ok(path)
}

/// A key that cannot be an axis (or an include's or override's key).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub(super) enum KeyPathError {
    #[error("the seed is not an axis: list seeds under `seeds:`")]
    Seed,
    #[error("expected a dotted key path such as `model.name`, got {0:?}")]
    Malformed(String),
}
