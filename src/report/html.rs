//! The HTML report: a serialisable view model per page, values pre-formatted, rendered with tera
//! from templates embedded in the binary (a file of the same name in the templates directory
//! overrides the built-in one). The view model is written beside the page as `context.json`.
//!
//! Reports are deterministic: built only from committed results, sorted, with no wall-clock
//! time in the body, so the same results give identical bytes.

use super::plots;
use crate::analysis::{self, METRICS};
use crate::plan::Plan;
use crate::store::atomic::write_atomic;
use crate::store::{ResultsDir, RunRecord, RunStatus, StoreError};
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Built-in templates, in the repository's `templates/` folder and embedded at compile time.
const BUILTIN_TEMPLATES: [(&str, &str); 1] =
    [("index.html", include_str!("../../templates/index.html"))];

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("failed to aggregate results: {0}")]
    Polars(#[from] polars::prelude::PolarsError),
    #[error("failed to render template {name}: {message}")]
    Template { name: String, message: String },
    #[error("failed to draw figure {name}: {message}")]
    Figure { name: String, message: String },
    #[error("failed to read template override {}: {source}", path.display())]
    Override {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Where the report went.
#[derive(Debug, Clone)]
pub struct ReportOutput {
    pub index: PathBuf,
    pub runs_planned: usize,
    pub runs_committed: usize,
}

#[derive(Debug, Serialize)]
struct ReportContext {
    title: String,
    description: String,
    grid_file: String,
    conventions: Vec<(String, String)>,
    planned: usize,
    committed: usize,
    completed: usize,
    failed: usize,
    diverged: usize,
    timed_out: usize,
    missing: Vec<String>,
    metric_headings: Vec<String>,
    summary_groups: Vec<SummaryGroup>,
    efficiency: Vec<EfficiencyView>,
    figures: Vec<Figure>,
    runs: Vec<RunRow>,
    mock: bool,
}

#[derive(Debug, Serialize)]
struct SummaryGroup {
    group: String,
    rows: Vec<SummaryRowView>,
}

#[derive(Debug, Serialize)]
struct SummaryRowView {
    variant: String,
    cells: Vec<Cell>,
    seeds: usize,
    sequences: usize,
}

/// One row of the efficiency table: ours, and the paper's Table 3 where it has the model.
#[derive(Debug, Serialize)]
struct EfficiencyView {
    variant: String,
    params_m: String,
    gflops: String,
    inference_ms: String,
    duration_s: String,
    paper_params_m: String,
    paper_gflops: String,
    paper_inference_ms: String,
}

#[derive(Debug, Serialize)]
struct Cell {
    text: String,
    best: bool,
}

#[derive(Debug, Serialize)]
struct Figure {
    title: String,
    file: String,
    #[serde(skip)]
    svg: String,
}

#[derive(Debug, Serialize)]
struct RunRow {
    run_id: String,
    label: String,
    status: String,
    message: String,
    epochs: String,
    best_val_loss: String,
    params: String,
    train_seconds: String,
}

/// How a report is rendered.
#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    /// A directory whose templates override the built-in ones.
    pub templates_dir: Option<PathBuf>,
    /// Leave out wall-clock measurements (train and inference times): the report then depends
    /// on the results alone, so two sweeps that computed the same results give identical bytes.
    pub without_timings: bool,
}

/// Renders the report of a results directory into `out_dir`.
pub fn render_report(
    store: &ResultsDir,
    out_dir: &Path,
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let templates_dir = options.templates_dir.as_deref();
    let plan = store.read_plan()?;
    let mut records: Vec<RunRecord> = Vec::new();
    let mut missing = Vec::new();
    for run in &plan.runs {
        match store.read_result(&run.id)? {
            Some(mut record) => {
                if options.without_timings {
                    record.train_seconds = 0.0;
                    record
                        .sequences
                        .iter_mut()
                        .for_each(|s| s.inference_s = 0.0);
                }
                records.push(record)
            }
            None => missing.push(format!("{} ({})", run.label, run.id)),
        }
    }
    records.sort_by(|a, b| a.run_id.cmp(&b.run_id));

    let mut table = analysis::results_table(&records, &plan.axis_keys)?;
    let summary = analysis::summarize(&table)?;
    let mut figures = Vec::new();
    for group in ["seen", "unseen"] {
        let series = analysis::metric_by_variant(&table, "ate", group)?;
        if series.is_empty() {
            continue;
        }
        let title = format!("CDF of ATE, {group} test subjects");
        let svg =
            plots::cdf_svg(&title, "ATE (m)", &series).map_err(|message| ReportError::Figure {
                name: title.clone(),
                message,
            })?;
        figures.push(Figure {
            title,
            file: format!("ate_cdf_{group}.svg"),
            svg,
        });
    }
    figures.extend(trajectory_figures(store, &records)?);

    let context = ReportContext {
        title: format!("ctin-exp report: {}", plan.grid_name),
        description: plan.grid_description.clone(),
        grid_file: plan.grid_file.clone(),
        conventions: conventions(&plan),
        planned: plan.runs.len(),
        committed: records.len(),
        completed: records
            .iter()
            .filter(|r| r.status == RunStatus::Completed)
            .count(),
        failed: records
            .iter()
            .filter(|r| r.status == RunStatus::Failed)
            .count(),
        diverged: records
            .iter()
            .filter(|r| r.status == RunStatus::Diverged)
            .count(),
        timed_out: records
            .iter()
            .filter(|r| r.status == RunStatus::TimedOut)
            .count(),
        missing,
        metric_headings: METRICS.iter().map(|(_, h)| h.to_string()).collect(),
        summary_groups: summary_groups(&summary),
        efficiency: analysis::efficiency(&table)?
            .iter()
            .map(efficiency_view)
            .collect(),
        figures,
        runs: records.iter().map(run_row).collect(),
        mock: records.iter().any(|r| r.executor == "mock"),
    };

    let html = render_template("index.html", &context, templates_dir)?;
    std::fs::create_dir_all(out_dir)
        .map_err(crate::store::io_error(
            "create the report directory",
            out_dir,
        ))
        .map_err(ReportError::Store)?;
    for figure in &context.figures {
        write_atomic(&out_dir.join(&figure.file), figure.svg.as_bytes())?;
    }
    write_atomic(
        &out_dir.join("results.csv"),
        &analysis::csv_bytes(&mut table)?,
    )?;
    let json = serde_json::to_vec_pretty(&context).expect("the context always serialises");
    write_atomic(&out_dir.join("context.json"), &json)?;
    let index = out_dir.join("index.html");
    write_atomic(&index, html.as_bytes())?;
    Ok(ReportOutput {
        index,
        runs_planned: plan.runs.len(),
        runs_committed: records.len(),
    })
}

/// Test sequences per group drawn as trajectory overlays.
const TRAJECTORIES_PER_GROUP: usize = 2;

/// Overlays of every variant's trajectory (its lowest seed's run) on the ground truth, for the
/// first test sequences of each group. Runs without stored trajectories are left out.
fn trajectory_figures(
    store: &ResultsDir,
    records: &[RunRecord],
) -> Result<Vec<Figure>, ReportError> {
    use crate::store::SequenceTrajectory;
    use std::collections::BTreeMap;
    // variant → (seed, trajectories) of its lowest seed with trajectories.
    let mut chosen: BTreeMap<String, (u64, Vec<SequenceTrajectory>)> = BTreeMap::new();
    for record in records.iter().filter(|r| r.status == RunStatus::Completed) {
        let variant = crate::plan::variant_label(&record.axes);
        if chosen
            .get(&variant)
            .is_some_and(|(seed, _)| *seed <= record.seed)
        {
            continue;
        }
        if let Some(file) = store.read_trajectories(&record.run_id)? {
            chosen.insert(variant, (record.seed, file.sequences));
        }
    }
    let mut figures = Vec::new();
    for group in [crate::data::TestGroup::Seen, crate::data::TestGroup::Unseen] {
        let names: BTreeSet<&str> = chosen
            .values()
            .flat_map(|(_, sequences)| sequences.iter())
            .filter(|s| s.group == group)
            .map(|s| s.sequence.as_str())
            .collect();
        for (k, name) in names.into_iter().take(TRAJECTORIES_PER_GROUP).enumerate() {
            let mut truth: Option<&[[f64; 2]]> = None;
            let mut series = Vec::new();
            for (variant, (_, sequences)) in &chosen {
                if let Some(s) = sequences.iter().find(|s| s.sequence == name) {
                    truth.get_or_insert(&s.truth);
                    series.push((variant.clone(), s.predicted.clone()));
                }
            }
            let title = format!("Trajectories of {name} ({} test subject)", group.name());
            let svg = plots::trajectory_svg(&title, truth.unwrap_or_default(), &series).map_err(
                |message| ReportError::Figure {
                    name: title.clone(),
                    message,
                },
            )?;
            figures.push(Figure {
                title,
                file: format!("trajectory_{}_{}.svg", group.name(), k + 1),
                svg,
            });
        }
    }
    Ok(figures)
}

fn render_template(
    name: &str,
    context: &ReportContext,
    templates_dir: Option<&Path>,
) -> Result<String, ReportError> {
    let builtin = BUILTIN_TEMPLATES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| *s)
        .expect("a built-in template");
    let source = match templates_dir.map(|d| d.join(name)) {
        Some(path) if path.is_file() => std::fs::read_to_string(&path)
            .map_err(|source| ReportError::Override { path, source })?,
        _ => builtin.to_string(),
    };
    let mut tera = tera::Tera::default();
    // Templates named *.html are auto-escaped: every user-supplied string is HTML-escaped.
    tera.add_raw_template(name, &source)
        .map_err(|e| ReportError::Template {
            name: name.into(),
            message: error_chain(&e),
        })?;
    let context = tera::Context::from_serialize(context).map_err(|e| ReportError::Template {
        name: name.into(),
        message: error_chain(&e),
    })?;
    tera.render(name, &context)
        .map_err(|e| ReportError::Template {
            name: name.into(),
            message: error_chain(&e),
        })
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

/// The settings every reader needs to interpret the numbers, with "varies" where runs differ.
fn conventions(plan: &Plan) -> Vec<(String, String)> {
    let distinct = |f: &dyn Fn(&crate::spec::RunSpec) -> String| -> String {
        let values: BTreeSet<String> = plan.runs.iter().map(|r| f(&r.spec)).collect();
        values.into_iter().collect::<Vec<_>>().join(" | ")
    };
    vec![
        (
            "metric convention".into(),
            distinct(&|s| s.eval.convention.name().to_string()),
        ),
        (
            "T-RTE window".into(),
            distinct(&|s| {
                format!(
                    "{} s = {} frames at {} Hz; a sequence shorter than that counts its \
                     end-to-end drift × window / length",
                    s.eval.rte_seconds,
                    (s.eval.rte_seconds * s.dataset.rate_hz).round(),
                    s.dataset.rate_hz
                )
            }),
        ),
        (
            "D-RTE window".into(),
            distinct(&|s| format!("{} m of ground-truth path", s.eval.drte_metres)),
        ),
        (
            "PDE".into(),
            "final position error / ground-truth path length, in %".into(),
        ),
        (
            "orientation source".into(),
            distinct(&|s| {
                format!(
                    "train/val: {}, test: {}",
                    word(&s.preprocess.orientation_train),
                    word(&s.preprocess.orientation_test)
                )
            }),
        ),
        (
            "frame rotation".into(),
            distinct(&|s| word(&s.preprocess.frame_rotation)),
        ),
        (
            "window".into(),
            distinct(&|s| {
                format!(
                    "{} samples, train step {}, eval step {}",
                    s.preprocess.window, s.preprocess.train_step, s.preprocess.eval_step
                )
            }),
        ),
        (
            "model size preset".into(),
            distinct(&|s| word(&s.model.preset)),
        ),
        (
            "dataset".into(),
            distinct(&|s| {
                let d = &s.dataset;
                if let Some(root) = &d.root {
                    let unseen = if d.unseen_subjects.is_empty() {
                        "none".to_string()
                    } else {
                        d.unseen_subjects.join(", ")
                    };
                    return format!(
                        "{} at {root}; unseen subjects: {unseen}; split seed {}",
                        word(&d.format),
                        d.seed
                    );
                }
                format!(
                    "{}: {} subjects ({} seen), {} × {} s per subject, seed {}",
                    word(&d.format),
                    d.subjects,
                    d.seen_subjects,
                    d.sequences_per_subject,
                    d.duration_s,
                    d.seed
                )
            }),
        ),
        (
            "code version".into(),
            format!(
                "ctin-exp {} (result schema {})",
                crate::CODE_VERSION,
                crate::plan::RESULT_SCHEMA
            ),
        ),
    ]
}

/// An enum value as users write it in grids (`ground_truth`, not `GroundTruth`).
fn word<T: Serialize>(value: &T) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(text)) => text,
        Ok(other) => other.to_string(),
        Err(_) => String::new(),
    }
}

fn summary_groups(rows: &[analysis::SummaryRow]) -> Vec<SummaryGroup> {
    let groups: BTreeSet<&str> = rows.iter().map(|r| r.group.as_str()).collect();
    groups
        .into_iter()
        .map(|group| {
            let in_group: Vec<&analysis::SummaryRow> =
                rows.iter().filter(|r| r.group == group).collect();
            // The lowest mean per metric is bold; every metric here is an error (lower is better).
            let best: Vec<f64> = (0..METRICS.len())
                .map(|m| {
                    in_group
                        .iter()
                        .map(|r| r.metrics[m].0)
                        .fold(f64::INFINITY, f64::min)
                })
                .collect();
            SummaryGroup {
                group: group.to_string(),
                rows: in_group
                    .iter()
                    .map(|r| SummaryRowView {
                        variant: r.variant.clone(),
                        cells: r
                            .metrics
                            .iter()
                            .enumerate()
                            .map(|(m, &(mean, std))| Cell {
                                text: mean_std(mean, std),
                                best: in_group.len() > 1 && mean == best[m],
                            })
                            .collect(),
                        seeds: r.seeds,
                        sequences: r.sequences,
                    })
                    .collect(),
            }
        })
        .collect()
}

fn efficiency_view(row: &analysis::EfficiencyRow) -> EfficiencyView {
    let paper = analysis::PAPER_TABLE_3
        .iter()
        .find(|(model, ..)| *model == row.model);
    let or_dash = |value: Option<String>| value.unwrap_or_else(|| "–".into());
    EfficiencyView {
        variant: row.variant.clone(),
        params_m: or_dash(
            row.trainable_params
                .map(|p| format!("{:.4}", p as f64 / 1e6)),
        ),
        gflops: or_dash(
            row.flops_per_window
                .map(|f| format!("{:.4}", f as f64 / 1e9)),
        ),
        inference_ms: format!("{:.2}", row.inference_s * 1e3),
        duration_s: format!("{:.1}", row.duration_s),
        paper_params_m: or_dash(paper.map(|p| format!("{:.4}", p.1))),
        paper_gflops: or_dash(paper.map(|p| format!("{:.2}", p.2))),
        paper_inference_ms: or_dash(paper.map(|p| format!("{:.2}", p.3))),
    }
}

fn mean_std(mean: f64, std: f64) -> String {
    if std.is_finite() {
        format!("{mean:.3} ± {std:.3}")
    } else {
        format!("{mean:.3}")
    }
}

fn run_row(record: &RunRecord) -> RunRow {
    RunRow {
        run_id: record.run_id.0.clone(),
        label: record.label.clone(),
        status: record.status.name().to_string(),
        message: record.message.clone().unwrap_or_default(),
        epochs: match record.best_epoch {
            Some(best) => format!("{best} of {}", record.epochs),
            None => record.epochs.to_string(),
        },
        best_val_loss: record
            .best_val_loss
            .map(|v| format!("{v:.4}"))
            .unwrap_or_default(),
        params: record
            .trainable_params
            .map(|p| p.to_string())
            .unwrap_or_default(),
        train_seconds: format!("{:.1}", record.train_seconds),
    }
}
