//! Command-line overrides in Hydra's style: `key=a,b` sweeps, `key=value` sets the base,
//! `seeds=1,2` sets the seeds, `roots.NAME=PATH` places a manifest's dataset.

use super::super::SpecError;
use super::super::locate::KeyPath;
use super::super::yaml_limits::error_text;
use super::parse::{axis_key_path, keep_matchable};
use super::resolve::set_path;
use super::{Axis, COMMAND_LINE, Grid, GridSource, Root, is_safe_name};
use serde_yaml::Value;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A value set on the command line (`key=value`), for error messages.
#[derive(Debug, Clone)]
pub(super) struct Override {
    pub(super) path: Vec<String>,
    pub(super) text: String,
}

impl Grid {
    /// Applies `key=value` overrides (Hydra style): `key=a,b` sweeps (an axis, replacing one of
    /// the same key), `key=value` sets the base (and retires an axis of that key), `seeds=1,2`
    /// sets the seeds. Values are YAML scalars (`1e-4`, `true`, `ctin`) or a flow list / mapping
    /// in brackets.
    pub fn apply_overrides(&mut self, overrides: &[String]) -> Result<(), SpecError> {
        for text in overrides {
            self.apply_override(text)?;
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

    /// (Long: one branch per kind of override (roots, seeds, a sweep, a value), each with its
    /// refusals.)
    fn apply_override(&mut self, text: &str) -> Result<(), SpecError> {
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
            return Ok(());
        }
        let values = override_values(value).map_err(|why| fail(key, why.to_string()))?;
        if key == "seeds" {
            let seeds: Option<Vec<u64>> = values.iter().map(Value::as_u64).collect();
            return match seeds {
                Some(seeds) if !seeds.is_empty() => {
                    self.seeds = seeds;
                    Ok(())
                }
                _ => Err(fail(
                    key,
                    "expected seeds as whole numbers, e.g. seeds=1,2,3".into(),
                )),
            };
        }
        let path = axis_key_path(key).map_err(|why| fail(key, why.to_string()))?;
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
                text: text.to_string(),
            });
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
    pub(super) fn override_covering(&self, keys: &[&str]) -> Option<&Override> {
        self.overrides
            .iter()
            .rev()
            .find(|o| o.path.len() <= keys.len() && o.path.iter().zip(keys).all(|(a, b)| a == b))
    }
}

/// The values of a command-line override: `a,b,c` (each a YAML scalar), or one YAML value.
fn override_values(text: &str) -> Result<Vec<Value>, OverrideValueError> {
    let text = text.trim();
    let parse = |item: &str| {
        serde_yaml::from_str::<Value>(item).map_err(|e| OverrideValueError::NotYaml {
            item: item.to_string(),
            message: error_text(&e.to_string()),
        })
    };
    if text.starts_with('[') || text.starts_with('{') || !text.contains(',') {
        return Ok(vec![parse(text)?]);
    }
    let items: Vec<&str> = text.split(',').map(str::trim).collect();
    if items.iter().any(|i| i.is_empty()) {
        return Err(OverrideValueError::EmptyItem);
    }
    items.into_iter().map(parse).collect()
}

/// An override's value that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
enum OverrideValueError {
    #[error("{item:?} is not a YAML value: {message}")]
    NotYaml { item: String, message: String },
    #[error("an empty value in the list")]
    EmptyItem,
}
