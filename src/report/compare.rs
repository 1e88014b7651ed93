//! The page and Markdown summary of `ctin-exp compare BASE NEW`.

use super::html::committed_records;
use super::{ReportError, templates};
use crate::analysis::compare::{self, ClaimDelta, Comparison};
use crate::analysis::{METRICS, TRAJECTORY_ERRORS};
use crate::fsio::atomic::write_atomic;
use crate::store::ResultsDir;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Serialize)]
struct CompareContext {
    title: String,
    base: String,
    new: String,
    base_grid: String,
    new_grid: String,
    threshold_pct: String,
    regressions: usize,
    metric_headings: Vec<String>,
    error_headings: Vec<String>,
    runs: Vec<RunView>,
    methods: Vec<MethodView>,
    only_base: usize,
    only_new: usize,
    /// Every claim instance of either side, the changed verdicts first.
    claims: Vec<ClaimDeltaView>,
    claims_changed: usize,
}

#[derive(Debug, Serialize)]
struct ClaimDeltaView {
    claim: String,
    dataset: String,
    group: String,
    methods: String,
    base: String,
    new: String,
    /// `base → new` verdicts.
    base_verdict: String,
    new_verdict: String,
    changed: bool,
    regression: bool,
}

#[derive(Debug, Serialize)]
struct RunView {
    key: String,
    base_status: String,
    new_status: String,
    /// Per metric: `base → new (±x %)`.
    cells: Vec<String>,
    regression: String,
}

#[derive(Debug, Serialize)]
struct MethodView {
    dataset: String,
    group: String,
    method: String,
    sequences: usize,
    seeds: String,
    /// Per trajectory error: `new − base [95 % CI]`.
    cells: Vec<String>,
    regression: String,
}

/// What `compare` wrote and found.
#[derive(Debug, Clone)]
pub struct CompareOutput {
    pub index: PathBuf,
    pub markdown: String,
    pub regressions: usize,
    pub matched_runs: usize,
}

/// Compares two results directories and writes `index.html` and `summary.md` into `out_dir`.
pub fn render_compare(
    base: &ResultsDir,
    new: &ResultsDir,
    out_dir: &Path,
    threshold_pct: f64,
    templates_dir: Option<&Path>,
) -> Result<CompareOutput, ReportError> {
    let (base_plan, new_plan) = (base.read_plan()?, new.read_plan()?);
    let (base_records, _) = committed_records(base, &base_plan, false)?;
    let (new_records, _) = committed_records(new, &new_plan, false)?;
    let mut axis_keys = base_plan.axis_keys.clone();
    for key in &new_plan.axis_keys {
        if !axis_keys.contains(key) {
            axis_keys.push(key.clone());
        }
    }
    // Runs planned but without a result count as missing on their side.
    let mut grid_claims = base_plan.claims.clone();
    for claim in &new_plan.claims {
        if !grid_claims.contains(claim) {
            grid_claims.push(claim.clone());
        }
    }
    let claims = crate::analysis::claims::all_claims(&grid_claims);
    let comparison = compare::compare(
        &base_records,
        &new_records,
        &axis_keys,
        &claims,
        threshold_pct,
    )?;
    let context = context(base, new, &base_plan, &new_plan, &comparison);
    let html = templates::render("compare.html", &context, templates_dir)?;
    let markdown = templates::render("compare.md", &context, templates_dir)?;
    super::html::create_dir(out_dir)?;
    write_atomic(&out_dir.join("summary.md"), markdown.as_bytes())?;
    let index = out_dir.join("index.html");
    write_atomic(&index, html.as_bytes())?;
    Ok(CompareOutput {
        index,
        markdown,
        regressions: comparison.regressions(),
        matched_runs: comparison
            .runs
            .iter()
            .filter(|r| r.base_status.is_some() && r.new_status.is_some())
            .count(),
    })
}

fn number(value: f64) -> String {
    if value.is_finite() {
        format!("{value:.3}")
    } else {
        "–".into()
    }
}

/// (Long: the comparison page's view model, field by field.)
fn context(
    base: &ResultsDir,
    new: &ResultsDir,
    base_plan: &crate::plan::Plan,
    new_plan: &crate::plan::Plan,
    comparison: &Comparison,
) -> CompareContext {
    let status =
        |s: Option<crate::store::RunStatus>| s.map_or("no result".to_string(), |s| s.name().into());
    CompareContext {
        title: format!(
            "ctin-exp comparison: {} → {}",
            base_plan.grid_name, new_plan.grid_name
        ),
        base: base.root().display().to_string(),
        new: new.root().display().to_string(),
        base_grid: base_plan.grid_file.clone(),
        new_grid: new_plan.grid_file.clone(),
        threshold_pct: format!("{}", comparison.threshold_pct),
        regressions: comparison.regressions(),
        metric_headings: METRICS.iter().map(|m| m.heading().to_string()).collect(),
        error_headings: METRICS[..TRAJECTORY_ERRORS]
            .iter()
            .map(|m| m.heading().to_string())
            .collect(),
        only_base: comparison
            .runs
            .iter()
            .filter(|r| r.base_status.is_some() && r.new_status.is_none())
            .count(),
        only_new: comparison
            .runs
            .iter()
            .filter(|r| r.base_status.is_none() && r.new_status.is_some())
            .count(),
        runs: comparison
            .runs
            .iter()
            .map(|r| RunView {
                key: r.key.clone(),
                base_status: status(r.base_status),
                new_status: status(r.new_status),
                cells: (0..METRICS.len())
                    .map(|m| {
                        let side = |v: &Option<Vec<f64>>| {
                            v.as_ref().map_or("–".into(), |v| number(v[m]))
                        };
                        match r.change_pct(m) {
                            Some(change) => {
                                format!("{} → {} ({change:+.1} %)", side(&r.base), side(&r.new))
                            }
                            None => format!("{} → {}", side(&r.base), side(&r.new)),
                        }
                    })
                    .collect(),
                regression: r.regressions.join("; "),
            })
            .collect(),
        methods: comparison
            .methods
            .iter()
            .map(|m| MethodView {
                dataset: m.dataset.clone(),
                group: m.group.clone(),
                method: m.method.clone(),
                sequences: m.comparison.sequences,
                seeds: format!(
                    "{} / {}",
                    m.comparison.reference_seeds, m.comparison.other_seeds
                ),
                cells: m
                    .comparison
                    .errors
                    .iter()
                    .map(|d| match d {
                        Some(d) => format!(
                            "{} → {} ({:+.3} [{:+.3}, {:+.3}])",
                            number(d.reference_mean),
                            number(d.other_mean),
                            d.difference,
                            d.low,
                            d.high
                        ),
                        None => "too few sequences and seeds".into(),
                    })
                    .collect(),
                regression: m.regressions.join("; "),
            })
            .collect(),
        claims_changed: comparison.claims.iter().filter(|c| c.changed()).count(),
        claims: comparison.claims.iter().map(claim_delta_view).collect(),
    }
}

fn claim_delta_view(delta: &ClaimDelta) -> ClaimDeltaView {
    let either = delta
        .base
        .as_ref()
        .or(delta.new.as_ref())
        .expect("a delta has a side");
    let effect = |c: &Option<crate::analysis::claims::ClaimResult>| {
        c.as_ref().map_or("not judged".into(), |c| c.effect_text())
    };
    let verdict = |v: Option<crate::analysis::claims::Verdict>| {
        v.map_or("not judged".to_string(), |v| v.name().to_string())
    };
    ClaimDeltaView {
        claim: either.words.clone(),
        dataset: either.dataset.clone(),
        group: either.group.clone(),
        methods: format!("{} vs {}", either.better, either.than),
        base: effect(&delta.base),
        new: effect(&delta.new),
        base_verdict: verdict(delta.base_verdict()),
        new_verdict: verdict(delta.new_verdict()),
        changed: delta.changed(),
        regression: delta.is_regression(),
    }
}
