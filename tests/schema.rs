//! The one schema (`spec::schema`): it covers every key of the defaults and of the policy, and
//! every key refuses the values outside its kind (wrong type, NaN and ±∞, huge, empty, out of
//! range), generated from the schema, from a grid file (with the key's position) and from the
//! command line alike, with exit code 2 and never a panic.

use ctin_exp::commands::AppError;
use ctin_exp::spec::schema::{Bound, Kind, POLICY_KEYS, RUN_KEYS};
use ctin_exp::spec::{DEFAULTS_YAML, Grid, Policy, SpecError};
use std::collections::BTreeSet;
use std::path::Path;

/// The dotted paths of every leaf of a YAML mapping (a leaf: anything but a mapping).
fn leaves(value: &serde_yaml::Value, prefix: &str, out: &mut Vec<String>) {
    match value {
        serde_yaml::Value::Mapping(map) => {
            for (key, child) in map {
                let key = key.as_str().expect("string keys");
                let path = if prefix.is_empty() {
                    key.to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                leaves(child, &path, out);
            }
        }
        _ => out.push(prefix.to_string()),
    }
}

#[test]
fn every_key_of_the_defaults_and_the_policy_has_one_schema_entry() {
    let defaults: serde_yaml::Value = serde_yaml::from_str(DEFAULTS_YAML).unwrap();
    let mut keys = Vec::new();
    leaves(&defaults, "", &mut keys);
    keys.push("preset".into()); // the grid's: selects presets, in no run config
    let schema: Vec<String> = RUN_KEYS.iter().map(|k| k.path.to_string()).collect();
    let unique: BTreeSet<&String> = schema.iter().collect();
    assert_eq!(unique.len(), schema.len(), "a key is in the schema twice");
    let keys: BTreeSet<String> = keys.into_iter().collect();
    let schema: BTreeSet<String> = schema.into_iter().collect();
    let missing: Vec<&String> = keys.difference(&schema).collect();
    let stray: Vec<&String> = schema.difference(&keys).collect();
    assert!(
        missing.is_empty() && stray.is_empty(),
        "keys of defaults.yaml without a schema entry: {missing:?}; schema entries without a key: {stray:?}"
    );

    let policy = serde_yaml::to_value(Policy::default()).unwrap();
    let mut policy_keys = Vec::new();
    leaves(&policy, "", &mut policy_keys);
    let policy_keys: BTreeSet<String> = policy_keys.into_iter().collect();
    let policy_schema: BTreeSet<String> = POLICY_KEYS.iter().map(|k| k.path.to_string()).collect();
    assert_eq!(
        policy_keys, policy_schema,
        "the policy's keys and their schema"
    );
}

/// Values a key of `kind` must refuse, as YAML text: the wrong type, non-finite, huge, empty
/// and just out of range.
fn bad_values(kind: Kind) -> Vec<String> {
    let mut values: Vec<String> = vec!["{ a: 1 }".into()];
    match kind {
        Kind::Real { low, high, .. } => {
            values.extend(
                ["abc", "\"\"", ".nan", ".inf", "-.inf", "1e400", "[1.0]"].map(String::from),
            );
            match low {
                Bound::Open(a) => values.push(format!("{a:?}")),
                Bound::Closed(a) => values.push(format!("{:?}", a - 1.0)),
                Bound::Unbounded => {}
            }
            match high {
                Bound::Open(b) => values.push(format!("{b:?}")),
                Bound::Closed(b) => values.push(format!("{:?}", b + 1.0)),
                Bound::Unbounded => {}
            }
        }
        Kind::Count { min, max, .. } => {
            values.extend(
                [
                    "abc",
                    "\"\"",
                    "-1",
                    "1.5",
                    ".nan",
                    "18446744073709551616",
                    "[1]",
                ]
                .map(String::from),
            );
            if min > 0 {
                values.push((min - 1).to_string());
            }
            if let Some(max) = max {
                values.push((max + 1).to_string());
            }
        }
        Kind::Counts { max_len } => {
            values.extend(["abc", "[]", "[0]", "[-1]", "[1.5]"].map(String::from));
            values.push(format!("[{}]", vec!["8"; max_len + 1].join(", ")));
        }
        Kind::Flag => values.extend(["maybe", "\"\"", "3", "[true]"].map(String::from)),
        Kind::Choice => values.extend(["no_such_name", "\"\"", "3", "[a]"].map(String::from)),
        Kind::Text | Kind::Path => values.extend(["\"\"", "\"  \"", "[a]"].map(String::from)),
        Kind::Names => values.extend(["abc", "3", "[\"\"]", "[[a]]"].map(String::from)),
        Kind::Pattern => {
            values.extend(["\"(\"", "no_group", "\"(a)(b)\"", "[a]"].map(String::from))
        }
    }
    values
}

/// A grid that sets `key` to `value` (YAML text) in its base (the seed through `seeds:`).
fn grid_setting(key: &str, value: &str) -> String {
    if key == "seed" {
        return format!("name: schema\nseeds: [{value}]\n");
    }
    let mut text = String::from("name: schema\nbase:\n");
    let parts: Vec<&str> = key.split('.').collect();
    for (depth, part) in parts.iter().enumerate() {
        let indent = "  ".repeat(depth + 1);
        if depth + 1 == parts.len() {
            text.push_str(&format!("{indent}{part}: {value}\n"));
        } else {
            text.push_str(&format!("{indent}{part}:\n"));
        }
    }
    text
}

/// The plan's answer to a grid (and overrides), a panic turned into `Err`.
fn plan(text: &str, overrides: &[String]) -> std::thread::Result<Result<(), SpecError>> {
    let text = text.to_string();
    let overrides = overrides.to_vec();
    std::panic::catch_unwind(move || {
        let mut grid = Grid::parse(Path::new("schema.yaml"), text)?;
        grid.apply_overrides(&overrides)?;
        ctin_exp::plan::expand(&grid).map(|_| ())
    })
}

#[test]
fn every_key_refuses_every_value_outside_its_kind_from_a_file_and_the_command_line() {
    let mut problems = Vec::new();
    let mut tried = 0;
    for key in RUN_KEYS {
        for value in bad_values(key.kind) {
            tried += 1;
            // From a grid file: the key's path and its position in the file.
            let text = grid_setting(key.path, &value);
            let wanted = if key.path == "seed" {
                "seeds".to_string()
            } else {
                format!("base.{}", key.path)
            };
            match plan(&text, &[]) {
                Err(_) => problems.push(format!("{} = {value} (file): a panic", key.path)),
                Ok(Ok(())) => problems.push(format!("{} = {value} (file): accepted", key.path)),
                Ok(Err(e)) => {
                    let at = e.key_path.to_string();
                    let code = AppError::from(e.clone()).exit_code();
                    if !at.starts_with(&wanted) || e.position.is_none() || code != 2 {
                        problems.push(format!(
                            "{} = {value} (file): refused at {at} {:?}, exit {code}: {e}",
                            key.path, e.position
                        ));
                    }
                }
            }
            // From the command line (an empty value there is null: only for a key without it).
            if value == "\"\"" && key.nullable {
                continue;
            }
            let unquoted = value.trim_matches('"');
            if value.contains(',') || unquoted.is_empty() && key.nullable {
                continue; // a comma sweeps on the command line; the file case covers it
            }
            let over = if key.path == "seed" {
                format!("seeds={value}")
            } else {
                format!("{}={value}", key.path)
            };
            match plan("name: schema\n", std::slice::from_ref(&over)) {
                Err(_) => problems.push(format!("{over}: a panic")),
                Ok(Ok(())) => problems.push(format!("{over}: accepted")),
                Ok(Err(e)) => {
                    let code = AppError::from(e.clone()).exit_code();
                    let said = e.to_string();
                    let names_key =
                        said.contains(key.path) || (key.path == "seed" && said.contains("seeds"));
                    if !names_key || code != 2 {
                        problems.push(format!("{over}: exit {code}: {said}"));
                    }
                }
            }
        }
    }
    assert!(tried > 400, "only {tried} values tried");
    assert!(
        problems.is_empty(),
        "{} of {tried}:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

#[test]
fn every_policy_key_refuses_every_value_outside_its_kind() {
    let mut problems = Vec::new();
    for key in POLICY_KEYS {
        for value in bad_values(key.kind) {
            let text = format!("name: schema\npolicy:\n  {}: {value}\n", key.path);
            match plan(&text, &[]) {
                Err(_) => problems.push(format!("policy.{} = {value}: a panic", key.path)),
                Ok(Ok(())) => problems.push(format!("policy.{} = {value}: accepted", key.path)),
                Ok(Err(e)) => {
                    let at = e.key_path.to_string();
                    if !at.starts_with(&format!("policy.{}", key.path)) || e.position.is_none() {
                        problems.push(format!(
                            "policy.{} = {value}: refused at {at}: {e}",
                            key.path
                        ));
                    }
                }
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_schema_says_what_it_expects_and_what_it_got() {
    let refused = |text: &str| plan(text, &[]).unwrap().unwrap_err().to_string();
    let lr = refused("name: s\nbase: { train: { lr: -0.5 } }\n");
    assert!(
        lr.contains("train.lr") && lr.contains("expected a finite number > 0, got -0.5"),
        "{lr}"
    );
    let rate = refused("name: s\nbase: { dataset: { rate_hz: .nan } }\n");
    assert!(
        rate.contains("expected a number in [10, 2000] Hz, got NaN"),
        "{rate}"
    );
    let threads = refused("name: s\nbase: { threads: 257 }\n");
    assert!(
        threads.contains("expected a whole number from 1 to 256, got 257"),
        "{threads}"
    );
    let knob = refused("name: s\nbase: { model: { name: r_tcn, ctin: { width: 0 } } }\n");
    assert!(
        knob.contains("model.ctin.width")
            && knob.contains("expected null or a whole number ≥ 1, got 0"),
        "a knob of another model is still checked: {knob}"
    );
    let timeout = refused("name: s\npolicy: { timeout_s: -5 }\n");
    assert!(
        timeout.contains("policy.timeout_s") && timeout.contains("got -5"),
        "{timeout}"
    );
}

#[test]
fn the_command_lines_policy_options_go_through_the_same_schema() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("g.yaml"), "name: g\n").unwrap();
    for timeout in ["--timeout=-5", "--timeout=nan", "--timeout=inf"] {
        let output = crate::common::ctin_exp_command(
            dir.path(),
            &["run", "g.yaml", timeout, "--executor", "mock"],
        )
        .output()
        .unwrap();
        let said = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{timeout}: {said}");
        assert!(
            said.contains("policy.timeout_s")
                && said.contains("expected null or a finite number > 0 s"),
            "{timeout}: {said}"
        );
        assert!(
            !dir.path().join("results").exists(),
            "{timeout}: nothing is written"
        );
    }
}

/// Slurm's time-limit forms, as sbatch arguments give them, and the warning they leave room for.
#[test]
fn a_slurm_time_limit_is_read_in_each_of_its_forms_and_bounds_the_warning() {
    use ctin_exp::spec::policy::{Policy, time_limit_s};
    let args = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    for (given, seconds) in [
        (&["--time=90"][..], Some(5400)),
        (&["--time=1:30"], Some(90)),
        (&["--time", "2:00:00"], Some(7200)),
        (&["-t", "1-2"], Some(93600)),
        (&["-t1-0:30"], Some(88_200)),
        (
            &["--partition=cpu", "--time=2-03:04:05"],
            Some(2 * 86400 + 3 * 3600 + 245),
        ),
        (&["--time=UNLIMITED"], None),
        (&["--time=1:2:3:4"], None),
        (&["--partition=cpu"], None),
    ] {
        assert_eq!(time_limit_s(&args(given)), seconds, "{given:?}");
    }
    let policy = |warning: u64, time: &str| Policy {
        sbatch_args: args(&[time]),
        slurm_warning_s: warning,
        ..Policy::default()
    };
    assert!(policy(80, "--time=2").validate().is_ok());
    let refused = policy(81, "--time=2").validate().unwrap_err();
    assert_eq!(refused.path, "slurm_warning_s");
    assert!(
        refused.message.contains("expected at most 80 s"),
        "{}",
        refused.message
    );
    // A one-minute limit leaves no room for a warning; the default warning needs 160 s. Without
    // a limit any warning is fine.
    assert!(policy(30, "--time=1").validate().is_err());
    assert!(policy(120, "--time=2").validate().is_err());
    assert!(policy(120, "--time=2:40").validate().is_ok());
    assert!(policy(120, "--partition=cpu").validate().is_ok());
}
