//! A grid's own claims (`claims:`): conclusions the sweep is run to check, each given a verdict in
//! the report (see `analysis::claims`). The grid language only says what is claimed:
//!
//! ```text
//! claims:
//!   - { better: "model.name=ctin", than: "model.name=ctin_conv", metric: ate, group: unseen }
//!   - { better: "model.name=ctin loss=ivl_cnl", than: ["loss=mse", "loss=ivl"], metric: d_rte }
//! ```
//!
//! `better` and `than` select methods by settings: space-separated `key=value` conditions on the
//! resolved run config (the keys of the grid language), all of which must hold. `than` may be a
//! list: the claim is then checked against each. `group` (`seen` | `unseen`) and `dataset` (a
//! dataset's name in the report) narrow where it applies; without them it applies to every test
//! group of every dataset that has both sides.

use super::locate::{KeyPath, Segment};
use super::metrics::Metric;
use super::yaml_limits::shorten_quoted;
use serde::{Deserialize, Deserializer, Serialize};

/// A test group a claim is narrowed to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClaimGroup {
    Seen,
    Unseen,
}

impl ClaimGroup {
    pub fn name(self) -> &'static str {
        match self {
            ClaimGroup::Seen => "seen",
            ClaimGroup::Unseen => "unseen",
        }
    }
}

/// A set of methods: the runs whose resolved config has every `key=value` of it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Selector {
    /// (dotted key path, value as written), in the order written.
    pub conditions: Vec<(String, String)>,
    /// The keys of the conditions written `key!=value`: they hold where the value differs
    /// (`train.init_from!=null`: the warm-started runs).
    pub negated: Vec<String>,
}

/// A selector that does not parse. A token is quoted cut short (a selector can be any text).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SelectorError {
    #[error("{}", shorten_quoted(&format!("expected `key=value` conditions separated by spaces, got {:?}", .0)))]
    NotKeyValue(String),
    #[error("{}", shorten_quoted(&format!("expected a key and a value on both sides of `=`, got {:?}", .0)))]
    EmptySide(String),
    #[error("`{0}` is given twice")]
    Twice(String),
    #[error("expected at least one `key=value` condition")]
    Empty,
}

impl Selector {
    /// Parses `key=value key=value`.
    pub fn parse(text: &str) -> Result<Selector, SelectorError> {
        let mut conditions = Vec::new();
        let mut negated = Vec::new();
        for token in text.split_whitespace() {
            let (key, value) = match token.split_once("!=") {
                Some((key, value)) => {
                    negated.push(key.to_string());
                    (key, value)
                }
                None => token
                    .split_once('=')
                    .ok_or_else(|| SelectorError::NotKeyValue(token.to_string()))?,
            };
            if key.is_empty() || value.is_empty() {
                return Err(SelectorError::EmptySide(token.to_string()));
            }
            if conditions.iter().any(|(k, _): &(String, String)| k == key) {
                return Err(SelectorError::Twice(key.to_string()));
            }
            conditions.push((key.to_string(), value.to_string()));
        }
        if conditions.is_empty() {
            return Err(SelectorError::Empty);
        }
        Ok(Selector {
            conditions,
            negated,
        })
    }

    /// The keys it conditions on.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.conditions.iter().map(|(k, _)| k.as_str())
    }

    /// Whether a run's resolved config (as JSON) has every condition. Values are compared as
    /// YAML reads them, so `lr=5e-4` matches `0.0005`.
    /// A key the config leaves out (an optional setting not serialised when unset, such as
    /// `train.init_from`) is null.
    pub fn matches(&self, config: &serde_json::Value) -> bool {
        self.conditions.iter().all(|(key, value)| {
            let found = key.split('.').try_fold(config, |v, k| v.get(k));
            let equal = same_value(
                &written_value(value),
                found.unwrap_or(&serde_json::Value::Null),
            );
            equal != self.negates(key)
        })
    }

    /// True where `key`'s condition is written `key!=value`.
    pub fn negates(&self, key: &str) -> bool {
        self.negated.iter().any(|k| k == key)
    }

    /// A condition as written: `key=value` or `key!=value`.
    pub fn condition_text(&self, key: &str, value: &str) -> String {
        let op = if self.negates(key) { "!=" } else { "=" };
        format!("{key}{op}{value}")
    }
}

/// Whether a condition's value is the config's: numbers by value, so `weight_decay=0` matches
/// the config's `0.0` (JSON keeps integers and floats apart).
fn same_value(written: &serde_json::Value, found: &serde_json::Value) -> bool {
    match (written.as_f64(), found.as_f64()) {
        (Some(a), Some(b)) => a == b,
        _ => written == found,
    }
}

/// Whether two values written as text are the same value as YAML reads them (`2.0e-3` and
/// `0.002`; `synthetic` and `synthetic`): for selectors of runs by their labels' values too
/// (`plan::warm_start`).
pub fn same_written_value(a: &str, b: &str) -> bool {
    a == b || same_value(&written_value(a), &written_value(b))
}

/// A condition's value as YAML reads it, as JSON (numbers, booleans and null typed).
fn written_value(text: &str) -> serde_json::Value {
    serde_yaml::from_str::<serde_yaml::Value>(text)
        .ok()
        .and_then(|v| serde_json::to_value(v).ok())
        .unwrap_or_else(|| serde_json::Value::String(text.to_string()))
}

impl TryFrom<String> for Selector {
    type Error = SelectorError;
    fn try_from(text: String) -> Result<Self, SelectorError> {
        Selector::parse(&text)
    }
}

impl From<Selector> for String {
    fn from(selector: Selector) -> String {
        selector.to_string()
    }
}

impl std::fmt::Display for Selector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self
            .conditions
            .iter()
            .map(|(k, v)| self.condition_text(k, v))
            .collect();
        f.write_str(&parts.join(" "))
    }
}

/// One claim as a grid writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimSpec {
    pub better: Selector,
    #[serde(deserialize_with = "one_or_many")]
    pub than: Vec<Selector>,
    pub metric: Metric,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<ClaimGroup>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<String>,
}

/// `than:` as one selector or a list of them.
fn one_or_many<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<Selector>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(String),
        Many(Vec<String>),
    }
    let texts = match OneOrMany::deserialize(deserializer).map_err(|_| {
        serde::de::Error::custom("expected a selector (`key=value ...`) or a list of them")
    })? {
        OneOrMany::One(text) => vec![text],
        OneOrMany::Many(texts) => texts,
    };
    if texts.is_empty() {
        return Err(serde::de::Error::custom("expected at least one selector"));
    }
    texts
        .into_iter()
        .map(|t| Selector::parse(&t).map_err(serde::de::Error::custom))
        .collect()
}

/// Checks every condition of `claim` against the config language: its key must be one the
/// embedded defaults define (a leaf, not a section), and, where a resolved run config `sample`
/// is at hand, its value one that key accepts (the sample with that value must still be a
/// valid config). Returns the key path (under the claim) and the message of the first problem.
pub fn check(claim: &ClaimSpec, sample: Option<&super::RunSpec>) -> Result<(), (KeyPath, String)> {
    let defaults = super::grid::defaults_value();
    let sample = sample.map(|s| serde_json::to_value(s).expect("a RunSpec serialises"));
    let selectors = std::iter::once((KeyPath::keys(["better"]), &claim.better)).chain(
        claim
            .than
            .iter()
            .enumerate()
            .map(|(i, s)| (KeyPath::keys(["than"]).child(Segment::Index(i)), s)),
    );
    for (path, selector) in selectors {
        for (key, value) in &selector.conditions {
            let mut node = &defaults;
            for part in key.split('.') {
                match node.get(part) {
                    Some(next) => node = next,
                    None => {
                        return Err((
                            path,
                            format!(
                                "`{key}` is not a key of the run config (see experiments/README.md)"
                            ),
                        ));
                    }
                }
            }
            if node.is_mapping() {
                return Err((path, format!("`{key}` is a section; name one of its keys")));
            }
            if let Some(sample) = &sample
                && let Err(refusal) = accepts(sample, key, value)
            {
                let message = super::yaml_limits::error_text(&refusal.to_string());
                return Err((path, format!("`{key}={value}`: {message}")));
            }
        }
    }
    Ok(())
}

/// Whether `key` accepts `value`: `sample` with that one value replaced must still deserialise
/// as a run config.
fn accepts(sample: &serde_json::Value, key: &str, value: &str) -> Result<(), serde_json::Error> {
    let mut changed = sample.clone();
    let mut node = &mut changed;
    for part in key.split('.') {
        match node.get_mut(part) {
            Some(next) => node = next,
            // A key the defaults have and this config does not (an optional one left out).
            None => return Ok(()),
        }
    }
    *node = written_value(value);
    serde_json::from_value::<super::RunSpec>(changed).map(|_| ())
}
