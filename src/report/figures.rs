//! Which figures a report draws, from the committed results: per dataset, the paper's Fig. 2
//! (CDFs of ATE / T-RTE / D-RTE; bars of velocity MSE and PDE), its attention (Fig. 3) and
//! loss (Fig. 4) ablations where the sweep has those methods, trajectory overlays (Figs. 8–12)
//! and learning curves.

use super::ReportError;
use super::plots::{self, Panel};
use crate::analysis::calibration::CalibrationRow;
use crate::analysis::{self, METRICS, SummaryRow, TRAJECTORY_ERRORS};
use crate::spec::metrics::Metric;
use crate::store::{ResultsDir, RunRecord, RunStatus, SequenceTrajectory};
use polars::prelude::DataFrame;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// Methods drawn in one figure (the palette's colours); with more, the best by mean ATE.
pub const MAX_METHODS_PER_FIGURE: usize = 8;

/// Test sequences per group drawn as trajectory overlays.
pub const TRAJECTORIES_PER_GROUP: usize = 2;

/// The models of the attention ablation, with their names in it.
const ATTENTION_ABLATION: [(&str, &str, &str); 4] = [
    ("ctin", "CTIN", "CTIN-Atts"),
    ("ctin_conv", "CTIN-Conv", "CTIN-Conv"),
    ("r_resnet_atts", "R-ResNet-Atts", "R-ResNet-Atts"),
    ("r_resnet", "R-ResNet", "R-ResNet-Conv"),
];

#[derive(Debug, Serialize)]
pub struct Figure {
    pub title: String,
    pub file: String,
    #[serde(skip)]
    pub svg: String,
}

/// A group of figures under one heading.
#[derive(Debug, Serialize)]
pub struct FigureSection {
    pub heading: String,
    pub note: String,
    pub figures: Vec<Figure>,
}

/// What the figures need of one method.
struct Method<'a> {
    label: String,
    loss: String,
    /// Its evaluated runs, lowest seed first.
    runs: Vec<&'a RunRecord>,
}

/// Every figure section of the report, in page order.
///
/// (Long: one section per figure, in page order, each a few lines of data gathering before its
/// plot call.)
pub fn figures(
    store: &ResultsDir,
    records: &[RunRecord],
    table: &DataFrame,
    summary: &[SummaryRow],
    calibration_rows: &[CalibrationRow],
    axis_keys: &[String],
) -> Result<Vec<FigureSection>, ReportError> {
    // dataset → method label → method (runs tested on another dataset are the matrix's).
    let mut datasets: BTreeMap<String, BTreeMap<String, Method>> = BTreeMap::new();
    for record in analysis::cross_dataset::each_evaluation_once(records)
        .into_iter()
        .filter(|r| matches!(r.status, RunStatus::Completed | RunStatus::TimedOut))
        .filter(|r| !analysis::cross_dataset::is_cross_dataset(r))
    {
        let label = analysis::method_label(record);
        datasets
            .entry(analysis::dataset_label(record))
            .or_default()
            .entry(label.clone())
            .or_insert_with(|| Method {
                label,
                loss: record.spec.loss.name().to_string(),
                runs: Vec::new(),
            })
            .runs
            .push(record);
    }
    for methods in datasets.values_mut() {
        for method in methods.values_mut() {
            method.runs.sort_by_key(|r| (r.seed, r.run_id.0.clone()));
        }
    }
    let mut sections = Vec::new();
    for (dataset, methods) in &datasets {
        let rows: Vec<&SummaryRow> = summary.iter().filter(|r| &r.dataset == dataset).collect();
        let groups: BTreeSet<&str> = rows.iter().map(|r| r.group.as_str()).collect();
        let slug = slug(dataset);
        let mut main = Vec::new();
        let mut attention = Vec::new();
        let mut losses = Vec::new();
        for group in &groups {
            let in_group: Vec<&SummaryRow> =
                rows.iter().copied().filter(|r| r.group == *group).collect();
            let ranked = best_first(&in_group);
            let shown: Vec<(&SummaryRow, String)> = ranked
                .iter()
                .take(MAX_METHODS_PER_FIGURE)
                .map(|r| (*r, r.method.clone()))
                .collect();
            // An ablation of exactly the methods of the main figure would repeat it.
            let main_set: BTreeSet<&str> = shown.iter().map(|(r, _)| r.method.as_str()).collect();
            let repeats = |subset: &[(&SummaryRow, String)]| {
                subset
                    .iter()
                    .map(|(r, _)| r.method.as_str())
                    .collect::<BTreeSet<_>>()
                    == main_set
            };
            // Each error's values per method, read from the table once for all three sets.
            let errors: Vec<BTreeMap<String, Vec<f64>>> = METRICS[..TRAJECTORY_ERRORS]
                .iter()
                .map(|metric| {
                    Ok(
                        analysis::metric_by_method(table, dataset, group, metric.column())?
                            .into_iter()
                            .collect(),
                    )
                })
                .collect::<Result<_, ReportError>>()?;
            let draw = |what: &str, stem: &str, shown: &[(&SummaryRow, String)]| {
                accuracy_figures(
                    &errors,
                    shown,
                    &format!("{what}{dataset}, {group} test subjects"),
                    &format!("{slug}_{stem}{group}"),
                )
            };
            main.extend(draw("", "", &shown)?);

            let ablation: Vec<(&SummaryRow, String)> = ranked
                .iter()
                .filter_map(|r| {
                    let (_, display, renamed) =
                        ATTENTION_ABLATION.iter().find(|(m, ..)| *m == r.model)?;
                    Some((*r, attention_name(&r.method, display, renamed)))
                })
                .take(MAX_METHODS_PER_FIGURE)
                .collect();
            let models: BTreeSet<&str> = ablation.iter().map(|(r, _)| r.model.as_str()).collect();
            if models.len() >= 2 && !repeats(&ablation) {
                attention.extend(draw("attention ablation, ", "attention_", &ablation)?);
            }

            let ctin: Vec<(&SummaryRow, String)> = ranked
                .iter()
                .filter(|r| r.model == "ctin")
                .take(MAX_METHODS_PER_FIGURE)
                .map(|r| (*r, r.method.clone()))
                .collect();
            let loss_names: BTreeSet<&str> = ctin
                .iter()
                .filter_map(|(r, _)| methods.get(&r.method).map(|m| m.loss.as_str()))
                .collect();
            if loss_names.len() >= 2 && !repeats(&ctin) {
                losses.extend(draw("loss ablation (CTIN), ", "losses_", &ctin)?);
            }
        }
        sections.push(FigureSection {
            heading: format!("{dataset}: accuracy (as the paper's Fig. 2)"),
            note: format!(
                "Left: the CDF of each error over the test sequences of every seed. Right: mean over seeds of the per-seed mean, whiskers ± one standard deviation over seeds.{}",
                if rows.iter().filter(|r| r.group == *groups.first().unwrap_or(&"")).count() > MAX_METHODS_PER_FIGURE {
                    format!(" The {MAX_METHODS_PER_FIGURE} methods with the lowest mean ATE are drawn; the tables have every method.")
                } else {
                    String::new()
                }
            ),
            figures: main,
        });
        if !attention.is_empty() {
            sections.push(FigureSection {
                heading: format!("{dataset}: attention ablation (as Fig. 3)"),
                note: "CTIN-Atts is CTIN; R-ResNet-Conv is the plain RoNIN ResNet.".into(),
                figures: attention,
            });
        }
        if !losses.is_empty() {
            sections.push(FigureSection {
                heading: format!("{dataset}: loss ablation (as Fig. 4)"),
                note: "CTIN trained with each loss.".into(),
                figures: losses,
            });
        }
        // Trajectories and learning curves: the best methods of the first group, lowest seed.
        let first_group: Vec<&SummaryRow> = rows
            .iter()
            .copied()
            .filter(|r| Some(&r.group.as_str()) == groups.first())
            .collect();
        let drawn: Vec<&Method> = best_first(&first_group)
            .iter()
            .filter_map(|r| methods.get(&r.method))
            .take(MAX_METHODS_PER_FIGURE)
            .collect();
        // Black is the ground truth's colour: one method fewer than the palette has.
        let traced = &drawn[..drawn.len().min(plots::PALETTE.len() - 1)];
        let trajectories = trajectory_figures(store, traced, &slug)?;
        if !trajectories.is_empty() {
            sections.push(FigureSection {
                heading: format!("{dataset}: trajectories (as Figs. 8–12)"),
                note: "Each method's run with the lowest seed against the ground truth (black), integrated from the ground-truth start. AT: ATE, TR: T-RTE, DR: D-RTE (m); PD: PDE.".into(),
                figures: trajectories,
            });
        }
        if let Some(calibration) = calibration_figure(calibration_rows, dataset, &slug)? {
            sections.push(FigureSection {
                heading: format!("{dataset}: uncertainty calibration"),
                note: "The share of per-sample velocity errors (both axes) within k σ of the predicted σ, against the share a Gaussian has within k σ, for k from 0.1 to 3; every seed's test sequences pooled. On the dashed diagonal σ is calibrated; below it σ is too small (over-confident), above it too large.".into(),
                figures: vec![calibration],
            });
        }
        if let Some(curves) = learning_curves(store, &drawn, dataset, &slug)? {
            sections.push(FigureSection {
                heading: format!("{dataset}: learning curves"),
                note: "Training and validation loss per epoch of each method's run with the lowest seed (from its history.jsonl). Losses of different loss functions are not comparable.".into(),
                figures: vec![curves],
            });
        }
    }
    sections.extend(cross_dataset_section(records)?);
    sections.extend(robustness_sections(records, axis_keys)?);
    Ok(sections)
}

/// The cross-dataset matrix as heat maps of mean ATE, one per method; `None` without `test_on`.
fn cross_dataset_section(records: &[RunRecord]) -> Result<Option<FigureSection>, ReportError> {
    let matrices = analysis::cross_dataset::matrices(records);
    if matrices.is_empty() {
        return Ok(None);
    }
    let panels: Vec<plots::HeatPanel> = matrices
        .iter()
        .take(MAX_METHODS_PER_FIGURE)
        .map(|m| plots::HeatPanel {
            label: format!("{}: ATE (m)", m.method),
            rows: m.trained_on.clone(),
            columns: m.tested_on.clone(),
            values: m
                .cells
                .iter()
                .map(|row| row.iter().map(|c| c.as_ref().map(|c| c.ate)).collect())
                .collect(),
            marked: (0..m.trained_on.len())
                .flat_map(|r| (0..m.tested_on.len()).map(move |c| (r, c)))
                .filter(|&(r, c)| m.is_diagonal(r, c))
                .collect(),
        })
        .collect();
    let title = "Cross-dataset ATE: trained on (rows) → tested on (columns)".to_string();
    let svg = plots::heat_map_panels_svg(&title, &panels).map_err(figure_error(&title))?;
    Ok(Some(FigureSection {
        heading: "Cross-dataset generalisation".into(),
        note: "Mean ATE over every test sequence (seen and unseen pooled) and seed, per method: rows the dataset it trained on, columns the dataset it was tested on (`test_on`); framed cells are the diagonal (tested on its own dataset). One colour scale for all panels: darker is worse.".into(),
        figures: vec![Figure {
            file: "cross_dataset_matrix.svg".into(),
            title,
            svg,
        }],
    }))
}

/// One figure per `eval.perturb.*` axis and dataset: each metric's mean against the
/// perturbation, one line per method.
fn robustness_sections(
    records: &[RunRecord],
    axis_keys: &[String],
) -> Result<Vec<FigureSection>, ReportError> {
    let curves = analysis::cross_dataset::robustness_curves(records, axis_keys);
    // (key, dataset) → its curves.
    let mut figures: BTreeMap<(&str, &str), Vec<&analysis::cross_dataset::RobustnessCurve>> =
        BTreeMap::new();
    for curve in &curves {
        figures
            .entry((curve.key.as_str(), curve.dataset.as_str()))
            .or_default()
            .push(curve);
    }
    let mut sections = Vec::new();
    for ((key, dataset), curves) in figures {
        let shown = &curves[..curves.len().min(MAX_METHODS_PER_FIGURE)];
        // One panel per metric, in the tables' order and units.
        let panels: Vec<plots::Panel<Vec<(f64, f64)>>> = analysis::METRICS
            .iter()
            .enumerate()
            .map(|(m, metric)| plots::Panel {
                label: metric.heading().to_string(),
                series: shown
                    .iter()
                    .map(|c| {
                        let line = c.points.iter().map(|(x, means)| (*x, means[m])).collect();
                        (c.method.clone(), line)
                    })
                    .collect(),
            })
            .collect();
        let perturbation = key.trim_start_matches("eval.perturb.");
        let title = format!("{dataset}: errors against {perturbation}");
        let svg =
            plots::robustness_panels_svg(&title, key, &panels).map_err(figure_error(&title))?;
        sections.push(FigureSection {
            heading: format!("{dataset}: robustness to {perturbation}"),
            note: format!("Each metric (ATE, T-RTE, D-RTE, PDE, velocity MSE), its mean over every test sequence (seen and unseen pooled) and seed, per method, against `{key}`: the test IMU perturbed before the model reads it, the training data untouched (the conventions box says how)."),
            figures: vec![Figure {
                file: format!("{}_robustness_{}.svg", slug(dataset), slug(perturbation)),
                title,
                svg,
            }],
        });
    }
    Ok(sections)
}

/// The calibration curves of `dataset`'s methods that predict σ, one panel per test group (at
/// most [`MAX_METHODS_PER_FIGURE`] methods, in label order); `None` without any.
fn calibration_figure(
    rows: &[CalibrationRow],
    dataset: &str,
    slug: &str,
) -> Result<Option<Figure>, ReportError> {
    // Test group → (method, its (expected, observed) coverage points).
    type Curves = Vec<(String, Vec<(f64, f64)>)>;
    let mut groups: BTreeMap<&str, Curves> = BTreeMap::new();
    for row in rows.iter().filter(|r| r.dataset == dataset) {
        let series = groups.entry(row.group.as_str()).or_default();
        if series.len() < MAX_METHODS_PER_FIGURE {
            let points = crate::eval::uncertainty::CURVE_SIGMAS
                .iter()
                .zip(&row.calibration.curve)
                .map(|(k, observed)| (crate::eval::uncertainty::expected_coverage(*k), *observed))
                .collect();
            series.push((row.method.clone(), points));
        }
    }
    if groups.is_empty() {
        return Ok(None);
    }
    let panels: Vec<Panel<Vec<(f64, f64)>>> = groups
        .into_iter()
        .map(|(group, series)| Panel {
            label: format!("observed coverage, {group} test subjects"),
            series,
        })
        .collect();
    let title = format!("{dataset}: calibration of the predicted σ");
    let svg = plots::calibration_panels_svg(&title, &panels).map_err(figure_error(&title))?;
    Ok(Some(Figure {
        file: format!("{slug}_calibration.svg"),
        title,
        svg,
    }))
}

/// Methods sorted by mean ATE (ties by label).
fn best_first<'a>(rows: &[&'a SummaryRow]) -> Vec<&'a SummaryRow> {
    let mut ranked = rows.to_vec();
    ranked.sort_by(|a, b| {
        a.metrics[0]
            .0
            .total_cmp(&b.metrics[0].0)
            .then_with(|| a.method.cmp(&b.method))
    });
    ranked
}

/// `CTIN loss=ivl` → `CTIN-Atts loss=ivl` in the attention ablation.
fn attention_name(method: &str, display: &str, renamed: &str) -> String {
    match method.strip_prefix(display) {
        Some(rest) if rest.is_empty() || rest.starts_with(' ') => format!("{renamed}{rest}"),
        _ => method.to_string(),
    }
}

/// A file-name-safe form of a dataset label.
fn slug(text: &str) -> String {
    let mut out: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    out.truncate(60);
    out
}

fn figure_error(title: &str) -> impl Fn(plots::PlotError) -> ReportError + '_ {
    move |error| ReportError::Figure {
        name: title.to_string(),
        message: error.to_string(),
    }
}

/// The CDF panels and the bar panels of `shown` (summary row, name in the figure).
/// `errors[m]`: trajectory error `m`'s sorted values per method over the group's sequences.
fn accuracy_figures(
    errors: &[BTreeMap<String, Vec<f64>>],
    shown: &[(&SummaryRow, String)],
    what: &str,
    stem: &str,
) -> Result<Vec<Figure>, ReportError> {
    let mut panels = Vec::new();
    for (metric, values) in METRICS[..TRAJECTORY_ERRORS].iter().zip(errors) {
        panels.push(Panel {
            label: metric.heading().to_string(),
            series: shown
                .iter()
                .map(|(row, name)| {
                    (
                        name.clone(),
                        values.get(&row.method).cloned().unwrap_or_default(),
                    )
                })
                .collect(),
        });
    }
    let cdf_title = format!("CDF of the trajectory errors: {what}");
    let cdf = plots::cdf_panels_svg(&cdf_title, &panels).map_err(figure_error(&cdf_title))?;
    let bar = |metric: Metric| -> Panel<(f64, f64)> {
        Panel {
            label: metric.heading().to_string(),
            series: shown
                .iter()
                .map(|(row, name)| (name.clone(), row.metrics[metric.index()]))
                .collect(),
        }
    };
    let bars_title = format!("Velocity MSE and PDE: {what}");
    let bars = plots::bar_panels_svg(&bars_title, &[bar(Metric::VelocityMse), bar(Metric::Pde)])
        .map_err(figure_error(&bars_title))?;
    Ok(vec![
        Figure {
            title: cdf_title,
            file: format!("{stem}_cdf.svg"),
            svg: cdf,
        },
        Figure {
            title: bars_title,
            file: format!("{stem}_bars.svg"),
            svg: bars,
        },
    ])
}

/// Overlays of each method's lowest-seed trajectory on the ground truth, for the first test
/// sequences of each group. Runs without stored trajectories are left out.
fn trajectory_figures(
    store: &ResultsDir,
    methods: &[&Method],
    slug: &str,
) -> Result<Vec<Figure>, ReportError> {
    // Per method: its first run that has trajectories, and those trajectories.
    let mut chosen: Vec<(&Method, &RunRecord, Vec<SequenceTrajectory>)> = Vec::new();
    for method in methods {
        for run in &method.runs {
            if let Some(file) = store.read_trajectories(&run.run_id)? {
                chosen.push((method, run, file.sequences));
                break;
            }
        }
    }
    let mut figures = Vec::new();
    for group in [crate::data::TestGroup::Seen, crate::data::TestGroup::Unseen] {
        let names: BTreeSet<&str> = chosen
            .iter()
            .flat_map(|(_, _, sequences)| sequences.iter())
            .filter(|s| s.group == group)
            .map(|s| s.sequence.as_str())
            .collect();
        for (k, name) in names.into_iter().take(TRAJECTORIES_PER_GROUP).enumerate() {
            let mut truth: Option<&[[f64; 2]]> = None;
            let mut length: Option<(f64, f64)> = None;
            let mut series = Vec::new();
            for (method, run, sequences) in &chosen {
                let Some(trajectory) = sequences.iter().find(|s| s.sequence == name) else {
                    continue;
                };
                truth.get_or_insert(&trajectory.truth);
                let metrics = run
                    .sequences
                    .iter()
                    .find(|s| s.sequence == name)
                    .map(|s| &s.metrics);
                let annotation = match metrics {
                    Some(m) => {
                        length.get_or_insert((m.path_length_m, m.duration_s));
                        format!(
                            "{} (AT {:.2} TR {:.2} DR {:.2} PD {:.1}%)",
                            method.label,
                            m.ate,
                            m.t_rte,
                            m.d_rte,
                            m.pde * 100.0
                        )
                    }
                    None => method.label.clone(),
                };
                series.push((annotation, trajectory.predicted.clone()));
            }
            let title = match length {
                Some((metres, seconds)) => format!(
                    "{name} ({} test subject): {metres:.0} m in {seconds:.0} s",
                    group.name()
                ),
                None => format!("{name} ({} test subject)", group.name()),
            };
            let svg = plots::trajectory_svg(&title, truth.unwrap_or_default(), &series)
                .map_err(figure_error(&title))?;
            figures.push(Figure {
                title,
                file: format!("{slug}_trajectory_{}_{}.svg", group.name(), k + 1),
                svg,
            });
        }
    }
    Ok(figures)
}

/// Training and validation loss against epoch, from each method's lowest-seed history; where a
/// run logged them (`ivl_cnl`), its validation IVL and CNL terms and its learned loss weights.
fn learning_curves(
    store: &ResultsDir,
    methods: &[&Method],
    dataset: &str,
    slug: &str,
) -> Result<Option<Figure>, ReportError> {
    let mut train = Vec::new();
    let mut val = Vec::new();
    let mut terms = Vec::new();
    let mut weights = Vec::new();
    for method in methods {
        let Some(run) = method.runs.first() else {
            continue;
        };
        // A run that evaluated another run's training has its history there.
        let history = store.read_history(run.trained_in.as_ref().unwrap_or(&run.run_id))?;
        let curve = |key: &str| -> Vec<(f64, f64)> {
            history
                .iter()
                .filter_map(|line| Some((line.get("epoch")?.as_f64()?, line.get(key)?.as_f64()?)))
                .collect()
        };
        let (t, v) = (curve("train_loss"), curve("val_loss"));
        if !t.is_empty() || !v.is_empty() {
            train.push((method.label.clone(), t));
            val.push((method.label.clone(), v));
        }
        let (s_v, s_c) = (curve("s_v"), curve("s_c"));
        if !s_v.is_empty() {
            weights.push((format!("{} s_v", method.label), s_v));
            weights.push((format!("{} s_c", method.label), s_c));
            terms.push((format!("{} IVL", method.label), curve("val_ivl")));
            terms.push((format!("{} CNL", method.label), curve("val_cnl")));
        }
    }
    let mut panels = vec![
        Panel {
            label: "training loss".into(),
            series: train,
        },
        Panel {
            label: "validation loss (train.select_on)".into(),
            series: val,
        },
    ];
    if !weights.is_empty() {
        panels.push(Panel {
            label: "validation IVL and CNL (unweighted)".into(),
            series: terms,
        });
        panels.push(Panel {
            label: "learned loss weights s = log δ²".into(),
            series: weights,
        });
    }
    if panels[0].series.is_empty() {
        return Ok(None);
    }
    let title = format!("Learning curves: {dataset}");
    let svg = plots::curve_panels_svg(&title, &panels).map_err(figure_error(&title))?;
    Ok(Some(Figure {
        title,
        file: format!("{slug}_learning_curves.svg"),
        svg,
    }))
}
