//! The HTML report of a results directory: the paper's Tables 1–3 and figures computed from the
//! committed results, the paper's own values beside them, paired comparisons, and exports (CSV,
//! Parquet, a Markdown summary). A serialisable view model, values pre-formatted, is rendered
//! with tera and written beside the page as `context.json`.
//!
//! Reports are deterministic: built only from committed results, sorted, with no wall-clock
//! time in the body, so the same results give identical bytes.

use super::figures::{self, FigureSection};
use super::templates;
use crate::analysis::claims::{self, ClaimResult, Verdict, paper_dataset};
use crate::analysis::floor::{self, FloorCheck};
use crate::analysis::improvement::{self, Improvement, MeanImprovement, Pair};
use crate::analysis::{self, METRICS, SummaryRow, TRAJECTORY_ERRORS, paper, stats};
use crate::fsio::atomic::write_atomic;
use crate::plan::Plan;
use crate::spec::spelling;
use crate::store::{ResultsDir, RunRecord, RunStatus, StoreError};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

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

impl ReportError {
    /// Rendering works on results ctin-exp wrote: a failure there is broken, not a wrong input.
    pub fn kind(&self) -> crate::error::ErrorKind {
        crate::error::ErrorKind::Broken
    }
}

impl From<crate::fsio::FileError> for ReportError {
    fn from(error: crate::fsio::FileError) -> Self {
        ReportError::Store(error.into())
    }
}

/// Where the report went.
#[derive(Debug, Clone)]
pub struct ReportOutput {
    pub index: PathBuf,
    pub runs_planned: usize,
    pub runs_committed: usize,
}

/// Other methods compared with the best one per dataset and group (the best by mean ATE).
pub const MAX_COMPARED: usize = 20;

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
    error_headings: Vec<String>,
    datasets: Vec<DatasetView>,
    accuracy: Vec<AccuracyView>,
    mean_improvements: Vec<MeanImprovementView>,
    comparisons: Vec<ComparisonView>,
    max_compared: usize,
    resamples: usize,
    efficiency: Vec<EfficiencyView>,
    /// Methods that predict σ (a loss that trains the covariance head); left out of
    /// `context.json` when there are none, as the page leaves out its section.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    calibration: Vec<CalibrationView>,
    /// The cross-dataset matrix per method (runs with `test_on`); left out when there is none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    cross_dataset: Vec<MatrixView>,
    figure_sections: Vec<FigureSection>,
    runs: Vec<RunRow>,
    /// Per results table whose runs come from more than one code version: what is mixed.
    mixed_versions: Vec<String>,
    mock: bool,
    /// Every claim instance the results hold, with its verdict (see `analysis::claims`).
    claims: Vec<ClaimView>,
    /// Verdict → instances, in the order reproduced, inconclusive, refuted.
    claim_counts: Vec<(String, usize)>,
    claims_alpha: f64,
    /// The grid's claims that no pair of methods of these results satisfies.
    unmatched_claims: Vec<String>,
    /// Where the best learned method does not beat `still` beyond the noise, and which metrics do.
    floor_warnings: Vec<String>,
}

/// One claim instance, formatted.
#[derive(Debug, Serialize)]
struct ClaimView {
    origin: String,
    claim: String,
    dataset: String,
    group: String,
    /// The two methods compared (the claimed winner first).
    methods: String,
    /// The paper's figure of the same effect, where it prints one.
    paper: String,
    /// Our effect with its 95 % interval.
    effect: String,
    p_holm: String,
    prob_improvement: String,
    verdict: String,
    /// Sequences × seeds it rests on.
    sample: String,
    hint: String,
    /// RunIds of the runs it rests on, for links to their rows.
    runs: Vec<String>,
}

/// Table 1: one dataset as the runs used it, and the paper's row where it is one of its own.
#[derive(Debug, Serialize)]
struct DatasetView {
    name: String,
    format: String,
    rate_hz: String,
    subjects: String,
    sequences: usize,
    splits: String,
    duration: String,
    attachments: String,
    ground_truth: String,
    orientation: String,
    paper: Option<PaperDatasetView>,
}

#[derive(Debug, Serialize)]
struct PaperDatasetView {
    year: u16,
    carrier: String,
    rate_hz: String,
    subjects: usize,
    sequences: usize,
    ground_truth: String,
    motion_context: String,
}

/// Table 2 for one dataset: a table per test group, then CTIN's improvements.
#[derive(Debug, Serialize)]
struct AccuracyView {
    dataset: String,
    /// Whether the paper reports this dataset (its values are then shown beside ours).
    paper: bool,
    groups: Vec<AccuracyGroupView>,
    improvement_groups: Vec<String>,
    improvements: Vec<ImprovementView>,
}

#[derive(Debug, Serialize)]
struct AccuracyGroupView {
    group: String,
    rows: Vec<MethodRowView>,
}

#[derive(Debug, Serialize)]
struct MethodRowView {
    method: String,
    /// Mean ± std over seeds per entry of `METRICS`; the lowest per column in bold.
    cells: Vec<Cell>,
    seeds: usize,
    sequences: usize,
    /// The paper's ATE, T-RTE, D-RTE for this model here (empty where it has none).
    paper: Vec<String>,
}

#[derive(Debug, Serialize)]
struct ImprovementView {
    ours: String,
    baseline: String,
    /// Per test group of `improvement_groups`: ours then the paper's, per trajectory error.
    groups: Vec<ImprovementCells>,
}

#[derive(Debug, Serialize)]
struct ImprovementCells {
    ours: Vec<String>,
    paper: Vec<String>,
}

#[derive(Debug, Serialize)]
struct MeanImprovementView {
    group: String,
    ours: String,
    baseline: String,
    datasets: usize,
    ours_pct: Vec<String>,
    paper_pct: Vec<String>,
}

/// Paired comparisons on one dataset's test group, against its best method.
#[derive(Debug, Serialize)]
struct ComparisonView {
    dataset: String,
    group: String,
    reference: String,
    rows: Vec<ComparisonRowView>,
}

#[derive(Debug, Serialize)]
struct ComparisonRowView {
    method: String,
    sequences: usize,
    seeds: String,
    /// Per trajectory error: the difference (method − reference) and its 95 % interval.
    cells: Vec<Cell>,
}

/// One row of the efficiency table: ours, and the paper's Table 3 where it has the model.
#[derive(Debug, Serialize)]
struct EfficiencyView {
    dataset: String,
    method: String,
    params_m: String,
    gflops: String,
    inference_ms: String,
    duration_s: String,
    errors: Vec<String>,
    paper_params_m: String,
    paper_gflops: String,
    paper_inference_ms: String,
    paper_errors: Vec<String>,
}

/// One method's cross-dataset matrix: test datasets across, training datasets down.
#[derive(Debug, Serialize)]
struct MatrixView {
    method: String,
    columns: Vec<String>,
    rows: Vec<MatrixRowView>,
}

#[derive(Debug, Serialize)]
struct MatrixRowView {
    trained_on: String,
    cells: Vec<MatrixCellView>,
}

/// `ATE / T-RTE` in metres (with the seeds averaged), or a dash.
#[derive(Debug, Serialize)]
struct MatrixCellView {
    text: String,
    diagonal: bool,
}

fn matrix_view(matrix: &analysis::cross_dataset::MethodMatrix) -> MatrixView {
    MatrixView {
        method: matrix.method.clone(),
        columns: matrix.tested_on.clone(),
        rows: matrix
            .trained_on
            .iter()
            .enumerate()
            .map(|(r, trained_on)| MatrixRowView {
                trained_on: trained_on.clone(),
                cells: matrix.cells[r]
                    .iter()
                    .enumerate()
                    .map(|(c, cell)| MatrixCellView {
                        text: cell.as_ref().map_or("–".into(), |cell| {
                            format!("{:.2} / {:.2} ({})", cell.ate, cell.t_rte, cell.runs)
                        }),
                        diagonal: matrix.is_diagonal(r, c),
                    })
                    .collect(),
            })
            .collect(),
    }
}

/// One method's calibration row: coverage in % per axis at 1σ, 2σ, 3σ; NEES; log-likelihood.
#[derive(Debug, Serialize)]
struct CalibrationView {
    dataset: String,
    group: String,
    method: String,
    runs: usize,
    sequences: usize,
    samples: usize,
    /// x at 1σ, 2σ, 3σ, then y at 1σ, 2σ, 3σ.
    within: Vec<String>,
    nees: String,
    log_likelihood: String,
}

#[derive(Debug, Serialize)]
struct Cell {
    text: String,
    /// Bold: the best of its column, or a difference larger than the noise.
    strong: bool,
    /// A learned method that does not beat `still` beyond the noise on this metric (marked †).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    floor: bool,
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
    code_version: String,
}

/// How a report is rendered.
#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    /// A directory whose templates override the built-in ones.
    pub templates_dir: Option<PathBuf>,
    /// Leave out wall-clock measurements (train and inference times): the report then depends
    /// on the results alone, so two sweeps that computed the same results give identical bytes.
    pub without_timings: bool,
    /// Fault injection for tests: a pause after each file written, so that two renders into
    /// one folder overlap their writes (the lock is what keeps them apart). `None` in use.
    pub pause_between_files: Option<std::time::Duration>,
}

/// The committed records of a results directory (sorted by RunId) and the planned runs that
/// have none (`label (id)`).
pub fn committed_records(
    store: &ResultsDir,
    plan: &Plan,
    without_timings: bool,
) -> Result<(Vec<RunRecord>, Vec<String>), StoreError> {
    let mut records = Vec::new();
    let mut missing = Vec::new();
    for run in &plan.runs {
        match store.read_result(&run.id)? {
            Some(mut record) => {
                if without_timings {
                    record.train_seconds = 0.0;
                    record
                        .sequences
                        .iter_mut()
                        .chain(record.null_models.iter_mut().flat_map(|n| &mut n.sequences))
                        .for_each(|s| s.inference_s = 0.0);
                }
                records.push(record)
            }
            None => missing.push(format!("{} ({})", run.label, run.id)),
        }
    }
    records.sort_by(|a, b| a.run_id.cmp(&b.run_id));
    Ok((records, missing))
}

/// Renders the report of a results directory into `out_dir`.
///
/// One report at a time per folder: the folder is locked (`flock` on the folder itself, so no
/// file is added to it) from before the results are read until the page is written. Two
/// renders into one folder (a sweep's own and a user's `report` while the sweep commits) then
/// each write a whole report of the results they read, the later one of the later results,
/// never a page of one with the figures of the other.
pub fn render_report(
    store: &ResultsDir,
    out_dir: &Path,
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let created = !out_dir.exists();
    create_dir(out_dir)?;
    let _lock = lock_folder(out_dir)?;
    let rendered = render_locked(store, out_dir, options);
    if rendered.is_err() && created {
        // Nothing partial: a folder this render made is removed again if it is still empty.
        let _ = std::fs::remove_dir(out_dir);
    }
    rendered
}

/// Holds an exclusive lock on a folder until dropped, waiting for any other holder.
fn lock_folder(folder: &Path) -> Result<std::fs::File, ReportError> {
    let handle = std::fs::File::open(folder)
        .map_err(crate::store::io_error("open the report directory", folder))?;
    handle
        .lock()
        .map_err(crate::store::io_error("lock the report directory", folder))?;
    Ok(handle)
}

/// (Long: the report's steps in order (load, tables, claims, figures, exports, pages), each a few
/// lines; the order is the commit order of its files.)
fn render_locked(
    store: &ResultsDir,
    out_dir: &Path,
    options: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let templates_dir = options.templates_dir.as_deref();
    let plan = store.read_plan()?;
    let (records, missing) = committed_records(store, &plan, options.without_timings)?;

    let mut table = analysis::results_table(&records, &plan.axis_keys)?;
    let summary = analysis::summarize(&table)?;
    // Every method's per-sequence errors, once: the comparisons, the floor and the claims all
    // resample them.
    let errors = stats::errors_by_method(&table)?;
    let comparisons = comparisons(&errors, &summary);
    let keys = analysis::method::method_keys(&records);
    let improvements = improvement::improvements(&summary, &keys);
    let means = improvement::mean_improvements(&improvements);
    let floors = floor::floor_checks(&summary, &errors, &keys);
    let judged = claims::judge(&claims::all_claims(&plan.claims), &records, &errors);
    let claims = &judged.results;
    let paper_comparable = PaperComparable::of(&records);
    let calibration_rows = analysis::calibration::calibration_rows(&records);
    let figure_sections = figures::figures(
        store,
        &records,
        &table,
        &summary,
        &calibration_rows,
        &plan.axis_keys,
    )?;
    let count = |status| records.iter().filter(|r| r.status == status).count();

    let context = ReportContext {
        title: format!("ctin-exp report: {}", plan.grid_name),
        description: plan.grid_description.clone(),
        grid_file: plan.grid_file.clone(),
        conventions: conventions(&plan, &records),
        planned: plan.runs.len(),
        committed: records.len(),
        completed: count(RunStatus::Completed),
        failed: count(RunStatus::Failed),
        diverged: count(RunStatus::Diverged),
        timed_out: count(RunStatus::TimedOut),
        missing,
        metric_headings: METRICS.iter().map(|m| m.heading().to_string()).collect(),
        error_headings: METRICS[..TRAJECTORY_ERRORS]
            .iter()
            .map(|m| m.heading().to_string())
            .collect(),
        datasets: dataset_views(&records),
        accuracy: accuracy_views(&summary, &improvements, &paper_comparable, &floors),
        mean_improvements: means
            .iter()
            .map(|m| mean_improvement_view(m, &improvements))
            .collect(),
        comparisons,
        max_compared: MAX_COMPARED,
        resamples: stats::RESAMPLES,
        efficiency: analysis::efficiency(&table)?
            .iter()
            .map(|row| efficiency_view(row, &paper_comparable))
            .collect(),
        calibration: calibration_rows.iter().map(calibration_view).collect(),
        cross_dataset: analysis::cross_dataset::matrices(&records)
            .iter()
            .map(matrix_view)
            .collect(),
        figure_sections,
        runs: records.iter().map(run_row).collect(),
        mixed_versions: mixed_versions(&records),
        mock: records.iter().any(|r| r.executor == "mock"),
        claim_counts: [Verdict::Reproduced, Verdict::Inconclusive, Verdict::Refuted]
            .iter()
            .map(|v| {
                let n = claims.iter().filter(|c| c.verdict == *v).count();
                (v.name().to_string(), n)
            })
            .collect(),
        claims: claims.iter().map(claim_view).collect(),
        claims_alpha: claims::ALPHA,
        unmatched_claims: judged.unmatched.clone(),
        floor_warnings: floors.iter().filter_map(floor_warning).collect(),
    };

    let html = templates::render("index.html", &context, templates_dir)?;
    let markdown = templates::render("summary.md", &context, templates_dir)?;
    let pause = || {
        if let Some(pause) = options.pause_between_files {
            std::thread::sleep(pause);
        }
    };
    for figure in context.figure_sections.iter().flat_map(|s| &s.figures) {
        write_atomic(&out_dir.join(&figure.file), figure.svg.as_bytes())?;
        pause();
    }
    write_atomic(
        &out_dir.join("results.csv"),
        &analysis::csv_bytes(&mut table)?,
    )?;
    write_atomic(
        &out_dir.join("results.parquet"),
        &analysis::parquet_bytes(&mut table)?,
    )?;
    pause();
    write_atomic(&out_dir.join("summary.md"), markdown.as_bytes())?;
    pause();
    let json = serde_json::to_vec_pretty(&context).expect("the context always serialises");
    write_atomic(&out_dir.join("context.json"), &json)?;
    // The page last: a reader who sees it sees every file it links to.
    let index = out_dir.join("index.html");
    write_atomic(&index, html.as_bytes())?;
    Ok(ReportOutput {
        index,
        runs_planned: plan.runs.len(),
        runs_committed: records.len(),
    })
}

/// Creates the folder a page and its files go to.
pub(crate) fn create_dir(out_dir: &Path) -> Result<(), ReportError> {
    crate::fsio::modes::create_dir_all(out_dir)
        .map_err(crate::store::io_error(
            "create the report directory",
            out_dir,
        ))
        .map_err(ReportError::Store)
}

/// Table 1 from the dataset summaries the runs recorded (the first run of each dataset: every
/// run of a dataset reads the same files, which its RunId fingerprints).
fn dataset_views(records: &[RunRecord]) -> Vec<DatasetView> {
    let mut by_dataset: BTreeMap<String, &crate::data::summary::DatasetSummary> = BTreeMap::new();
    for record in records {
        if let Some(summary) = &record.dataset {
            by_dataset
                .entry(analysis::dataset_label(record))
                .or_insert(summary);
        }
    }
    by_dataset
        .into_iter()
        .map(|(label, d)| DatasetView {
            paper: paper::table_1_row(&d.name).map(|p| PaperDatasetView {
                year: p.year,
                carrier: p.carrier.into(),
                rate_hz: format!("{:.0}", p.rate_hz),
                subjects: p.subjects,
                sequences: p.sequences,
                ground_truth: p.ground_truth.into(),
                motion_context: p.motion_context.into(),
            }),
            name: label,
            format: d.format.clone(),
            rate_hz: format!("{:.1}", d.rate_hz),
            subjects: format!("{} ({} unseen)", d.subjects, d.unseen_subjects),
            sequences: d.sequences(),
            splits: format!(
                "{} / {} / {} seen + {} unseen",
                d.train_sequences, d.val_sequences, d.test_seen_sequences, d.test_unseen_sequences
            ),
            duration: format!("{:.1} min", d.duration_s / 60.0),
            attachments: d.attachments.join(", "),
            ground_truth: d.ground_truth.clone(),
            orientation: format!(
                "train/val: {}, test: {}",
                spelling(&d.orientation_train),
                spelling(&d.orientation_test)
            ),
        })
        .collect()
}

/// A claim instance as the Claims table shows it.
fn claim_view(c: &ClaimResult) -> ClaimView {
    let signed = |x: f64| {
        if x.is_finite() {
            format!("{x:+.1} %")
        } else {
            "–".into()
        }
    };
    ClaimView {
        origin: c.origin.name().to_string(),
        claim: c.words.clone(),
        dataset: c.dataset.clone(),
        group: c.group.clone(),
        methods: format!("{} vs {}", c.better, c.than),
        paper: c.paper_pct.map(signed).unwrap_or_default(),
        effect: c.effect_text(),
        p_holm: if c.p_holm.is_finite() {
            format!("{:.3}", c.p_holm)
        } else {
            "–".into()
        },
        prob_improvement: if c.prob_improvement.is_finite() {
            format!("{:.0} %", c.prob_improvement * 100.0)
        } else {
            "–".into()
        },
        verdict: c.verdict.name().to_string(),
        sample: format!("{} × {} / {}", c.sequences, c.better_seeds, c.than_seeds),
        hint: c.hint.clone(),
        runs: c.runs.clone(),
    }
}

/// The warning of a dataset × group where the best learned method does not beat `still`.
fn floor_warning(f: &FloorCheck) -> Option<String> {
    if f.untestable {
        return Some(format!(
            "{}, {}: {} paired test sequence(s) and a single seed on a side: nothing can tell a \
             learned model from {} (no motion) here; more test sequences would.",
            f.dataset, f.group, f.sequences, f.still
        ));
    }
    if f.undiscriminating.is_empty() {
        return None;
    }
    let names = |metrics: &[usize]| -> String {
        metrics
            .iter()
            .map(|&m| METRICS[m].heading())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let which = if f.discriminating.is_empty() {
        "no metric of this report does".to_string()
    } else {
        format!("{} do", names(&f.discriminating))
    };
    Some(format!(
        "{}, {}: the best learned method does not beat {} (no motion) beyond the noise on {}: \
         there these metrics do not tell a model that learned the walk from one that learned \
         nothing; {which}.",
        f.dataset,
        f.group,
        f.still,
        names(&f.undiscriminating)
    ))
}

fn pct(value: f64) -> String {
    if value.is_finite() {
        format!("{value:.2} %")
    } else {
        "–".into()
    }
}

/// Which (dataset, method) rows may stand beside the paper's metres: those of the paper's
/// datasets whose every run used the paper's metric convention (RoNIN's evaluation code, our
/// `ronin`). Percentages are ratios of errors in one convention, so they compare in either.
struct PaperComparable {
    /// (dataset label, method label) → the conventions its runs used.
    conventions: BTreeMap<(String, String), BTreeSet<crate::eval::MetricConvention>>,
}

impl PaperComparable {
    fn of(records: &[RunRecord]) -> Self {
        let mut conventions: BTreeMap<_, BTreeSet<_>> = BTreeMap::new();
        for record in records {
            conventions
                .entry((
                    analysis::dataset_label(record),
                    analysis::method_label(record),
                ))
                .or_default()
                .insert(record.spec.eval.convention);
        }
        PaperComparable { conventions }
    }

    /// True where `method`'s errors on `dataset` are in the paper's convention.
    fn metres(&self, dataset: &str, method: &str) -> bool {
        self.conventions
            .get(&(dataset.to_string(), method.to_string()))
            .is_some_and(|c| c.len() == 1 && c.contains(&crate::analysis::paper::PAPER_CONVENTION))
    }
}

/// (Long: builds the accuracy section's tables row by row; each column's formatting sits beside
/// its value.)
fn accuracy_views(
    summary: &[SummaryRow],
    improvements: &[Improvement],
    comparable: &PaperComparable,
    floors: &[FloorCheck],
) -> Vec<AccuracyView> {
    let datasets: BTreeSet<&str> = summary.iter().map(|r| r.dataset.as_str()).collect();
    datasets
        .into_iter()
        .map(|dataset| {
            let paper_name = paper_dataset(dataset);
            let rows: Vec<&SummaryRow> = summary.iter().filter(|r| r.dataset == dataset).collect();
            let groups: BTreeSet<&str> = rows.iter().map(|r| r.group.as_str()).collect();
            let group_views = groups
                .iter()
                .map(|group| {
                    let in_group: Vec<&SummaryRow> =
                        rows.iter().copied().filter(|r| r.group == *group).collect();
                    // The lowest mean per metric is bold; every metric is an error.
                    let best: Vec<f64> = (0..METRICS.len())
                        .map(|m| {
                            in_group
                                .iter()
                                .map(|r| r.metrics[m].0)
                                .fold(f64::INFINITY, f64::min)
                        })
                        .collect();
                    let floor = floors
                        .iter()
                        .find(|f| f.dataset == dataset && f.group == *group);
                    let below = |method: &str, m: usize| {
                        floor.is_some_and(|f| f.not_below.contains(&(method.to_string(), m)))
                    };
                    AccuracyGroupView {
                        group: group.to_string(),
                        rows: in_group
                            .iter()
                            .map(|r| MethodRowView {
                                method: r.method.clone(),
                                cells: r
                                    .metrics
                                    .iter()
                                    .enumerate()
                                    .map(|(m, &(mean, std))| Cell {
                                        text: mean_std(mean, std),
                                        strong: in_group.len() > 1 && mean == best[m],
                                        floor: below(&r.method, m),
                                    })
                                    .collect(),
                                seeds: r.seeds,
                                sequences: r.sequences,
                                paper: paper_name
                                    .filter(|_| comparable.metres(dataset, &r.method))
                                    .and_then(|d| {
                                        (0..TRAJECTORY_ERRORS)
                                            .map(|m| paper::table_2_value(d, group, m, &r.model))
                                            .collect::<Option<Vec<f64>>>()
                                    })
                                    .map(|v| v.iter().map(|x| format!("{x:.2}")).collect())
                                    .unwrap_or_default(),
                            })
                            .collect(),
                    }
                })
                .collect();
            let mine: Vec<&Improvement> = improvements
                .iter()
                .filter(|i| i.dataset == dataset)
                .collect();
            let pairs: BTreeSet<&Pair> = mine.iter().map(|i| &i.pair).collect();
            let improvement_groups: Vec<String> = groups.iter().map(|g| g.to_string()).collect();
            let improvements = pairs
                .into_iter()
                .map(|pair| ImprovementView {
                    ours: pair.ours.clone(),
                    baseline: pair.baseline.clone(),
                    groups: groups
                        .iter()
                        .map(|group| {
                            let found = mine.iter().find(|i| &i.pair == pair && i.group == *group);
                            let paper_pct = |m: usize| {
                                found?;
                                paper::table_2_improvement(
                                    paper_name?,
                                    group,
                                    m,
                                    pair.paper_baseline()?,
                                )
                            };
                            ImprovementCells {
                                ours: (0..TRAJECTORY_ERRORS)
                                    .map(|m| pct(found.map_or(f64::NAN, |i| i.pct[m])))
                                    .collect(),
                                paper: (0..TRAJECTORY_ERRORS)
                                    .map(|m| pct(paper_pct(m).unwrap_or(f64::NAN)))
                                    .collect(),
                            }
                        })
                        .collect(),
                })
                .collect();
            AccuracyView {
                dataset: dataset.to_string(),
                paper: paper_name.is_some(),
                groups: group_views,
                improvement_groups,
                improvements,
            }
        })
        .collect()
}

/// The paper's mean improvement of CTIN over `baseline` in `group`: its printed headline for
/// ATE; for T-RTE and D-RTE (not printed) the mean of its printed per-dataset percentages.
fn paper_mean_improvement(group: &str, baseline: &str, metric: usize) -> Option<f64> {
    let column = paper::RONIN_VARIANTS.iter().position(|m| *m == baseline)?;
    if metric == 0 {
        return paper::MEAN_ATE_IMPROVEMENT
            .iter()
            .find(|(g, _)| *g == group)
            .map(|(_, v)| v[column]);
    }
    let values: Vec<f64> = paper::TABLE_2
        .iter()
        .filter(|r| r.group == group && r.metric == metric)
        .map(|r| r.improvement_pct[column])
        .collect();
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// A mean improvement row; the paper's means stand beside it only where every dataset averaged
/// is one of the paper's (a TUM-VI sweep's mean is not the paper's headline's kind).
fn mean_improvement_view(
    mean: &MeanImprovement,
    improvements: &[Improvement],
) -> MeanImprovementView {
    let all_paper_datasets = improvements
        .iter()
        .filter(|i| i.pair == mean.pair && i.group == mean.group)
        .all(|i| paper_dataset(&i.dataset).is_some());
    MeanImprovementView {
        group: mean.group.clone(),
        ours: mean.pair.ours.clone(),
        baseline: mean.pair.baseline.clone(),
        datasets: mean.datasets,
        ours_pct: mean.pct.iter().map(|&p| pct(p)).collect(),
        paper_pct: (0..TRAJECTORY_ERRORS)
            .map(|m| {
                let paper = mean
                    .pair
                    .paper_baseline()
                    .filter(|_| all_paper_datasets)
                    .and_then(|baseline| paper_mean_improvement(&mean.group, baseline, m));
                pct(paper.unwrap_or(f64::NAN))
            })
            .collect(),
    }
}

/// A signed difference with its interval, e.g. `+0.123 [+0.050, +0.201]`.
fn difference_cell(difference: Option<stats::Difference>) -> Cell {
    match difference {
        Some(d) => Cell {
            text: format!("{:+.3} [{:+.3}, {:+.3}]", d.difference, d.low, d.high),
            strong: d.is_clear(),
            floor: false,
        },
        None => Cell {
            text: "too few sequences and seeds".into(),
            strong: false,
            floor: false,
        },
    }
}

/// Each dataset × group's best method (lowest mean ATE) against the next [`MAX_COMPARED`].
fn comparisons(errors: &stats::MethodErrors, summary: &[SummaryRow]) -> Vec<ComparisonView> {
    let cells = analysis::by_cell(summary);
    let mut views = Vec::new();
    for ((dataset, group), mut rows) in cells {
        if rows.len() < 2 {
            continue;
        }
        rows.sort_by(|a, b| {
            a.metrics[0]
                .0
                .total_cmp(&b.metrics[0].0)
                .then_with(|| a.method.cmp(&b.method))
        });
        let key = |method: &str| (dataset.to_string(), group.to_string(), method.to_string());
        let reference = &errors[&key(&rows[0].method)];
        let compared: Vec<(String, stats::Comparison)> = rows[1..rows.len().min(MAX_COMPARED + 1)]
            .par_iter()
            .map(|row| {
                let label = format!("{dataset}|{group}|{}|{}", rows[0].method, row.method);
                let comparison = stats::compare(reference, &errors[&key(&row.method)], &label);
                (row.method.clone(), comparison)
            })
            .collect();
        views.push(ComparisonView {
            dataset: dataset.into(),
            group: group.into(),
            reference: rows[0].method.clone(),
            rows: compared
                .into_iter()
                .map(|(method, c)| ComparisonRowView {
                    method,
                    sequences: c.sequences,
                    seeds: format!("{} / {}", c.other_seeds, c.reference_seeds),
                    cells: c.errors.into_iter().map(difference_cell).collect(),
                })
                .collect(),
        });
    }
    views
}

/// The settings every reader needs to interpret the numbers, with "varies" where runs differ.
///
/// (Long: one row per convention, in the box's order: a flat list a reader can check line by line
/// against the page.)
fn conventions(plan: &Plan, records: &[RunRecord]) -> Vec<(String, String)> {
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
                    spelling(&s.preprocess.orientation_train),
                    spelling(&s.preprocess.orientation_test)
                )
            }),
        ),
        (
            "frame rotation".into(),
            distinct(&|s| spelling(&s.preprocess.frame_rotation)),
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
            distinct(&|s| spelling(&s.model.preset)),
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
                        spelling(&d.format),
                        d.seed
                    );
                }
                format!(
                    "{}: {} subjects ({} seen), {} × {} s per subject, seed {}",
                    spelling(&d.format),
                    d.subjects,
                    d.seen_subjects,
                    d.sequences_per_subject,
                    d.duration_s,
                    d.seed
                )
            }),
        ),
        ("RTE window in frames".into(), {
            let frames: BTreeSet<usize> = records
                .iter()
                .flat_map(|r| r.sequences.iter().map(|s| s.metrics.rte_frames))
                .collect();
            let frames: Vec<String> = frames.iter().map(|f| f.to_string()).collect();
            if frames.is_empty() {
                "no sequence evaluated yet".into()
            } else {
                format!("{} (at the test sequences' own rates)", frames.join(" | "))
            }
        }),
        ("data fingerprint".into(), {
            let prints: BTreeSet<String> = plan
                .runs
                .iter()
                .map(|r| match &r.data_fingerprint {
                    Some(print) => print.clone(),
                    None => format!("synthetic, generator seed {}", r.spec.dataset.seed),
                })
                .collect();
            prints.into_iter().collect::<Vec<_>>().join(" | ")
        }),
        (
            "paper's columns".into(),
            format!(
                "the paper's metres come from RoNIN's evaluation code, whose ATE and RTE \
                 average over coordinates (convention `{}`): they are shown only beside rows of \
                 the paper's datasets evaluated in that convention, and its Table 3 times and \
                 errors only beside the CTIN dataset's",
                crate::analysis::paper::PAPER_CONVENTION.name()
            ),
        ),
        (
            "loss and selection".into(),
            distinct(&crate::analysis::fidelity::loss_and_selection),
        ),
        (
            "ground truth seen at test".into(),
            distinct(&crate::analysis::fidelity::ground_truth_seen),
        ),
        ("departures from the paper".into(), {
            let runs = plan.runs.len();
            let specs: Vec<&crate::spec::RunSpec> = plan.runs.iter().map(|r| &r.spec).collect();
            let departures = crate::analysis::fidelity::departures_of_runs(&specs);
            if departures.is_empty() {
                "none: every run follows the paper as far as the paper says".into()
            } else {
                departures
                    .iter()
                    .map(|(d, n)| format!("{d} ({n} of {runs} runs)"))
                    .collect::<Vec<_>>()
                    .join("; ")
            }
        }),
        (
            "null models".into(),
            if records.iter().any(|r| !r.null_models.is_empty()) {
                "`still` (no motion) and `mean_velocity` (the training split's mean velocity, \
                 integrated) are run beside every learned run, on its test sequences; they are \
                 rows of our tables, not of the paper's"
                    .into()
            } else {
                "none run beside these results (written before ctin-exp ran them, or no learned \
                 run)"
                    .into()
            },
        ),
        (
            "claims".into(),
            format!(
                "the paper's (wherever the sweep has the methods they name; on the paper's \
                 datasets in Table 2's direction) and the grid's; effect (other − winner) / \
                 other with a 95 % two-level bootstrap interval ({} draws); two-sided Wilcoxon \
                 signed-rank test (exact up to {} differences, ties at their mean ranks; the \
                 normal approximation above), Holm-corrected over the report's claims at α = {}; \
                 refuted by the interval alone",
                stats::RESAMPLES,
                crate::analysis::hypothesis::EXACT_MAX_N,
                claims::ALPHA
            ),
        ),
    ]
    .into_iter()
    .chain(
        records
            .iter()
            .flat_map(|r| &r.sequences)
            .any(|s| s.calibration.is_some())
            .then(|| {
                (
                    "uncertainty".into(),
                    "σ per axis and sample from the covariance head (diagonal Σ), overlapping \
                     windows' log σ averaged; coverage at kσ = share of per-sample velocity \
                     errors within k σ (a Gaussian: 68.3 / 95.4 / 99.7 %); NEES = mean eᵀΣ⁻¹e \
                     (ideal 2); log-likelihood = mean per-sample log N(e; 0, Σ) in nats; only \
                     runs whose loss trains the head (cnl, ivl_cnl)"
                        .into(),
                )
            }),
    )
    .chain(plan.runs.iter().any(|r| r.spec.test_on.is_some()).then(|| {
        (
            "test datasets".into(),
            distinct(&|s| match &s.test_on {
                Some(test) => format!(
                    "{} tested on {} (its test splits, split seed {})",
                    crate::data::summary::dataset_name(&s.dataset),
                    test.manifest,
                    test.dataset.seed
                ),
                None => format!(
                    "{} tested on its own test splits",
                    crate::data::summary::dataset_name(&s.dataset)
                ),
            }),
        )
    }))
    .chain(
        plan.runs
            .iter()
            .any(|r| !r.spec.eval.perturb.is_none())
            .then(|| {
                (
                    "test IMU perturbation".into(),
                    distinct(&|s| {
                        let p = &s.eval.perturb;
                        format!(
                            "gyro bias {} rad/s, acc bias {} m/s², gyro noise σ {} rad/s, acc \
                             noise σ {} m/s², dropped {} (held at the last sample)",
                            p.gyro_bias_rad_s,
                            p.acc_bias_m_s2,
                            p.gyro_noise_rad_s,
                            p.acc_noise_m_s2,
                            p.dropped_share
                        )
                    }) + "; added to the test sequences' device-frame IMU only, before the frame \
                          rotation, the orientations and ground truth as recorded",
                )
            }),
    )
    .chain(records.iter().any(|r| r.trained_in.is_some()).then(|| {
        (
            "shared trainings".into(),
            "runs that differ only in evaluation keys (eval.*, test_on, \
                     preprocess.orientation_test, preprocess.eval_step) evaluate one training's \
                     model; their results name the run that trained it (trained_in)"
                .into(),
        )
    }))
    .chain({
        let warm = records
            .iter()
            .filter(|r| r.spec.train.init_from.is_some())
            .count();
        (warm > 0).then(|| {
            (
                "warm starts".into(),
                format!(
                    "{warm} run(s) start from another run's best weights (train.init_from; \
                     their config names the parent's training id): a fresh Adam (moments from zero), \
                     their own learning-rate schedule and early stopping; their epochs and \
                     training time count the fine-tuning only, not the parent's"
                ),
            )
        })
    })
    .chain([("code version".into(), {
        let versions: BTreeSet<String> = records.iter().map(RunRecord::code_label).collect();
        format!(
            "results by ctin-exp {}; report by ctin-exp {} (code {}; result schema {})",
            if versions.is_empty() {
                "–".to_string()
            } else {
                versions.into_iter().collect::<Vec<_>>().join(", ")
            },
            crate::CODE_VERSION,
            &crate::CODE_FINGERPRINT[..8],
            crate::plan::RESULT_SCHEMA
        )
    })])
    .collect()
}

/// An efficiency row. The paper's Table 3 was measured on its own dataset: its parameters and
/// FLOPs (properties of the model) stand beside every row of the same model, its GPU time and
/// errors only beside rows of the CTIN dataset in the paper's convention.
fn efficiency_view(row: &analysis::EfficiencyRow, comparable: &PaperComparable) -> EfficiencyView {
    let paper = paper::table_3_row(&row.model);
    let same_data = paper_dataset(&row.dataset) == Some(paper::TABLE_3_DATASET)
        && comparable.metres(&row.dataset, &row.method);
    let measured = paper.filter(|_| same_data);
    let or_dash = |value: Option<String>| value.unwrap_or_else(|| "–".into());
    EfficiencyView {
        dataset: row.dataset.clone(),
        method: row.method.clone(),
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
        errors: row.errors.iter().map(|e| format!("{e:.3}")).collect(),
        paper_params_m: or_dash(paper.map(|p| format!("{:.4}", p.params_m))),
        paper_gflops: or_dash(paper.map(|p| format!("{:.2}", p.gflops))),
        paper_inference_ms: or_dash(measured.map(|p| format!("{:.2}", p.inference_ms))),
        paper_errors: match measured {
            Some(p) => p.errors.iter().map(|e| format!("{e:.2}")).collect(),
            None => vec!["–".into(); TRAJECTORY_ERRORS],
        },
    }
}

fn calibration_view(row: &analysis::calibration::CalibrationRow) -> CalibrationView {
    let c = &row.calibration;
    CalibrationView {
        dataset: row.dataset.clone(),
        group: row.group.clone(),
        method: row.method.clone(),
        runs: row.runs,
        sequences: row.sequences,
        samples: c.samples,
        within: c
            .within_sigma
            .iter()
            .flatten()
            .map(|share| format!("{:.1}", share * 100.0))
            .collect(),
        nees: format!("{:.2}", c.nees),
        log_likelihood: format!("{:.2}", c.log_likelihood),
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
        code_version: record.code_label(),
    }
}

/// One line per results table (dataset) whose evaluated runs were made by more than one code
/// (product fingerprint): each code's version and run count.
fn mixed_versions(records: &[RunRecord]) -> Vec<String> {
    let mut by_dataset: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let evaluated = records
        .iter()
        .filter(|r| matches!(r.status, RunStatus::Completed | RunStatus::TimedOut));
    for record in evaluated {
        *by_dataset
            .entry(analysis::dataset_label(record))
            .or_default()
            .entry(record.code_label())
            .or_default() += 1;
    }
    by_dataset
        .into_iter()
        .filter(|(_, versions)| versions.len() > 1)
        .map(|(dataset, versions)| {
            let counts: Vec<String> = versions
                .iter()
                .map(|(version, runs)| format!("{version}: {runs} run(s)"))
                .collect();
            format!("{dataset}: {}", counts.join(", "))
        })
        .collect()
}
