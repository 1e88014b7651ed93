//! Grid parsing and validation: every refusal names file, position and key path.

use ctin_exp::spec::{Grid, ModelKind, SpecError};
use std::path::Path;

fn parse(text: &str) -> Result<Grid, SpecError> {
    Grid::parse(Path::new("grid.yaml"), text.to_string())
}

fn expand_error(text: &str) -> SpecError {
    let grid = parse(text).expect("grid parses");
    ctin_exp::plan::expand(&grid).expect_err("expansion must fail")
}

#[test]
fn defaults_parse_and_validate() {
    let grid = parse("name: d\n").unwrap();
    let spec = grid
        .resolve(&[], 0)
        .expect("the embedded defaults are a valid run");
    assert_eq!(spec.model.name, ModelKind::RResnet);
    assert_eq!(spec.train.lr, 5e-4);
    assert_eq!(spec.train.patience, 30);
    assert_eq!(spec.train.adam_epsilon, 1e-8);
    assert_eq!(spec.preprocess.window, 200);
}

#[test]
fn defaults_document_every_key() {
    // Every key of the defaults file has a comment above it; consecutive keys of one indentation
    // may share one comment (e.g. lr, weight_decay, adam_epsilon).
    let lines: Vec<&str> = ctin_exp::spec::DEFAULTS_YAML.lines().collect();
    let indent = |l: &str| l.len() - l.trim_start().len();
    let is_key =
        |l: &str| !l.trim().is_empty() && !l.trim_start().starts_with('#') && l.contains(':');
    for (i, line) in lines.iter().enumerate() {
        if !is_key(line) || line.trim_end().ends_with(':') {
            continue;
        }
        let mut j = i;
        while j > 0
            && is_key(lines[j - 1])
            && !lines[j - 1].trim_end().ends_with(':')
            && indent(lines[j - 1]) == indent(line)
        {
            j -= 1;
        }
        let above = if j > 0 { lines[j - 1].trim_start() } else { "" };
        assert!(
            above.starts_with('#'),
            "defaults.yaml line {}: `{}` has no comment above it",
            i + 1,
            line.trim()
        );
    }
}

#[test]
fn syntax_error_names_line_and_column() {
    let error = parse("name: x\nbase: {train: [1, 2\n").unwrap_err();
    assert_eq!(error.file, Path::new("grid.yaml"));
    let (line, _) = error.position.expect("a position");
    assert!(line >= 2, "{error}");
}

#[test]
fn unknown_top_level_key_is_rejected_with_position() {
    let error = parse("name: x\nseedz: [1]\n").unwrap_err();
    assert_eq!(error.position.map(|p| p.0), Some(2), "{error}");
    assert!(error.message.contains("unknown field `seedz`"), "{error}");
}

#[test]
fn unknown_nested_key_in_base_names_its_path_and_line() {
    let error = expand_error("name: x\nbase:\n  train:\n    epochs: 3\n    lrr: 0.1\n");
    assert_eq!(error.key_path.to_string(), "base.train.lrr");
    assert!(error.message.contains("unknown field `lrr`"), "{error}");
    assert_eq!(error.position.map(|p| p.0), Some(5), "{error}");
    let text = error.to_string();
    assert!(text.starts_with("grid.yaml:5:"), "{text}");
}

#[test]
fn unknown_model_in_an_axis_names_the_axis_value() {
    let error = expand_error("name: x\naxes:\n  model.name: [r_resnet, ctn]\n");
    assert_eq!(error.key_path.to_string(), "axes.\"model.name\"[1]");
    assert!(error.message.contains("unknown variant `ctn`"), "{error}");
    assert!(
        error.message.contains("r_resnet"),
        "the message lists what is expected: {error}"
    );
    assert_eq!(error.position, Some((3, 26)), "{error}");
}

#[test]
fn unknown_loss_and_dataset_are_rejected() {
    let error = expand_error("name: x\nbase:\n  loss: ivl2\n");
    assert_eq!(error.key_path.to_string(), "base.loss");
    assert_eq!(error.position.map(|p| p.0), Some(3));
    let error = expand_error("name: x\nbase:\n  dataset:\n    format: oxiod9\n");
    assert_eq!(error.key_path.to_string(), "base.dataset.format");
    assert!(error.message.contains("synthetic"), "{error}");
}

#[test]
fn wrong_type_is_rejected() {
    let error = expand_error("name: x\nbase:\n  train: { epochs: many }\n");
    assert_eq!(error.key_path.to_string(), "base.train.epochs");
    assert_eq!(error.position.map(|p| p.0), Some(3));
}

#[test]
fn out_of_range_value_is_rejected_with_its_path() {
    let error = expand_error("name: x\naxes:\n  train.lr: [0.001, -1.0]\n");
    assert_eq!(error.key_path.to_string(), "axes.\"train.lr\"[1]");
    assert!(
        error
            .message
            .contains("expected a finite number > 0, got -1"),
        "{error}"
    );
    assert_eq!(error.position.map(|p| p.0), Some(3));
}

#[test]
fn empty_axis_is_rejected() {
    let error = parse("name: x\naxes:\n  model.name: []\n").unwrap_err();
    assert_eq!(error.key_path.to_string(), "axes.\"model.name\"");
    assert!(error.message.contains("no values"), "{error}");
    assert_eq!(error.position.map(|p| p.0), Some(3));
}

#[test]
fn unsafe_grid_names_are_rejected() {
    for name in ["../escape", "a/b", ".hidden", ""] {
        let error = parse(&format!("name: {name:?}\n")).unwrap_err();
        assert_eq!(error.key_path.to_string(), "name", "{name}: {error}");
    }
}

#[test]
fn duplicate_seeds_are_rejected() {
    let error = parse("name: x\nseeds: [1, 2, 1]\n").unwrap_err();
    assert_eq!(error.key_path.to_string(), "seeds[2]");
}

#[test]
fn an_axis_value_mapping_merges_into_the_defaults() {
    let grid = parse("name: x\naxes:\n  train: [{epochs: 7}]\n").unwrap();
    let spec = grid.resolve(&[0], 0).unwrap();
    assert_eq!(spec.train.epochs, 7);
    assert_eq!(
        spec.train.batch_size, 64,
        "keys not in the axis value keep their defaults"
    );
}

/// The parser's own refusal of `text`, read whole (the slow path `yaml_limits` avoids).
fn whole_text_refusal(text: &str) -> String {
    let deserializer = serde_yaml::Deserializer::from_str(text);
    serde_path_to_error::deserialize::<_, serde_yaml::Value>(deserializer)
        .expect_err("nested beyond the parser's limit")
        .to_string()
}

#[test]
fn deep_flow_nesting_is_refused_from_a_shortened_copy_exactly_as_from_the_whole_text() {
    use ctin_exp::spec::yaml_limits;
    let deep = |open: &str, close: &str, depth: usize| {
        format!("{}1{}", open.repeat(depth), close.repeat(depth))
    };
    let cases = [
        format!("name: d\nx: {}\n", deep("[", "]", 3000)),
        format!("name: d\nx: {}\n", deep("{a: ", "}", 1500)),
        // Block levels first, then flow: the limit counts both.
        format!("a:\n  b:\n    - c: {}\n", deep("[", "]", 2000)),
        // Brackets in quotes and comments before the deep part do not count, nor shift it.
        format!(
            "q: \"[[[{{\\\"]\" # [[[[\nr: 'it''s [['\nx: [{}, 'a']\n",
            deep("[", "]", 2000)
        ),
    ];
    for text in &cases {
        assert!(
            yaml_limits::shortened_past_excess_nesting(text).is_some(),
            "the lexical pass sees the excess in {:.40}",
            text
        );
        let fast = yaml_limits::deserialize::<serde_yaml::Value>(text)
            .expect_err("nested beyond the parser's limit")
            .to_string();
        assert!(fast.contains("recursion limit exceeded"), "{fast}");
        assert_eq!(fast, whole_text_refusal(text));
    }
}

#[test]
fn brackets_the_lexical_pass_misreads_still_parse_as_the_parser_reads_them() {
    use ctin_exp::spec::yaml_limits;
    let brackets = "[".repeat(1300);
    // In a quoted scalar or a comment: not nesting, and not taken for it.
    for text in [
        format!("a: \"{brackets}\"\n"),
        format!("a: 1 # {brackets}\n"),
    ] {
        assert!(yaml_limits::shortened_past_excess_nesting(&text).is_none());
        assert!(yaml_limits::deserialize::<serde_yaml::Value>(&text).is_ok());
    }
    // In a block scalar, or inside a plain scalar: text as well.
    let text = format!("a: |\n  {brackets}\n\n  x\nb: 2\nc: x {brackets}\n");
    assert!(yaml_limits::shortened_past_excess_nesting(&text).is_none());
    let value = yaml_limits::deserialize::<serde_yaml::Value>(&text).expect("a block scalar");
    assert_eq!(
        value["a"].as_str(),
        Some(format!("{brackets}\n\nx\n").as_str())
    );
    assert_eq!(value["b"].as_i64(), Some(2));
    // Where the pass is fooled (an unquoted bracket run after a plain scalar's line break), the
    // shortened copy is not refused before the excess, and the whole text is parsed.
    let text = format!("a: x\n  {brackets}\nb: 2\n");
    assert!(yaml_limits::shortened_past_excess_nesting(&text).is_some());
    let value = yaml_limits::deserialize::<serde_yaml::Value>(&text).expect("a plain scalar");
    assert_eq!(value["a"].as_str(), Some(format!("x {brackets}").as_str()));
}

#[test]
fn a_grid_as_large_as_allowed_and_all_brackets_is_refused_for_its_depth() {
    // 800 kB of nesting: the whole-text scanner would take hours (quadratic in depth).
    let depth = 400_000;
    let text = format!(
        "name: d\nbase:\n  x: {}1{}\n",
        "[".repeat(depth),
        "]".repeat(depth)
    );
    let error = parse(&text).expect_err("nested beyond the parser's limit");
    assert_eq!(
        error.to_string(),
        "grid.yaml:3:132: at `base.x[0][0][0][0][0][0]`: nested more than 128 levels deep \
         (recursion limit exceeded); expected a grid of a few levels"
    );
}

/// Each variant's hand-written `name()` is serde's spelling of it.
fn assert_names_are_serdes<T: serde::de::DeserializeOwned + std::fmt::Debug>(
    name: impl Fn(&T) -> &'static str,
) {
    let variants = crate::common::serde_variants::<T>();
    assert!(!variants.is_empty(), "{}", std::any::type_name::<T>());
    for spelled in variants {
        let value: T = serde_json::from_value(spelled.clone().into()).unwrap();
        assert_eq!(name(&value), spelled, "{value:?}");
    }
}

#[test]
fn every_enums_name_is_serdes_spelling_of_it() {
    use ctin_exp::spec::metrics::{Metric, MetricConvention};
    use ctin_exp::spec::{ClaimGroup, DatasetFormat, LossKind, ModelKind, SelectOn, SizePreset};
    assert_names_are_serdes::<ModelKind>(|v| v.name());
    assert_names_are_serdes::<DatasetFormat>(|v| v.name());
    assert_names_are_serdes::<SizePreset>(|v| v.name());
    assert_names_are_serdes::<LossKind>(|v| v.name());
    assert_names_are_serdes::<SelectOn>(|v| v.name());
    assert_names_are_serdes::<ClaimGroup>(|v| v.name());
    assert_names_are_serdes::<MetricConvention>(|v| v.name());
    assert_names_are_serdes::<Metric>(|v| v.column());
}
