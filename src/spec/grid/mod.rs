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

//!
//! One file per job: [`parse`] checks a file's structure and builds the [`Grid`] (with
//! [`extends`] stacking a parent grid under it), [`overrides`] applies the command line,
//! [`resolve`] turns one point into a [`RunSpec`], and [`blame`] maps an error in a run config
//! back to where the user wrote the value.

mod blame;
mod extends;
mod overrides;
mod parse;
mod resolve;

pub use resolve::{defaults_value, merge, set_path};

use super::SpecError;
use super::locate::KeyPath;
use overrides::Override;
use serde_yaml::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A grid file's path and text, to point errors at what was written where.
#[derive(Debug)]
pub struct GridSource {
    pub file: PathBuf,
    pub text: String,
}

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

/// Where command-line overrides are reported from.
pub const COMMAND_LINE: &str = "<command line>";

/// `exclude:` rules: each a list of conditions (axis index, the values that match) that all
/// hold for a dropped run.
pub type ExcludeRules = Vec<Vec<(usize, Vec<Value>)>>;

/// A parsed grid: structure checked, values not yet resolved (see [`Grid::resolve`]).
#[derive(Debug, Clone)]
pub struct Grid {
    pub file: PathBuf,
    pub source: String,
    pub name: String,
    pub description: String,
    pub base: Value,
    pub axes: Vec<Axis>,
    pub excludes: ExcludeRules,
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
    pub(super) fn load_in_chain(file: &Path, chain: &[PathBuf]) -> Result<Grid, SpecError> {
        let source = super::locate::read_spec_file(file, "grid file")?;
        Grid::parse_in_chain(file, source, chain)
    }

    /// Parses grid text; `file` names the source in errors and anchors `extends:`.
    pub fn parse(file: &Path, source: String) -> Result<Grid, SpecError> {
        Grid::parse_in_chain(file, source, &[])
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
