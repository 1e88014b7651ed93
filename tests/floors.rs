//! The crate's floors hold: no module of `src/` imports a module of its own floor or of one
//! above (`ctin_exp::FLOORS`), so the import graph has no cycle; and a planted upward import is
//! caught.

use ctin_exp::FLOORS;
use std::path::{Path, PathBuf};

/// The floor of a top-level module, if it has one.
fn floor_of(module: &str) -> Option<usize> {
    FLOORS.iter().position(|floor| floor.contains(&module))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Every Rust file below `src` (its path relative to `src`) with its text, in path order.
fn sources(src: &Path) -> Vec<(PathBuf, String)> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.sort();
    files
        .into_iter()
        .map(|file| {
            let text = std::fs::read_to_string(&file).unwrap();
            (file.strip_prefix(src).unwrap().to_path_buf(), text)
        })
        .collect()
}

/// Every import of `src` that goes to its own floor or upward, and every module without a
/// floor, as `file:line: what`. Comments are not imports.
fn violations(src: &Path) -> Vec<String> {
    let path_use = regex::Regex::new(r"crate::([A-Za-z_][A-Za-z0-9_]*)").unwrap();
    let mut found = Vec::new();
    for (file, text) in sources(src) {
        let first = file
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = first.trim_end_matches(".rs").to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let Some(own) = floor_of(&module) else {
            found.push(format!(
                "{}: module `{module}` has no floor in FLOORS",
                file.display()
            ));
            continue;
        };
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for capture in path_use.captures_iter(code) {
                let target = &capture[1];
                if target == module {
                    continue;
                }
                match floor_of(target) {
                    Some(floor) if floor >= own => found.push(format!(
                        "{}:{}: `{module}` (floor {own}) imports `{target}` (floor {floor})",
                        file.display(),
                        n + 1
                    )),
                    _ => {}
                }
            }
        }
    }
    found
}

#[test]
fn no_module_imports_its_own_floor_or_one_above() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let found = violations(&src);
    assert!(
        found.is_empty(),
        "imports against the floors:\n{}",
        found.join("\n")
    );
}

#[test]
fn every_module_of_lib_rs_has_a_floor_and_every_floor_a_module() {
    let lib =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    let declared: Vec<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
        .collect();
    for module in &declared {
        assert!(
            floor_of(module).is_some(),
            "`{module}` has no floor in FLOORS"
        );
    }
    for module in FLOORS.iter().flat_map(|f| f.iter()) {
        assert!(
            declared.contains(module),
            "FLOORS names `{module}`, which lib.rs lacks"
        );
    }
}

#[test]
fn a_planted_upward_import_and_a_peer_import_are_caught() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    let write = |path: &str, text: &str| {
        let path = src.join(path);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    };
    write(
        "spec/mod.rs",
        "use crate::fsio::atomic;\n// crate::report in a comment is fine\n",
    );
    write("spec/grid.rs", "fn f() { crate::report::render(); }\n");
    write("data/mod.rs", "use crate::eval::metrics;\n");
    write(
        "report/mod.rs",
        "use crate::spec::Grid;\nuse crate::analysis::METRICS;\n",
    );
    write("newthing.rs", "use crate::spec::Grid;\n");
    let found = violations(src);
    assert_eq!(found.len(), 3, "{found:#?}");
    assert!(
        found[0].contains("data/mod.rs:1: `data`") && found[0].contains("`eval`"),
        "a peer: {found:#?}"
    );
    assert!(
        found[1].contains("newthing.rs: module `newthing` has no floor"),
        "{found:#?}"
    );
    assert!(
        found[2].contains("spec/grid.rs:1: `spec` (floor 1) imports `report`"),
        "{found:#?}"
    );
}

/// Every function of `src` that returns its errors as bare text (`Result<_, String>`), as
/// `file:line`: each layer has a typed error (`crate::error`). Comments are not code.
fn string_errors(src: &Path) -> Vec<String> {
    let string_error = regex::Regex::new(r"Result<.*,\s*String>").unwrap();
    let mut found = Vec::new();
    for (file, text) in sources(src) {
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or_default();
            if string_error.is_match(code) {
                found.push(format!("{}:{}", file.display(), n + 1));
            }
        }
    }
    found
}

/// Longer than this many lines, a function says why at its head (`(Long: …)` in its doc).
const LONG_FUNCTION_LINES: usize = 85;

/// Every function of `src` longer than [`LONG_FUNCTION_LINES`] without `(Long:` in the doc
/// comment above it, as `file:line: name (N lines)`. A function ends at the first line that is
/// its own indentation and `}` (rustfmt's layout).
fn long_functions_without_a_reason(src: &Path) -> Vec<String> {
    let signature =
        regex::Regex::new(r"^(\s*)(pub(\([a-z]+\))? )?(const )?(unsafe )?fn ([A-Za-z0-9_]+)")
            .unwrap();
    let mut found = Vec::new();
    for (file, text) in sources(src) {
        let lines: Vec<&str> = text.lines().collect();
        for (start, line) in lines.iter().enumerate() {
            let Some(captures) = signature.captures(line) else {
                continue;
            };
            let closing = format!("{}}}", &captures[1]);
            let Some(length) = lines[start..]
                .iter()
                .position(|l| *l == closing)
                .map(|end| end + 1)
            else {
                continue; // a declaration without a body (a trait's)
            };
            let doc = lines[..start].iter().rev().take_while(|l| {
                l.trim_start().starts_with("///") || l.trim_start().starts_with("#[")
            });
            let reasoned = doc.into_iter().any(|l| l.contains("(Long:"));
            if length > LONG_FUNCTION_LINES && !reasoned {
                found.push(format!(
                    "{}:{}: {} ({length} lines)",
                    file.display(),
                    start + 1,
                    &captures[6]
                ));
            }
        }
    }
    found
}

#[test]
fn no_function_returns_text_as_its_error() {
    let found = string_errors(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(found.is_empty(), "use the layer's typed error: {found:#?}");
}

#[test]
fn every_long_function_says_why_at_its_head() {
    let found = long_functions_without_a_reason(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(
        found.is_empty(),
        "split these, or say at their head why they are long (`/// (Long: …)`): {found:#?}"
    );
}

#[test]
fn a_planted_string_error_and_a_planted_long_function_are_caught() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    let body = |name: &str, doc: &str, lines: usize| {
        let mut text = format!("{doc}pub fn {name}() -> usize {{\n");
        for i in 0..lines {
            text.push_str(&format!("    let _x{i} = {i};\n"));
        }
        text.push_str("    0\n}\n");
        text
    };
    let text = [
        "fn parse() -> Result<u8, String> { Ok(1) }\n".to_string(),
        "// fn old() -> Result<u8, String> (a comment)\n".to_string(),
        body("short", "", 10),
        body("long", "/// Does a lot.\n", 100),
        body(
            "reasoned",
            "/// Does a lot.\n///\n/// (Long: a table of cases.)\n",
            100,
        ),
        "trait T {\n    fn declared(&self) -> usize;\n}\n".to_string(),
    ]
    .concat();
    std::fs::write(src.join("planted.rs"), text).unwrap();
    assert_eq!(string_errors(src), vec!["planted.rs:1".to_string()]);
    let long = long_functions_without_a_reason(src);
    assert_eq!(long.len(), 1, "{long:#?}");
    assert!(
        long[0].starts_with("planted.rs:") && long[0].contains(": long (103 lines)"),
        "{long:#?}"
    );
}
