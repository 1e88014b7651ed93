//! Aggregation of committed results with polars: the results table (one row per run × test
//! sequence), the summary by dataset, test group and method (mean ± std over seeds), and the
//! paper's tables computed from them.

pub mod calibration;
pub mod claims;
pub mod compare;
pub mod cross_dataset;
pub mod fidelity;
pub mod floor;
pub mod hypothesis;
pub mod improvement;
pub mod method;
pub mod paper;
pub mod stats;

use crate::spec::metrics::Metric;
use crate::store::{RunRecord, RunStatus};
use polars::prelude::*;

/// The metrics of the tables, in their column order (the one table is `spec::metrics::Metric`).
pub const METRICS: [Metric; 5] = Metric::ALL;

/// A test sequence's value of every entry of [`METRICS`], in its order (PDE in %).
pub fn metric_values(m: &crate::eval::SequenceMetrics) -> [f64; METRICS.len()] {
    METRICS.map(|metric| m.value(metric))
}

/// A text column of `frame`, by name.
pub(crate) fn text_column(frame: &DataFrame, name: &str) -> PolarsResult<StringChunked> {
    Ok(frame.column(name)?.str()?.clone())
}

/// ATE, T-RTE and D-RTE: the first entries of [`METRICS`].
pub const TRAJECTORY_ERRORS: usize = Metric::TRAJECTORY_ERRORS;

/// What a run's row is called in the tables: its [`method::MethodKey`]'s label (`CTIN loss=ivl`).
/// Runs that differ only by seed share it.
pub fn method_label(record: &RunRecord) -> String {
    method::MethodKey::of(record).label()
}

/// The dataset a run was tested on: the manifest's (or format's) name, then any `dataset.*`
/// axis values (`synthetic duration_s=30`), so that method × dataset tells every variant apart.
pub fn dataset_label(record: &RunRecord) -> String {
    let mut parts = vec![crate::data::summary::dataset_name(&record.spec.dataset)];
    for (key, value) in &record.axes {
        if let Some(knob) = key.strip_prefix("dataset.")
            && knob != "manifest"
            && knob != "format"
        {
            parts.push(format!("{knob}={value}"));
        }
    }
    parts.join(" ")
}

/// One row of the results table: a sequence of a run, or of a null model beside it.
pub(crate) struct TableRow<'a> {
    pub record: &'a RunRecord,
    pub sequence: &'a crate::store::SequenceResult,
    /// The null model whose result this is (`None`: the run's own).
    pub null: Option<crate::spec::ModelKind>,
    pub dataset: String,
    pub key: method::MethodKey,
    /// `key`'s label.
    pub method: String,
}

/// The rows of [`results_table`]: every evaluated run's sequences, then the null models' where
/// no run of the grid already is that null model. A null model scores the same beside every
/// learned run of a dataset (the split is the dataset's), so each (dataset, method) takes them
/// from the first record that has them. The claims read their methods from these rows too, so
/// both see the same ones.
pub(crate) fn table_rows(records: &[RunRecord]) -> Vec<TableRow<'_>> {
    // Runs tested on another dataset than they trained on are the cross-dataset matrix's
    // (`analysis::cross_dataset`), not the tables': those compare methods on one dataset.
    let evaluated: Vec<&RunRecord> = cross_dataset::each_evaluation_once(records)
        .into_iter()
        .filter(|r| matches!(r.status, RunStatus::Completed | RunStatus::TimedOut))
        .filter(|r| !cross_dataset::is_cross_dataset(r))
        .collect();
    let mut rows: Vec<TableRow> = Vec::new();
    let mut methods: std::collections::BTreeSet<(String, String)> = Default::default();
    let own = evaluated.iter().map(|record| {
        (
            *record,
            None,
            method::MethodKey::of(record),
            &record.sequences,
        )
    });
    let beside = evaluated.iter().flat_map(|record| {
        record.null_models.iter().map(move |null| {
            let key = method::MethodKey::null(record, null.model);
            (*record, Some(null.model), key, &null.sequences)
        })
    });
    for (record, null, key, sequences) in own.collect::<Vec<_>>().into_iter().chain(beside) {
        let (dataset, method) = (dataset_label(record), key.label());
        // A run's own rows always count; a null model's only where its method is new.
        if !methods.insert((dataset.clone(), method.clone())) && null.is_some() {
            continue;
        }
        rows.extend(sequences.iter().map(|sequence| TableRow {
            record,
            sequence,
            null,
            dataset: dataset.clone(),
            key: key.clone(),
            method: method.clone(),
        }));
    }
    rows
}

/// One row per evaluated run × test sequence (completed runs, and timed-out ones evaluated at
/// their best epoch so far, told apart by `status`), then the null models run beside them;
/// axis values as `axis:<key>` columns.
///
/// (Long: one column per field of the results table, in its order; the columns are the table's
/// schema.)
pub fn results_table(records: &[RunRecord], axis_keys: &[String]) -> PolarsResult<DataFrame> {
    let rows = table_rows(records);
    let text = |f: &dyn Fn(&TableRow) -> String| -> Vec<String> { rows.iter().map(f).collect() };
    let number = |f: &dyn Fn(&crate::store::SequenceResult) -> f64| -> Vec<f64> {
        rows.iter().map(|row| f(row.sequence)).collect()
    };
    let own = |row: &TableRow| row.null.is_none();
    let mut columns = vec![
        Column::new("run_id".into(), text(&|row| row.record.run_id.0.clone())),
        Column::new("dataset".into(), text(&|row| row.dataset.clone())),
        Column::new("method".into(), text(&|row| row.method.clone())),
        Column::new(
            "model".into(),
            text(&|row| {
                row.null
                    .unwrap_or(row.record.spec.model.name)
                    .name()
                    .to_string()
            }),
        ),
        Column::new(
            "loss".into(),
            text(&|row| match row.null {
                None => row.record.spec.loss.name().to_string(),
                Some(_) => "none".to_string(),
            }),
        ),
        Column::new(
            "status".into(),
            text(&|row| match row.null {
                None => row.record.status.name().to_string(),
                Some(_) => RunStatus::Completed.name().to_string(),
            }),
        ),
        Column::new(
            "seed".into(),
            rows.iter().map(|row| row.record.seed).collect::<Vec<u64>>(),
        ),
        Column::new(
            "group".into(),
            text(&|row| row.sequence.group.name().to_string()),
        ),
        Column::new(
            "sequence".into(),
            text(&|row| row.sequence.sequence.clone()),
        ),
        Column::new("subject".into(), text(&|row| row.sequence.subject.clone())),
        Column::new(
            "attachment".into(),
            text(&|row| row.sequence.attachment.clone()),
        ),
        Column::new(
            "convention".into(),
            text(&|row| row.record.spec.eval.convention.name().to_string()),
        ),
    ];
    // Every metric, in METRICS' order, from the one function that reads them.
    for (m, metric) in METRICS.iter().enumerate() {
        columns.push(Column::new(
            metric.column().into(),
            number(&|s| metric_values(&s.metrics)[m]),
        ));
    }
    columns.extend([
        Column::new("path_length_m".into(), number(&|s| s.metrics.path_length_m)),
        Column::new("duration_s".into(), number(&|s| s.metrics.duration_s)),
        Column::new(
            "rte_frames".into(),
            rows.iter()
                .map(|row| row.sequence.metrics.rte_frames as u64)
                .collect::<Vec<u64>>(),
        ),
        Column::new("inference_s".into(), number(&|s| s.inference_s)),
        Column::new(
            "trainable_params".into(),
            rows.iter()
                .map(|row| {
                    row.record
                        .trainable_params
                        .filter(|_| own(row))
                        .map(|p| p as u64)
                })
                .collect::<Vec<Option<u64>>>(),
        ),
        Column::new(
            "flops_per_window".into(),
            rows.iter()
                .map(|row| row.record.flops_per_window.filter(|_| own(row)))
                .collect::<Vec<Option<u64>>>(),
        ),
    ]);
    for key in axis_keys {
        // A null model has none of its learned run's settings but the dataset's and eval's.
        let values = text(&|row| {
            let shared = row.null.is_none() || method::null_model_has(key);
            match (shared, row.record.axes.get(key)) {
                (true, Some(value)) => value.clone(),
                _ if key == "model.name" => {
                    row.null.map(|m| m.name().to_string()).unwrap_or_default()
                }
                _ => String::new(),
            }
        });
        columns.push(Column::new(format!("axis:{key}").into(), values));
    }
    DataFrame::new_infer_height(columns)
}

/// One row of the summary table: one method on one dataset's test group.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub dataset: String,
    pub group: String,
    pub method: String,
    /// The model's name (`ctin`, `r_resnet`, …).
    pub model: String,
    /// (mean, std over seeds) per entry of [`METRICS`]; std is NaN with a single seed. Each
    /// seed's value is its mean over the test sequences.
    pub metrics: Vec<(f64, f64)>,
    pub seeds: usize,
    /// Test sequences of one seed (the most any seed has: every seed of a method is tested on
    /// the same split).
    pub sequences: usize,
}

/// The summary's rows by (dataset, test group), each cell's rows in summary order.
pub fn by_cell(
    summary: &[SummaryRow],
) -> std::collections::BTreeMap<(&str, &str), Vec<&SummaryRow>> {
    let mut cells: std::collections::BTreeMap<(&str, &str), Vec<&SummaryRow>> = Default::default();
    for row in summary {
        cells
            .entry((row.dataset.as_str(), row.group.as_str()))
            .or_default()
            .push(row);
    }
    cells
}

/// Mean over sequences per seed, then mean ± sample std over seeds, by dataset, test group and
/// method; sorted by those.
pub fn summarize(table: &DataFrame) -> PolarsResult<Vec<SummaryRow>> {
    if table.height() == 0 {
        return Ok(Vec::new());
    }
    let keys = [col("dataset"), col("group"), col("method")];
    let per_seed = table
        .clone()
        .lazy()
        .group_by([col("dataset"), col("group"), col("method"), col("seed")])
        .agg(
            METRICS
                .iter()
                .map(|m| col(m.column()).mean())
                .chain([col("model").first(), len().alias("sequences")])
                .collect::<Vec<_>>(),
        );
    let mut aggregations: Vec<Expr> = Vec::new();
    for m in METRICS.map(Metric::column) {
        aggregations.push(col(m).mean().alias(format!("{m}_mean")));
        aggregations.push(col(m).std(1).alias(format!("{m}_std")));
    }
    aggregations.push(col("model").first());
    aggregations.push(len().alias("seeds"));
    aggregations.push(col("sequences").max().alias("sequences_per_seed"));
    let summary = per_seed
        .group_by(keys)
        .agg(aggregations)
        .sort(
            ["dataset", "group", "method"],
            SortMultipleOptions::default(),
        )
        .collect()?;

    let text = |name: &str| text_column(&summary, name);
    let (dataset, group, method, model) = (
        text("dataset")?,
        text("group")?,
        text("method")?,
        text("model")?,
    );
    let seeds = summary.column("seeds")?.cast(&DataType::UInt64)?;
    let sequences = summary
        .column("sequences_per_seed")?
        .cast(&DataType::UInt64)?;
    let mut columns = Vec::new();
    for m in METRICS.map(Metric::column) {
        columns.push((
            summary.column(&format!("{m}_mean"))?.f64()?.clone(),
            summary.column(&format!("{m}_std"))?.f64()?.clone(),
        ));
    }
    let mut rows = Vec::with_capacity(summary.height());
    for i in 0..summary.height() {
        rows.push(SummaryRow {
            dataset: dataset.get(i).unwrap_or_default().to_string(),
            group: group.get(i).unwrap_or_default().to_string(),
            method: method.get(i).unwrap_or_default().to_string(),
            model: model.get(i).unwrap_or_default().to_string(),
            metrics: columns
                .iter()
                .map(|(mean, std)| {
                    (
                        mean.get(i).unwrap_or(f64::NAN),
                        std.get(i).unwrap_or(f64::NAN),
                    )
                })
                .collect(),
            seeds: seeds.u64()?.get(i).unwrap_or(0) as usize,
            sequences: sequences.u64()?.get(i).unwrap_or(0) as usize,
        });
    }
    Ok(rows)
}

/// Values of one metric over the test sequences (every seed) of `dataset` × `group`, per
/// method, each sorted (for CDF plots).
pub fn metric_by_method(
    table: &DataFrame,
    dataset: &str,
    group: &str,
    metric: &str,
) -> PolarsResult<Vec<(String, Vec<f64>)>> {
    if table.height() == 0 {
        return Ok(Vec::new());
    }
    let filtered = table
        .clone()
        .lazy()
        .filter(
            col("dataset")
                .eq(lit(dataset))
                .and(col("group").eq(lit(group))),
        )
        .select([col("method"), col(metric)])
        .collect()?;
    let methods = filtered.column("method")?.str()?.clone();
    let values = filtered.column(metric)?.f64()?.clone();
    let mut by_method: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for (method, value) in methods.iter().zip(values.iter()) {
        if let (Some(method), Some(value)) = (method, value) {
            by_method.entry(method.to_string()).or_default().push(value);
        }
    }
    Ok(by_method
        .into_iter()
        .map(|(method, mut values)| {
            values.sort_by(f64::total_cmp);
            (method, values)
        })
        .collect())
}

/// One row of the efficiency table (the paper's Table 3), per dataset and method.
#[derive(Debug, Clone, PartialEq)]
pub struct EfficiencyRow {
    pub dataset: String,
    pub method: String,
    /// The model's name (`ctin`, `r_resnet`, …), to find the paper's figures.
    pub model: String,
    pub trainable_params: Option<u64>,
    pub flops_per_window: Option<u64>,
    /// Mean wall time of inference per test sequence, over every sequence and seed (s).
    pub inference_s: f64,
    /// Mean duration of those test sequences (s): inference time grows with it.
    pub duration_s: f64,
    /// Mean ATE, T-RTE, D-RTE over every test sequence and seed (both test groups).
    pub errors: [f64; TRAJECTORY_ERRORS],
    pub sequences: usize,
}

/// Size, cost, measured inference time and errors per dataset and method (the null models left
/// out: they have no size or cost to report).
pub fn efficiency(table: &DataFrame) -> PolarsResult<Vec<EfficiencyRow>> {
    if table.height() == 0 {
        return Ok(Vec::new());
    }
    let not_null = crate::spec::ModelKind::NULL_MODELS
        .iter()
        .fold(lit(true), |keep, m| {
            keep.and(col("model").neq(lit(m.name())))
        });
    let summary = table
        .clone()
        .lazy()
        .filter(not_null)
        .group_by([col("dataset"), col("method")])
        .agg([
            col("model").first(),
            // The same for every run of a method: the widths are part of the method.
            col("trainable_params").max(),
            col("flops_per_window").max(),
            col("inference_s").mean(),
            col("duration_s").mean(),
            col("ate").mean(),
            col("t_rte").mean(),
            col("d_rte").mean(),
            len().alias("sequences"),
        ])
        .sort(["dataset", "method"], SortMultipleOptions::default())
        .collect()?;
    let text = |name: &str| text_column(&summary, name);
    let number =
        |name: &str| -> PolarsResult<Float64Chunked> { Ok(summary.column(name)?.f64()?.clone()) };
    let (dataset, method, model) = (text("dataset")?, text("method")?, text("model")?);
    let params = summary.column("trainable_params")?.u64()?.clone();
    let flops = summary.column("flops_per_window")?.u64()?.clone();
    let (inference, duration) = (number("inference_s")?, number("duration_s")?);
    let errors = [number("ate")?, number("t_rte")?, number("d_rte")?];
    let sequences = summary.column("sequences")?.cast(&DataType::UInt64)?;
    let sequences = sequences.u64()?;
    Ok((0..summary.height())
        .map(|i| EfficiencyRow {
            dataset: dataset.get(i).unwrap_or_default().to_string(),
            method: method.get(i).unwrap_or_default().to_string(),
            model: model.get(i).unwrap_or_default().to_string(),
            trainable_params: params.get(i),
            flops_per_window: flops.get(i),
            inference_s: inference.get(i).unwrap_or(f64::NAN),
            duration_s: duration.get(i).unwrap_or(f64::NAN),
            errors: [0, 1, 2].map(|m| errors[m].get(i).unwrap_or(f64::NAN)),
            sequences: sequences.get(i).unwrap_or(0) as usize,
        })
        .collect())
}

/// The results table as CSV bytes (written by the caller with the store's atomic write).
pub fn csv_bytes(table: &mut DataFrame) -> PolarsResult<Vec<u8>> {
    let mut bytes = Vec::new();
    CsvWriter::new(&mut bytes).finish(table)?;
    Ok(bytes)
}

/// The results table as Parquet bytes (zstd-compressed; the same table gives the same bytes).
pub fn parquet_bytes(table: &mut DataFrame) -> PolarsResult<Vec<u8>> {
    let mut bytes = Vec::new();
    ParquetWriter::new(&mut bytes)
        .with_compression(ParquetCompression::Zstd(None))
        .finish(table)?;
    Ok(bytes)
}
