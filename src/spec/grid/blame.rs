//! Blame: maps a path in a resolved run config back to the file, key and position where the
//! user wrote that value (an axis, an include entry, the command line, a base, a preset, a
//! manifest's root), so that every error points at something the user can edit.

use super::super::locate::{KeyPath, Segment, locate};
use super::super::manifest::{self, Manifest};
use super::super::{PRESETS_NAME, PRESETS_YAML, RunSpec, SpecError};
use super::{COMMAND_LINE, Grid, PRESET_KEY};
use serde_yaml::Value;
use std::path::Path;

impl Grid {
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
                            super::super::value_text(&axis.values[index])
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

/// True if `base` (a grid's own `base:`) holds a value at `keys` or at a prefix of them that is
/// not a mapping (which then set everything under it).
pub(super) fn sets(base: &Value, keys: &[&str]) -> bool {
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
pub(super) fn leading_keys(path: &KeyPath) -> Vec<&str> {
    path.0
        .iter()
        .map_while(|s| match s {
            Segment::Key(k) => Some(k.as_str()),
            Segment::Index(_) => None,
        })
        .collect()
}
