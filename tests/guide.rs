//! The user guide's examples, checked as written: every YAML block of the guide's pages is planned
//! (a grid), resolved (a fragment of settings) or loaded (a manifest); every `ctin-exp` command
//! line is parsed by the real command line and its grid planned with its overrides; the table of
//! every key is the one generated from the embedded defaults; the nightly script runs.

use crate::common::write;
use clap::Parser;
use ctin_exp::cli::{Cli, Command};
use ctin_exp::spec::Grid;
use std::path::{Path, PathBuf};

/// The guide's pages (README.md links the others).
const PAGES: [&str; 4] = [
    "README.md",
    "experiments/README.md",
    "datasets/README.md",
    "reports/README.md",
];

/// A fenced code block of a page.
struct Block {
    page: &'static str,
    /// 1-based line of its opening fence.
    line: usize,
    info: String,
    text: String,
}

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn blocks() -> Vec<Block> {
    let mut blocks = Vec::new();
    for page in PAGES {
        let text = std::fs::read_to_string(repo().join(page)).unwrap();
        let mut open: Option<Block> = None;
        for (i, line) in text.lines().enumerate() {
            match (&mut open, line.strip_prefix("```")) {
                (None, Some(info)) => {
                    open = Some(Block {
                        page,
                        line: i + 1,
                        info: info.trim().to_string(),
                        text: String::new(),
                    })
                }
                (Some(_), Some(_)) => blocks.push(open.take().unwrap()),
                (Some(block), None) => {
                    block.text.push_str(line);
                    block.text.push('\n');
                }
                (None, None) => {}
            }
        }
        assert!(open.is_none(), "{page}: a code block is not closed");
    }
    blocks
}

/// A scratch project holding copies of the shipped grids (so an example may extend them); the
/// manifests are found in ./datasets (the tests run in the repository).
fn scratch() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let experiments = dir.path().join("experiments");
    std::fs::create_dir_all(&experiments).unwrap();
    for entry in std::fs::read_dir(repo().join("experiments")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            std::fs::copy(&path, experiments.join(path.file_name().unwrap())).unwrap();
        }
    }
    dir
}

const GRID_KEYS: [&str; 14] = [
    "claims",
    "test_on",
    "name",
    "description",
    "extends",
    "base",
    "axes",
    "zip",
    "exclude",
    "include",
    "presets",
    "roots",
    "seeds",
    "policy",
];

#[test]
fn every_yaml_example_plans_resolves_or_loads() {
    let scratch = scratch();
    let config_keys: Vec<String> =
        serde_yaml::from_str::<serde_yaml::Mapping>(ctin_exp::spec::DEFAULTS_YAML)
            .unwrap()
            .keys()
            .filter_map(|k| k.as_str().map(str::to_string))
            .collect();
    let mut checked = 0;
    for (n, block) in blocks()
        .iter()
        .enumerate()
        .filter(|(_, b)| b.info == "yaml")
    {
        let at = format!("{}:{}", block.page, block.line);
        let value: serde_yaml::Mapping = serde_yaml::from_str(&block.text)
            .unwrap_or_else(|e| panic!("{at}: the example is not YAML: {e}"));
        let keys: Vec<&str> = value.keys().filter_map(|k| k.as_str()).collect();
        let file = scratch.path().join(format!("experiments/guide_{n}.yaml"));
        if keys.contains(&"format") {
            // A dataset manifest.
            std::fs::write(&file, &block.text).unwrap();
            ctin_exp::spec::manifest::Manifest::load(&file)
                .unwrap_or_else(|e| panic!("{at}: the manifest does not load: {e}"));
        } else {
            let text = if keys.iter().all(|k| GRID_KEYS.contains(k)) {
                block.text.clone()
            } else {
                assert!(
                    keys.iter().all(|k| config_keys.iter().any(|c| c == k)),
                    "{at}: neither a grid, a manifest nor settings: {keys:?}"
                );
                let indented: String = block.text.lines().map(|l| format!("  {l}\n")).collect();
                format!("name: fragment\nbase:\n{indented}")
            };
            std::fs::write(&file, text).unwrap();
            let grid = Grid::load(&file).unwrap_or_else(|e| panic!("{at}: {e}"));
            let (plan, _) = ctin_exp::plan::expand_listing_missing(&grid)
                .unwrap_or_else(|e| panic!("{at}: {e}"));
            assert!(!plan.runs.is_empty(), "{at}");
            if block.text.starts_with("name: mine") {
                assert_eq!(plan.runs.len(), 14, "{at}: the guide says 14 runs");
            }
        }
        checked += 1;
    }
    assert!(checked >= 5, "{checked} YAML examples");
}

/// Parses a guide command line as the shell and then `ctin-exp` would; a `run` or `plan` of a
/// grid is planned with its overrides (without running anything).
fn check_command(at: &str, line: &str) {
    let words = shlex::split(line).unwrap_or_else(|| panic!("{at}: unbalanced quotes: {line}"));
    let cli = Cli::try_parse_from(&words).unwrap_or_else(|e| panic!("{at}: `{line}`: {e}"));
    let (grid, overrides, runs) = match &cli.command {
        Command::Run {
            grid, overrides, ..
        } => (grid, overrides, true),
        Command::Plan {
            grid, overrides, ..
        } => (grid, overrides, false),
        _ => return,
    };
    let grid_file = repo().join(grid);
    let mut grid = Grid::load(&grid_file).unwrap_or_else(|e| panic!("{at}: `{line}`: {e}"));
    grid.apply_overrides(overrides)
        .unwrap_or_else(|e| panic!("{at}: `{line}`: {e}"));
    let (plan, missing) = ctin_exp::plan::expand_listing_missing(&grid)
        .unwrap_or_else(|e| panic!("{at}: `{line}`: {e}"));
    if runs {
        // A `run` example may name folders of the reader's machine, but only on its own command
        // line: every dataset it needs is given there (or is here), so it runs as written there.
        for error in &missing {
            assert_eq!(
                error.file,
                Path::new(ctin_exp::spec::grid::COMMAND_LINE),
                "{at}: `{line}` would be refused by `run`: {error}"
            );
        }
    }
    let (unused, _) = grid.unused_roots(plan.runs.iter().map(|r| &r.spec));
    assert!(unused.is_empty(), "{at}: `{line}`: unused roots {unused:?}");
}

#[test]
fn every_command_line_example_parses_and_its_grid_plans() {
    let mut checked = 0;
    for block in blocks().iter().filter(|b| b.info == "sh") {
        for (i, line) in block.text.lines().enumerate() {
            let at = format!("{}:{}", block.page, block.line + 1 + i);
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if let Some(rest) = line.strip_prefix("cargo run --release -- ") {
                check_command(&at, &format!("ctin-exp {rest}"));
            } else if line.starts_with("ctin-exp ") {
                check_command(&at, line);
            } else if line.starts_with("cargo ") {
                continue; // the set-up commands: this test suite is the second
            } else if let Some(script) = line.split_whitespace().find(|w| w.ends_with(".sh")) {
                // A crontab line: its command is a script of this repository.
                let path = repo().join(script);
                assert!(path.is_file(), "{at}: {script} does not exist");
                use std::os::unix::fs::PermissionsExt;
                let mode = std::fs::metadata(&path).unwrap().permissions().mode();
                assert!(mode & 0o111 != 0, "{at}: {script} is not executable");
            } else {
                panic!("{at}: a shell line this test cannot check: {line}");
            }
            checked += 1;
        }
    }
    assert!(checked >= 10, "{checked} command lines");
}

/// The key table, generated from the embedded defaults and the schema: each key with its
/// default, what it accepts (`spec::schema`) and the comment above it (keys that share a
/// comment repeat it).
fn key_table() -> String {
    let mut table = String::from("| key | default | accepts | meaning |\n|---|---|---|---|\n");
    let mut sections: Vec<(usize, String)> = Vec::new();
    let mut comment: Vec<String> = Vec::new();
    let mut after_key = false;
    for line in ctin_exp::spec::DEFAULTS_YAML.lines() {
        let text = line.trim_start();
        let indent = line.len() - text.len();
        if text.is_empty() {
            comment.clear();
            after_key = false;
            continue;
        }
        if let Some(note) = text.strip_prefix('#') {
            if after_key {
                comment.clear();
                after_key = false;
            }
            comment.push(note.trim().to_string());
            continue;
        }
        let (key, value) = text.split_once(':').expect("a key line");
        while sections.last().is_some_and(|(i, _)| *i >= indent) {
            sections.pop();
        }
        if value.trim().is_empty() {
            sections.push((indent, key.to_string()));
            comment.clear();
            continue;
        }
        let path: Vec<&str> = sections
            .iter()
            .map(|(_, k)| k.as_str())
            .chain([key])
            .collect();
        let meaning = comment.join(" ").replace('|', "\\|");
        let path = path.join(".");
        let accepts = ctin_exp::spec::schema::RUN_KEYS
            .iter()
            .find(|k| k.path == path)
            .map_or_else(|| "(no schema entry)".to_string(), |k| k.expected());
        table.push_str(&format!(
            "| `{path}` | `{}` | {accepts} | {meaning} |\n",
            value.trim(),
        ));
        after_key = true;
    }
    table
}

#[test]
fn the_key_table_is_the_one_generated_from_the_defaults() {
    const BEGIN: &str = "<!-- keys:begin (generated) -->\n";
    const END: &str = "<!-- keys:end -->";
    let page = repo().join("experiments/README.md");
    let text = std::fs::read_to_string(&page).unwrap();
    let start = text.find(BEGIN).expect("the begin marker") + BEGIN.len();
    let end = text.find(END).expect("the end marker");
    let table = key_table();
    assert!(table.lines().count() > 80, "every key: {table}");
    if std::env::var("CTIN_EXP_BLESS").as_deref() == Ok("1") {
        let updated = format!("{}{}{}", &text[..start], table, &text[end..]);
        std::fs::write(&page, updated).unwrap();
        return;
    }
    assert!(
        text[start..end] == table,
        "experiments/README.md's key table differs from src/spec/defaults.yaml; \
         CTIN_EXP_BLESS=1 cargo test guide:: rewrites it"
    );
}

/// The Claims section of the report of the committed TUM-VI fixture results, as `summary.md`
/// renders it (from `## Claims` up to the next section).
fn fixture_claims_section() -> String {
    let out = crate::common::render_fixture_report();
    let summary = std::fs::read_to_string(out.path().join("summary.md")).unwrap();
    let start = summary.find("## Claims\n").expect("a Claims section") + "## Claims\n".len();
    let end = start + summary[start..].find("\n## ").expect("a section after it");
    summary[start..end].trim().to_string() + "\n"
}

#[test]
fn the_claims_example_is_what_the_report_computes_from_the_fixture_results() {
    const BEGIN: &str = "<!-- claims-example:begin -->\n";
    const END: &str = "<!-- claims-example:end -->";
    let page = repo().join("reports/README.md");
    let text = std::fs::read_to_string(&page).unwrap();
    let start = text.find(BEGIN).expect("the begin marker") + BEGIN.len();
    let end = text.find(END).expect("the end marker");
    let section = fixture_claims_section();
    assert!(section.contains("| claim |"), "a claims table: {section}");
    if std::env::var("CTIN_EXP_BLESS").as_deref() == Ok("1") {
        let updated = format!("{}{}{}", &text[..start], section, &text[end..]);
        std::fs::write(&page, updated).unwrap();
        return;
    }
    assert!(
        text[start..end] == section,
        "reports/README.md's claims example differs from the report of \
         tests/fixtures/tumvi-claims; CTIN_EXP_BLESS=1 cargo test guide:: rewrites it"
    );
}

/// Runs experiments/nightly.sh for one night of `grid` with the mock executor.
fn night(dir: &Path, grid: &Path, date: &str, extra: &[&str]) -> std::process::Output {
    std::process::Command::new(repo().join("experiments/nightly.sh"))
        .args(["--executor", "mock"])
        .args(extra)
        .current_dir(dir)
        .env("CTIN_EXP", env!("CARGO_BIN_EXE_ctin-exp"))
        .env("XDG_CACHE_HOME", dir.join("cache"))
        .env("NIGHTLY_GRID", grid)
        .env("NIGHTLY_RESULTS", dir.join("results/nightly"))
        .env("NIGHTLY_REPORTS", dir.join("reports/nightly"))
        .env("NIGHTLY_DATE", date)
        .output()
        .unwrap()
}

#[test]
fn the_nightly_script_compares_with_the_night_before_and_exits_6_on_a_regression() {
    let dir = tempfile::tempdir().unwrap();
    let grid: PathBuf = write(
        dir.path(),
        "n.yaml",
        "name: n\naxes:\n  model.name: [r_resnet, r_tcn]\nseeds: [1, 2]\n",
    );
    let text = |o: &std::process::Output| {
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    };
    let first = night(dir.path(), &grid, "2026-12-01", &[]);
    assert_eq!(first.status.code(), Some(0), "{}", text(&first));
    assert!(text(&first).contains("first night"), "{}", text(&first));
    assert!(
        dir.path()
            .join("reports/nightly/2026-12-01/index.html")
            .is_file()
    );

    let second = night(dir.path(), &grid, "2026-12-02", &[]);
    assert_eq!(
        second.status.code(),
        Some(0),
        "the same results: {}",
        text(&second)
    );
    assert!(
        dir.path()
            .join("reports/nightly/2026-12-02/compare/index.html")
            .is_file()
    );

    // Tonight seed 2 has no result: the runs evaluated last night and not tonight regress.
    let third = night(dir.path(), &grid, "2026-12-03", &["seeds=1"]);
    assert_eq!(third.status.code(), Some(6), "{}", text(&third));
    assert!(
        text(&third).contains("no result in new"),
        "{}",
        text(&third)
    );
}
