//! Aggregation of committed results with polars: the results table (one row per run × test
//! sequence) and the summary by variant and test group, mean ± std over seeds.

use crate::store::{RunRecord, RunStatus};
use polars::prelude::*;
use std::collections::BTreeSet;

/// Metric columns, in report order: (column, heading).
pub const METRICS: [(&str, &str); 5] = [
    ("ate", "ATE (m)"),
    ("t_rte", "T-RTE (m)"),
    ("d_rte", "D-RTE (m)"),
    ("pde", "PDE (%)"),
    ("velocity_mse", "vel. MSE"),
];

/// One row per evaluated run × test sequence (completed runs, and timed-out ones evaluated at
/// their best epoch so far, told apart by `status`); axis values as `axis:<key>` columns.
pub fn results_table(records: &[RunRecord], axis_keys: &[String]) -> PolarsResult<DataFrame> {
    let rows: Vec<(&RunRecord, &crate::store::SequenceResult)> = records
        .iter()
        .filter(|r| matches!(r.status, RunStatus::Completed | RunStatus::TimedOut))
        .flat_map(|r| r.sequences.iter().map(move |s| (r, s)))
        .collect();
    let text = |f: &dyn Fn(&RunRecord, &crate::store::SequenceResult) -> String| -> Vec<String> {
        rows.iter().map(|(r, s)| f(r, s)).collect()
    };
    let number = |f: &dyn Fn(&crate::store::SequenceResult) -> f64| -> Vec<f64> {
        rows.iter().map(|(_, s)| f(s)).collect()
    };
    let mut columns = vec![
        Column::new("run_id".into(), text(&|r, _| r.run_id.0.clone())),
        Column::new(
            "variant".into(),
            text(&|r, _| crate::plan::variant_label(&r.axes)),
        ),
        Column::new(
            "model".into(),
            text(&|r, _| r.spec.model.name.name().to_string()),
        ),
        Column::new("loss".into(), text(&|r, _| r.spec.loss.name().to_string())),
        Column::new("status".into(), text(&|r, _| r.status.name().to_string())),
        Column::new(
            "seed".into(),
            rows.iter().map(|(r, _)| r.seed).collect::<Vec<u64>>(),
        ),
        Column::new("group".into(), text(&|_, s| s.group.name().to_string())),
        Column::new("sequence".into(), text(&|_, s| s.sequence.clone())),
        Column::new("subject".into(), text(&|_, s| s.subject.clone())),
        Column::new("attachment".into(), text(&|_, s| s.attachment.clone())),
        Column::new(
            "convention".into(),
            text(&|r, _| r.spec.eval.convention.name().to_string()),
        ),
        Column::new("ate".into(), number(&|s| s.metrics.ate)),
        Column::new("t_rte".into(), number(&|s| s.metrics.t_rte)),
        Column::new("d_rte".into(), number(&|s| s.metrics.d_rte)),
        Column::new("pde".into(), number(&|s| s.metrics.pde * 100.0)),
        Column::new("velocity_mse".into(), number(&|s| s.metrics.velocity_mse)),
        Column::new("path_length_m".into(), number(&|s| s.metrics.path_length_m)),
        Column::new("duration_s".into(), number(&|s| s.metrics.duration_s)),
        Column::new(
            "rte_frames".into(),
            rows.iter()
                .map(|(_, s)| s.metrics.rte_frames as u64)
                .collect::<Vec<u64>>(),
        ),
        Column::new("inference_s".into(), number(&|s| s.inference_s)),
        Column::new(
            "trainable_params".into(),
            rows.iter()
                .map(|(r, _)| r.trainable_params.map(|p| p as u64))
                .collect::<Vec<Option<u64>>>(),
        ),
        Column::new(
            "flops_per_window".into(),
            rows.iter()
                .map(|(r, _)| r.flops_per_window)
                .collect::<Vec<Option<u64>>>(),
        ),
    ];
    for key in axis_keys {
        let values = text(&|r, _| r.axes.get(key).cloned().unwrap_or_default());
        columns.push(Column::new(format!("axis:{key}").into(), values));
    }
    DataFrame::new_infer_height(columns)
}

/// One row of the summary table.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub variant: String,
    pub group: String,
    /// (mean, std over seeds) per entry of [`METRICS`]; std is NaN with a single seed.
    pub metrics: Vec<(f64, f64)>,
    pub seeds: usize,
    pub sequences: usize,
}

/// Mean over sequences per seed, then mean ± sample std over seeds, by variant and test group.
pub fn summarize(table: &DataFrame) -> PolarsResult<Vec<SummaryRow>> {
    if table.height() == 0 {
        return Ok(Vec::new());
    }
    let keys = [col("variant"), col("group")];
    let per_seed = table
        .clone()
        .lazy()
        .group_by([col("variant"), col("group"), col("seed")])
        .agg(
            METRICS
                .iter()
                .map(|(m, _)| col(*m).mean())
                .chain([len().alias("sequences")])
                .collect::<Vec<_>>(),
        );
    let mut aggregations: Vec<Expr> = Vec::new();
    for (m, _) in METRICS {
        aggregations.push(col(m).mean().alias(format!("{m}_mean")));
        aggregations.push(col(m).std(1).alias(format!("{m}_std")));
    }
    aggregations.push(len().alias("seeds"));
    aggregations.push(col("sequences").sum().alias("sequences_total"));
    let summary = per_seed
        .group_by(keys)
        .agg(aggregations)
        .sort(["variant", "group"], SortMultipleOptions::default())
        .collect()?;

    let variant = summary.column("variant")?.str()?.clone();
    let group = summary.column("group")?.str()?.clone();
    let seeds = summary.column("seeds")?.cast(&DataType::UInt64)?;
    let sequences = summary.column("sequences_total")?.cast(&DataType::UInt64)?;
    let mut rows = Vec::with_capacity(summary.height());
    for i in 0..summary.height() {
        let mut metrics = Vec::new();
        for (m, _) in METRICS {
            let mean = summary
                .column(&format!("{m}_mean"))?
                .f64()?
                .get(i)
                .unwrap_or(f64::NAN);
            let std = summary
                .column(&format!("{m}_std"))?
                .f64()?
                .get(i)
                .unwrap_or(f64::NAN);
            metrics.push((mean, std));
        }
        rows.push(SummaryRow {
            variant: variant.get(i).unwrap_or_default().to_string(),
            group: group.get(i).unwrap_or_default().to_string(),
            metrics,
            seeds: seeds.u64()?.get(i).unwrap_or(0) as usize,
            sequences: sequences.u64()?.get(i).unwrap_or(0) as usize,
        });
    }
    Ok(rows)
}

/// Values of one metric per variant for one test group, sorted (for CDF plots).
pub fn metric_by_variant(
    table: &DataFrame,
    metric: &str,
    group: &str,
) -> PolarsResult<Vec<(String, Vec<f64>)>> {
    if table.height() == 0 {
        return Ok(Vec::new());
    }
    let filtered = table
        .clone()
        .lazy()
        .filter(col("group").eq(lit(group)))
        .select([col("variant"), col(metric)])
        .collect()?;
    let variants = filtered.column("variant")?.str()?.clone();
    let values = filtered.column(metric)?.f64()?.clone();
    let names: BTreeSet<String> = variants.iter().flatten().map(str::to_string).collect();
    let mut out = Vec::new();
    for name in names {
        let mut series: Vec<f64> = variants
            .iter()
            .zip(values.iter())
            .filter(|(v, _)| *v == Some(name.as_str()))
            .filter_map(|(_, x)| x)
            .collect();
        series.sort_by(f64::total_cmp);
        out.push((name, series));
    }
    Ok(out)
}

/// One row of the efficiency table (the paper's Table 3), per variant.
#[derive(Debug, Clone, PartialEq)]
pub struct EfficiencyRow {
    pub variant: String,
    /// The model's name (`ctin`, `r_resnet`, …), to find the paper's figures.
    pub model: String,
    pub trainable_params: Option<u64>,
    pub flops_per_window: Option<u64>,
    /// Mean wall time of inference per test sequence, over every sequence and seed (s).
    pub inference_s: f64,
    /// Mean duration of those test sequences (s): inference time grows with it.
    pub duration_s: f64,
    pub sequences: usize,
}

/// Size, cost and measured inference time per variant, over completed runs.
pub fn efficiency(table: &DataFrame) -> PolarsResult<Vec<EfficiencyRow>> {
    if table.height() == 0 {
        return Ok(Vec::new());
    }
    let summary = table
        .clone()
        .lazy()
        .group_by([col("variant")])
        .agg([
            col("model").first(),
            // The same for every run of a variant: the widths are part of the variant.
            col("trainable_params").max(),
            col("flops_per_window").max(),
            col("inference_s").mean(),
            col("duration_s").mean(),
            len().alias("sequences"),
        ])
        .sort(["variant"], SortMultipleOptions::default())
        .collect()?;
    let variant = summary.column("variant")?.str()?.clone();
    let model = summary.column("model")?.str()?.clone();
    let params = summary.column("trainable_params")?.u64()?.clone();
    let flops = summary.column("flops_per_window")?.u64()?.clone();
    let inference = summary.column("inference_s")?.f64()?.clone();
    let duration = summary.column("duration_s")?.f64()?.clone();
    let sequences = summary.column("sequences")?.cast(&DataType::UInt64)?;
    let sequences = sequences.u64()?;
    Ok((0..summary.height())
        .map(|i| EfficiencyRow {
            variant: variant.get(i).unwrap_or_default().to_string(),
            model: model.get(i).unwrap_or_default().to_string(),
            trainable_params: params.get(i),
            flops_per_window: flops.get(i),
            inference_s: inference.get(i).unwrap_or(f64::NAN),
            duration_s: duration.get(i).unwrap_or(f64::NAN),
            sequences: sequences.get(i).unwrap_or(0) as usize,
        })
        .collect())
}

/// The paper's Table 3 (CTIN dataset, RTX 2080Ti): (model, parameters in millions, GFLOPs as the
/// paper counts them, mean inference time per test sequence in ms).
pub const PAPER_TABLE_3: [(&str, f64, f64, f64); 4] = [
    ("ctin", 0.5571, 7.27, 65.96),
    ("r_lstm", 0.2058, 7.17, 704.23),
    ("r_tcn", 2.0321, 33.17, 19.05),
    ("r_resnet", 4.6349, 9.16, 75.89),
];

/// The results table as CSV bytes (written by the caller with the store's atomic write).
pub fn csv_bytes(table: &mut DataFrame) -> PolarsResult<Vec<u8>> {
    let mut bytes = Vec::new();
    CsvWriter::new(&mut bytes).finish(table)?;
    Ok(bytes)
}
