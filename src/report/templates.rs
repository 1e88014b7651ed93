//! The report's templates: built into the binary from the repository's `templates/` folder; a
//! file of the same name in the templates directory a user names overrides the built-in one.
//! Templates named `*.html` are auto-escaped by tera (every user-supplied string is
//! HTML-escaped); Markdown templates escape table cells with the `md` filter.

use super::ReportError;
use serde::Serialize;
use std::path::Path;

/// Built-in templates, by name.
const BUILTIN: [(&str, &str); 4] = [
    ("index.html", include_str!("../../templates/index.html")),
    ("summary.md", include_str!("../../templates/summary.md")),
    ("compare.html", include_str!("../../templates/compare.html")),
    ("compare.md", include_str!("../../templates/compare.md")),
];

/// Renders template `name` (the override in `templates_dir` if there is one) with `context`.
pub fn render(
    name: &str,
    context: &impl Serialize,
    templates_dir: Option<&Path>,
) -> Result<String, ReportError> {
    let builtin = BUILTIN
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| *s)
        .expect("a built-in template");
    let source = match templates_dir.map(|d| d.join(name)) {
        Some(path) if path.is_file() => std::fs::read_to_string(&path)
            .map_err(|source| ReportError::Override { path, source })?,
        _ => builtin.to_string(),
    };
    let failed = |e: tera::Error| ReportError::Template {
        name: name.into(),
        message: error_chain(&e),
    };
    let mut tera = tera::Tera::default();
    tera.register_filter("md", markdown_cell);
    tera.add_raw_template(name, &source).map_err(failed)?;
    let context = tera::Context::from_serialize(context).map_err(failed)?;
    tera.render(name, &context).map_err(failed)
}

/// `md` filter: a value made safe for one cell of a Markdown table (pipes, backslashes,
/// emphasis and HTML characters escaped; line breaks become spaces).
fn markdown_cell(
    value: &tera::Value,
    _: &std::collections::HashMap<String, tera::Value>,
) -> tera::Result<tera::Value> {
    let text = match value {
        tera::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '|' | '\\' | '*' | '_' | '`' | '[' | ']' | '<' | '>' | '#' => {
                out.push('\\');
                out.push(c);
            }
            '\n' | '\r' => out.push(' '),
            _ => out.push(c),
        }
    }
    Ok(tera::Value::String(out))
}

fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(e) = source {
        text.push_str(": ");
        text.push_str(&e.to_string());
        source = e.source();
    }
    text
}
