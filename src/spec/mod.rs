//! User input: the grid file (YAML v1), the embedded defaults, dataset manifests, and the typed run spec they resolve
//! to. Every refusal is a [`SpecError`] naming the file, line:column and key path.

pub mod claims;
pub mod evaluation;
pub mod grid;
pub mod locate;
pub mod manifest;
pub mod metrics;
pub mod policy;
pub mod run;
pub mod schema;
pub mod yaml_limits;

pub use claims::{ClaimGroup, ClaimSpec, Selector};
pub use grid::{Axis, Grid};
pub use locate::KeyPath;
pub use policy::{ExecutorKind, Policy, RunOrder};
pub use run::*;

use std::fmt;
use std::path::{Path, PathBuf};

/// The embedded, commented defaults layered under every grid.
pub const DEFAULTS_YAML: &str = include_str!("defaults.yaml");
/// The name under which errors in the embedded defaults are reported (they would be a bug).
pub const DEFAULTS_NAME: &str = "<embedded defaults.yaml>";
/// The built-in named presets (`preset: cpu`), embedded like the defaults.
pub const PRESETS_YAML: &str = include_str!("presets.yaml");
pub const PRESETS_NAME: &str = "<embedded presets.yaml>";

/// A grid (or defaults) file that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecError {
    pub file: PathBuf,
    /// 1-based line and column, when known.
    pub position: Option<(usize, usize)>,
    pub key_path: KeyPath,
    pub message: String,
}

impl SpecError {
    pub fn new(
        file: &Path,
        position: Option<(usize, usize)>,
        key_path: KeyPath,
        message: impl Into<String>,
    ) -> Self {
        SpecError {
            file: file.to_path_buf(),
            position,
            key_path,
            message: message.into(),
        }
    }

    /// Always the user's: the file, key and position say what to change.
    pub fn kind(&self) -> crate::error::ErrorKind {
        crate::error::ErrorKind::Input
    }
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((line, column)) = self.position {
            write!(f, ":{line}:{column}")?;
        }
        if !self.key_path.0.is_empty() {
            write!(f, ": at `{}`", self.key_path)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for SpecError {}

/// A typed value as users write it in grids: serde's own spelling (`ground_truth`, not
/// `GroundTruth`), so that an enum becomes text one way everywhere it is printed.
pub fn spelling<T: serde::Serialize>(value: &T) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(text)) => text,
        Ok(other) => other.to_string(),
        Err(_) => String::new(),
    }
}

/// An axis value as short text for labels: scalars as written, mappings as flow YAML.
pub fn value_text(value: &serde_yaml::Value) -> String {
    match value {
        serde_yaml::Value::String(s) => s.clone(),
        serde_yaml::Value::Number(n) => n.to_string(),
        serde_yaml::Value::Bool(b) => b.to_string(),
        serde_yaml::Value::Null => "null".into(),
        other => serde_json::to_string(other).unwrap_or_else(|_| format!("{other:?}")),
    }
}
