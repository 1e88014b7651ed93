//! Grid language v2: zip groups, exclude and include rules, and Hydra-style command-line
//! overrides; the plan's size, uniqueness and order as properties over generated grids.

use crate::common::{ctin_exp, stderr, stdout, write};
use ctin_exp::plan::expand;
use ctin_exp::spec::Grid;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use std::collections::BTreeSet;
use std::path::Path;

fn parse(text: &str) -> Result<Grid, String> {
    Grid::parse(Path::new("g.yaml"), text.to_string()).map_err(|e| e.to_string())
}

const V2: &str = "\
name: v2
base:
  model: { preset: tiny }
axes:
  model.name: [r_resnet, r_tcn, r_lstm]
zip:
  - { train.lr: [1e-3, 5e-4], train.batch_size: [32, 64] }
exclude:
  - { model.name: r_lstm, train.lr: 1e-3 }
include:
  - { model.name: ctin, train.lr: 2e-4 }
seeds: [1, 2]
";

#[test]
fn zip_groups_advance_together_excludes_drop_and_includes_add() {
    let plan = expand(&parse(V2).unwrap()).unwrap();
    // 3 models × 2 zipped settings − 1 excluded + 1 included, × 2 seeds.
    assert_eq!(plan.runs.len(), (3 * 2 - 1 + 1) * 2);
    let labels: Vec<&str> = plan.runs.iter().map(|r| r.label.as_str()).collect();
    assert_eq!(
        labels[0],
        "model.name=r_resnet train.batch_size=32 train.lr=0.001 seed=1"
    );
    assert!(labels.contains(&"model.name=r_tcn train.batch_size=64 train.lr=0.0005 seed=2"));
    assert!(
        !labels
            .iter()
            .any(|l| l.contains("r_lstm") && l.contains("lr=0.001")),
        "excluded"
    );
    assert!(
        !labels
            .iter()
            .any(|l| l.contains("batch_size=32 train.lr=0.0005")),
        "zipped lists never cross"
    );
    assert_eq!(labels[10], "model.name=ctin train.lr=0.0002 seed=1");
    assert_eq!(plan.runs[10].spec.model.name.name(), "ctin");
    assert_eq!(
        plan.axis_keys,
        ["model.name", "train.lr", "train.batch_size"]
    );
}

#[test]
fn rules_that_cannot_work_are_refused_with_their_position() {
    let cases = [
        (
            V2.replace("train.batch_size: [32, 64]", "train.batch_size: [32]"),
            "g.yaml:7:",
            "must be as long: `train.lr` has 2 values, `train.batch_size` has 1",
        ),
        (
            V2.replace("{ model.name: r_lstm, train.lr: 1e-3 }", "{ loss: mse }"),
            "g.yaml:9:",
            "`loss` is not an axis",
        ),
        (
            V2.replace(
                "{ model.name: r_lstm, train.lr: 1e-3 }",
                "{ model.name: ctin }",
            ),
            "g.yaml:9:",
            "ctin is not one of the values of axis `model.name`, so this rule would never match",
        ),
        (
            V2.replace("zip:\n  - { train.lr", "axes2:\n  - { train.lr"),
            "g.yaml",
            "unknown field `axes2`",
        ),
    ];
    for (text, place, message) in &cases {
        let error = parse(text).expect_err(message);
        assert!(
            error.starts_with(place) && error.contains(message),
            "{error}"
        );
    }
    // A wrong value in an include entry is reported where it is written.
    let bad = V2.replace(
        "{ model.name: ctin, train.lr: 2e-4 }",
        "{ model.name: ctin, train.lr: fast }",
    );
    let error = expand(&parse(&bad).unwrap()).unwrap_err().to_string();
    assert!(
        error.starts_with("g.yaml:11:") && error.contains("include[0].\"train.lr\""),
        "{error}"
    );
    // An include that repeats a combination is a duplicate run.
    let twice = V2.replace(
        "{ model.name: ctin, train.lr: 2e-4 }",
        "{ model.name: r_tcn, train.lr: 1e-3, train.batch_size: 32 }",
    );
    let error = expand(&parse(&twice).unwrap()).unwrap_err().to_string();
    assert!(
        error.contains("resolve to the same configuration"),
        "{error}"
    );
}

/// Generated grids: the plan has product − excluded + included runs per seed, unique RunIds,
/// the same order every time.
#[test]
fn plan_size_uniqueness_and_order_hold_for_generated_grids() {
    // Keys whose every value in the pools below is valid for R-ResNet.
    let pools: [(&str, &[&'static str]); 4] = [
        ("train.epochs", &["1", "2", "3", "4"]),
        ("train.batch_size", &["8", "16", "32"]),
        ("train.patience", &["1", "2", "5", "9", "12"]),
        ("train.min_delta", &["0.0", "0.001", "0.01"]),
    ];
    let mut rng = StdRng::seed_from_u64(7);
    for case in 0..40 {
        let axes = rng.random_range(1..=pools.len());
        let zip_last_two = axes >= 3 && rng.random_range(0..2) == 1;
        let mut chosen: Vec<(&str, Vec<&'static str>)> = Vec::new();
        for (key, pool) in &pools[..axes] {
            let n = rng.random_range(1..=pool.len());
            chosen.push((key, pool[..n].to_vec()));
        }
        if zip_last_two {
            let n = chosen[axes - 1].1.len().min(chosen[axes - 2].1.len());
            chosen[axes - 1].1.truncate(n);
            chosen[axes - 2].1.truncate(n);
        }
        let free = if zip_last_two { axes - 2 } else { axes };
        let list = |(key, values): &(&str, Vec<&str>)| format!("{key}: [{}]", values.join(", "));
        let mut text =
            "name: gen\nbase: { model: { name: r_resnet, preset: tiny } }\naxes:\n".to_string();
        for axis in &chosen[..free] {
            text.push_str(&format!("  {}\n", list(axis)));
        }
        if zip_last_two {
            text.push_str(&format!(
                "zip:\n  - {{ {}, {} }}\n",
                list(&chosen[axes - 2]),
                list(&chosen[axes - 1])
            ));
        }
        // Random exclude rules over the first axis (and the second where it is free); a
        // condition is one value or a list of values (any of which matches).
        let condition = |rng: &mut StdRng, values: &[&'static str]| -> Vec<&'static str> {
            let n = if rng.random_range(0..3) == 0 {
                rng.random_range(1..=values.len())
            } else {
                1
            };
            let mut picked: Vec<&str> = values.to_vec();
            picked.shuffle(rng);
            picked.truncate(n);
            picked
        };
        let mut rules: Vec<Vec<(usize, Vec<&str>)>> = Vec::new();
        for _ in 0..rng.random_range(0..3) {
            let mut rule = vec![(0, condition(&mut rng, &chosen[0].1))];
            if free >= 2 && rng.random_range(0..2) == 1 {
                rule.push((1, condition(&mut rng, &chosen[1].1)));
            }
            rules.push(rule);
        }
        if !rules.is_empty() {
            text.push_str("exclude:\n");
            for rule in &rules {
                let items: Vec<String> = rule
                    .iter()
                    .map(|(a, values)| match values.as_slice() {
                        [one] => format!("{}: {one}", chosen[*a].0),
                        many => format!("{}: [{}]", chosen[*a].0, many.join(", ")),
                    })
                    .collect();
                text.push_str(&format!("  - {{ {} }}\n", items.join(", ")));
            }
        }
        let includes = rng.random_range(0..3);
        if includes > 0 {
            text.push_str("include:\n");
            for k in 0..includes {
                // A learning rate no axis has: never a duplicate of an expanded run.
                text.push_str(&format!("  - {{ train.lr: {}e-5 }}\n", k + 1));
            }
        }
        let seeds = rng.random_range(1..=3);
        let seed_list: Vec<String> = (0..seeds).map(|s| s.to_string()).collect();
        text.push_str(&format!("seeds: [{}]\n", seed_list.join(", ")));

        // Brute force: every combination of the dimensions, minus those a rule matches.
        let mut dimensions: Vec<usize> = chosen[..free].iter().map(|(_, v)| v.len()).collect();
        if zip_last_two {
            dimensions.push(chosen[axes - 1].1.len());
        }
        let total: usize = dimensions.iter().product();
        let mut kept = 0;
        for index in 0..total {
            let mut rest = index;
            let mut at = vec![0; dimensions.len()];
            for d in (0..dimensions.len()).rev() {
                at[d] = rest % dimensions[d];
                rest /= dimensions[d];
            }
            let excluded = rules
                .iter()
                .any(|rule| rule.iter().all(|(a, v)| v.contains(&chosen[*a].1[at[*a]])));
            kept += usize::from(!excluded);
        }
        let grid = parse(&text).unwrap_or_else(|e| panic!("case {case}: {e}\n{text}"));
        let plan = expand(&grid).unwrap_or_else(|e| panic!("case {case}: {e}\n{text}"));
        assert_eq!(
            plan.runs.len(),
            (kept + includes) * seeds,
            "case {case}\n{text}"
        );
        let ids: BTreeSet<_> = plan.runs.iter().map(|r| &r.id).collect();
        assert_eq!(ids.len(), plan.runs.len(), "case {case}: duplicate RunIds");
        assert_eq!(
            plan,
            expand(&grid).unwrap(),
            "case {case}: order is deterministic"
        );
    }
}

#[test]
fn command_line_overrides_set_sweep_and_fail_with_the_argument() {
    let dir = tempfile::tempdir().unwrap();
    let grid = write(dir.path(), "g.yaml", V2);
    let grid = grid.to_str().unwrap();
    let plan = ctin_exp(
        dir.path(),
        &[
            "plan",
            grid,
            "model.name=r_tcn,r_lstm",
            "train.epochs=3",
            "seeds=4,5,6",
        ],
    );
    assert!(plan.status.success(), "{}", stderr(&plan));
    let text = stdout(&plan);
    // 2 models × 2 zipped − 1 excluded + 1 included, × 3 seeds.
    assert_eq!(
        text.matches("to run").count(),
        (2 * 2 - 1 + 1) * 3,
        "{text}"
    );
    assert!(
        text.contains("model.name=r_lstm train.batch_size=64 train.lr=0.0005 seed=6"),
        "{text}"
    );
    assert!(!text.contains("r_resnet"), "{text}");

    // A single value fixes the key: the axis leaves the labels, its exclude rule with it.
    let fixed = ctin_exp(dir.path(), &["plan", grid, "model.name=r_lstm", "--json"]);
    assert!(fixed.status.success(), "{}", stderr(&fixed));
    let text = stdout(&fixed);
    assert!(
        text.contains("train.batch_size=64 train.lr=0.0005 seed=1"),
        "{text}"
    );
    assert!(
        !text.contains("train.batch_size=32 train.lr=0.001 seed=1 "),
        "excluded for r_lstm: {text}"
    );
    assert!(!text.contains("model.name=r_lstm train"), "{text}");

    for (args, expected) in [
        (
            vec!["train.epochs=many"],
            "<command line>: at `train.epochs`: `train.epochs=many`:",
        ),
        (
            vec!["train.lr=1e-3,1e-4"],
            "`train.lr=1e-3,1e-4`: this key is in a zip group",
        ),
        (vec!["nonsense"], "`nonsense`: expected key=value"),
        (vec!["seeds=a,b"], "expected seeds as whole numbers"),
        (
            vec!["model.name=r_tcn,nope"],
            "<command line>: at `model.name`: `model.name=nope`:",
        ),
    ] {
        let mut all = vec!["plan", grid];
        all.extend(args.iter().copied());
        let out = ctin_exp(dir.path(), &all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(expected),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

#[test]
fn a_grid_extends_another_and_errors_point_at_the_file_that_wrote_the_value() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "parent.yaml", V2);
    let child = write(
        dir.path(),
        "child.yaml",
        "\
extends: parent.yaml
name: child
base:
  train: { epochs: 2 }
axes:
  model.name: [r_tcn, r_lstm]
  train.patience: [3, 6]
",
    );
    let grid = Grid::load(&child).unwrap();
    assert_eq!(grid.name, "child");
    assert_eq!(grid.seeds, [1, 2], "seeds inherited");
    let plan = expand(&grid).unwrap();
    // (2 models × 2 patiences × 2 zipped − 2 excluded r_lstm × 1e-3) + 1 include, × 2 seeds.
    assert_eq!(plan.runs.len(), (2 * 2 * 2 - 2 + 1) * 2);
    assert!(
        plan.runs.iter().all(|r| r.spec.train.epochs == 2),
        "bases merge"
    );
    assert!(
        plan.runs
            .iter()
            .all(|r| r.spec.model.preset == ctin_exp::spec::SizePreset::Tiny),
        "the parent's base stays"
    );
    assert!(
        !plan.runs.iter().any(|r| r.label.contains("r_resnet")),
        "the axis is replaced"
    );
    assert!(
        plan.runs
            .iter()
            .any(|r| r.label.contains("model.name=ctin train.lr=0.0002"))
    );

    // A bad value the parent's base set is reported in the parent's file.
    write(
        dir.path(),
        "parent.yaml",
        &V2.replace("preset: tiny", "preset: huge"),
    );
    let error = expand(&Grid::load(&child).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        error.starts_with(&format!("{}:3:", dir.path().join("parent.yaml").display())),
        "{error}"
    );
    // One in the child's own axis, in the child's.
    write(dir.path(), "parent.yaml", V2);
    let broken = write(
        dir.path(),
        "broken.yaml",
        "extends: parent.yaml\naxes:\n  model.name: [r_tcn, nope]\n",
    );
    let error = expand(&Grid::load(&broken).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        error.starts_with(&format!("{}:3:", broken.display())) && error.contains("nope"),
        "{error}"
    );
    // A cycle is refused, naming `extends`.
    write(dir.path(), "a.yaml", "extends: b.yaml\nname: a\n");
    write(dir.path(), "b.yaml", "extends: a.yaml\nname: b\n");
    let error = Grid::load(&dir.path().join("a.yaml"))
        .unwrap_err()
        .to_string();
    assert!(error.contains("extends itself"), "{error}");
    // A missing parent is refused at this file's `extends:`, in the user's spelling, with the
    // path looked for; so is a parent that is a folder.
    let orphan = write(
        dir.path(),
        "orphan.yaml",
        "name: o\nextends: ./sub/../gone.yaml\n",
    );
    let error = Grid::load(&orphan).unwrap_err().to_string();
    assert!(
        error.starts_with(&format!("{}:2:10: at `extends`", orphan.display()))
            && error.contains("\"./sub/../gone.yaml\"")
            && error.contains("No such file"),
        "{error}"
    );
    std::fs::create_dir(dir.path().join("folder.yaml")).unwrap();
    let error = Grid::load(&write(dir.path(), "f.yaml", "extends: folder.yaml\n"))
        .unwrap_err()
        .to_string();
    assert!(
        error.contains(":1:10: at `extends`") && error.contains("not a regular file"),
        "{error}"
    );
}

#[test]
fn presets_bundle_settings_and_layer_under_the_base() {
    let grid = parse(
        "name: p\npresets:\n  short: { train: { epochs: 3, patience: 1 } }\nbase:\n  preset: cpu\n  train: { patience: 2 }\naxes:\n  preset: [cpu, [cpu, short]]\n",
    )
    .unwrap();
    let plan = expand(&grid).unwrap();
    let [cpu, short] = &plan.runs[..] else {
        panic!("two runs: {:?}", plan.runs.len())
    };
    // The built-in `cpu`: its widths and budget; the base's own patience wins over it.
    assert_eq!(cpu.spec.model.preset, ctin_exp::spec::SizePreset::Cpu);
    assert_eq!(cpu.spec.train.epochs, 30);
    assert_eq!(cpu.spec.train.max_windows_per_epoch, Some(8192));
    assert_eq!(cpu.spec.train.patience, 2, "the base wins over a preset");
    // A list applies its presets in order: the grid's own `short` over `cpu`.
    assert_eq!(short.spec.train.epochs, 3);
    assert_eq!(short.spec.train.max_windows_per_epoch, Some(8192));
    assert_eq!(short.axes["preset"], "[\"cpu\",\"short\"]");
    // A preset names settings, not itself: the same settings written out give the same RunId.
    let written = parse(
        "name: w\nbase:\n  model: { preset: cpu }\n  train: { epochs: 30, patience: 2, max_windows_per_epoch: 8192 }\n",
    )
    .unwrap();
    assert_eq!(expand(&written).unwrap().runs[0].id, cpu.id);
    // The paper preset, on the command line.
    let mut grid = parse("name: q\n").unwrap();
    grid.apply_overrides(&["preset=paper".into()]).unwrap();
    let spec = &expand(&grid).unwrap().runs[0].spec;
    assert_eq!(spec.model.preset, ctin_exp::spec::SizePreset::Paper);
    assert_eq!(spec.train.patience, 30);

    // Refusals name the position.
    let error = expand(&parse("name: u\nbase:\n  preset: fast\n").unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        error.starts_with("g.yaml:3:")
            && error.contains("unknown preset `fast`; known: cpu, paper, tiny"),
        "{error}"
    );
    let error = parse("name: b\npresets:\n  bad: { train: { epoch: 3 } }\n").unwrap_err();
    assert!(
        error.starts_with("g.yaml:3:")
            && error.contains("presets.bad.train.epoch")
            && error.contains("unknown field `epoch`"),
        "{error}"
    );
    let error = parse("name: n\npresets:\n  nest: { preset: cpu }\n").unwrap_err();
    assert!(error.contains("cannot select other presets"), "{error}");
    // A value out of range in a preset is refused where the preset writes it, once a run uses it.
    let grid =
        parse("name: r\npresets:\n  none:\n    train: { epochs: 0 }\nbase: { preset: none }\n")
            .unwrap();
    let error = expand(&grid).unwrap_err().to_string();
    assert!(
        error.starts_with("g.yaml:4:") && error.contains("at `presets.none.train.epochs`"),
        "{error}"
    );
    // A built-in preset beside the base's own model and loss.
    let grid = parse("name: t\nbase: { preset: tiny, model: { name: ctin }, loss: cnl }\naxes:\n  train.patience: [1]\n").unwrap();
    assert!(expand(&grid).is_ok(), "tiny + CTIN + CNL is a valid run");
    // A preset that fits some models and not others is not refused until a run uses it.
    parse("name: f\npresets:\n  integral: { loss: ivl }\n").unwrap();
    // A value that only fails beside the run's other settings points at the preset that set it.
    let grid = parse(
        "name: c\npresets:\n  integral: { loss: ivl }\nbase:\n  preset: integral\n  model: { name: r_resnet }\n",
    )
    .expect("a preset that fits R-TCN is not refused on its own");
    let error = expand(&grid).unwrap_err().to_string();
    assert!(
        error.starts_with("g.yaml:3:") && error.contains("at `presets.integral.loss`"),
        "{error}"
    );
}

#[test]
fn an_exclude_list_matches_any_of_its_values() {
    let grid = parse(
        "name: x\naxes:\n  model.name: [r_resnet, r_tcn, ctin]\n  loss: [mse, ivl, ivl_cnl]\nexclude:\n  - { model.name: [r_resnet, r_tcn], loss: [ivl, ivl_cnl] }\n  - { model.name: ctin, loss: mse }\n  - { model.name: r_resnet, loss: ivl }\n",
    )
    .unwrap();
    let labels: Vec<String> = expand(&grid)
        .unwrap()
        .runs
        .iter()
        .map(|r| r.variant())
        .collect();
    assert_eq!(
        labels,
        [
            "loss=mse model.name=r_resnet",
            "loss=mse model.name=r_tcn",
            "loss=ivl model.name=ctin",
            "loss=ivl_cnl model.name=ctin"
        ]
    );
    // A list that is itself a value of the axis is that value, not "any of".
    let grid = parse(
        "name: l\nbase: { model: { name: r_tcn, preset: tiny } }\naxes:\n  model.r_tcn.channels: [[8, 8], [16]]\nexclude:\n  - { model.r_tcn.channels: [16] }\n",
    )
    .unwrap();
    assert_eq!(expand(&grid).unwrap().runs.len(), 1);
    let error = parse("name: s\naxes:\n  loss: [mse, ivl]\nexclude:\n  - { loss: [ivl, cnl] }\n")
        .unwrap_err();
    assert!(
        error.starts_with("g.yaml:5:")
            && error.contains("cnl is not one of the values of axis `loss`"),
        "{error}"
    );
}

#[test]
fn dataset_roots_are_parameters_and_a_missing_one_stops_run_but_not_plan() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("datasets")).unwrap();
    std::fs::create_dir_all(dir.path().join("experiments")).unwrap();
    write(
        &dir.path().join("datasets"),
        "rooms.yaml",
        "name: rooms\nformat: ronin\nroot: rooms\nrate_hz: 200\norientation: { train: ground_truth, test: device }\ntrain_step: 10\nunseen_subjects: [room4]\nsubject_pattern: \"^tumvi_(room[0-9]+)_\"\n",
    );
    let grid = write(
        &dir.path().join("experiments"),
        "g.yaml",
        "name: g\nbase:\n  dataset: { manifest: rooms }\naxes:\n  model.name: [sins, pdr]\n",
    );
    let grid = grid.to_str().unwrap();
    // The manifest's default root (datasets/rooms) is missing: plan lists the runs and the path.
    let plan = ctin_exp(dir.path(), &["plan", grid, "--no-estimate"]);
    assert!(plan.status.success(), "{}", stderr(&plan));
    let text = stdout(&plan);
    assert_eq!(text.matches("no dataset").count(), 2, "{text}");
    assert!(text.contains("missing datasets"), "{text}");
    assert!(
        text.contains("datasets/rooms: dataset.root: does not exist"),
        "the path looked for: {text}"
    );
    assert!(
        text.contains("datasets/rooms.yaml:3:7: at `root`") && text.contains("does not exist"),
        "the manifest's default root, pointed at: {text}"
    );
    assert!(text.contains("roots.MANIFEST=PATH"), "{text}");
    // `run` refuses before anything is written.
    let run = ctin_exp(dir.path(), &["run", grid, "--executor", "mock"]);
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("datasets/rooms: dataset.root: does not exist"),
        "{}",
        stderr(&run)
    );
    assert!(!dir.path().join("results").exists(), "nothing written");
    // `roots.rooms=PATH` points the manifest at the real TUM-VI rooms.
    let rooms = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets/tumvi-room-ronin");
    let root = format!("roots.rooms={}", rooms.display());
    let plan = ctin_exp(dir.path(), &["plan", grid, &root, "--no-estimate"]);
    let text = stdout(&plan);
    assert!(
        plan.status.success() && !text.contains("no dataset"),
        "{text}{}",
        stderr(&plan)
    );
    assert_eq!(text.matches("to run").count(), 2, "{text}");
    // The same from the grid file.
    let with_roots = write(
        &dir.path().join("experiments"),
        "r.yaml",
        &format!("extends: g.yaml\nroots: {{ rooms: {} }}\n", rooms.display()),
    );
    let grid = Grid::load(&with_roots).unwrap();
    let plan = expand(&grid).unwrap();
    assert_eq!(
        plan.runs[0].spec.dataset.root.as_deref(),
        Some(rooms.to_str().unwrap())
    );
    let wrong = ctin_exp(
        dir.path(),
        &[
            "plan",
            "experiments/g.yaml",
            "roots.rooms=/no/such/rooms",
            "--no-estimate",
        ],
    );
    assert!(
        stdout(&wrong).contains("<command line>: at `roots.rooms`: /no/such/rooms"),
        "{}",
        stdout(&wrong)
    );
    // A misspelt name is not silently ignored.
    let typo = ctin_exp(
        dir.path(),
        &[
            "plan",
            "experiments/g.yaml",
            "roots.room=/x",
            "--no-estimate",
        ],
    );
    assert!(
        stderr(&typo)
            .contains("warning: roots.room is not used: this grid's runs use the manifests rooms"),
        "{}",
        stderr(&typo)
    );
    let error = ctin_exp(dir.path(), &["plan", "experiments/g.yaml", "roots.=x"]);
    assert_eq!(error.status.code(), Some(2));
    assert!(
        stderr(&error).contains("expected roots.MANIFEST=PATH"),
        "{}",
        stderr(&error)
    );
}
