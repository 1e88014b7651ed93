//! `ctin-exp status`: what a results folder holds, run by run.

use super::{AppError, results_dir};
use crate::store::RunState;
use std::io::Write;
use std::path::Path;

pub(super) fn status(results: &Path) -> Result<(), AppError> {
    let store = results_dir(results)?;
    let plan = store.read_plan()?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "grid {}: {} runs in {}",
        plan.grid_name,
        plan.runs.len(),
        results.display()
    )?;
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for run in &plan.runs {
        let (state, detail) = match store.state(&run.id)? {
            RunState::Pending => ("pending".to_string(), String::new()),
            RunState::Running => {
                let epochs = store.history_epochs(&run.id);
                let detail = match store.heartbeat_age_s(&run.id) {
                    Some(age) => format!("{epochs} epoch(s) done, heartbeat {age:.0} s ago"),
                    None => format!("{epochs} epoch(s) done"),
                };
                ("running".to_string(), detail)
            }
            RunState::Done(status) => {
                let record = store
                    .read_result(&run.id)?
                    .expect("a done run has a result");
                let detail = record.message.unwrap_or_else(|| match record.best_epoch {
                    Some(best) => format!("best epoch {best} of {}", record.epochs),
                    None => String::new(),
                });
                (status.name().to_string(), detail)
            }
        };
        writeln!(out, "  {}  {:<10} {}  {}", run.id, state, run.label, detail)?;
        *counts.entry(state).or_default() += 1;
    }
    let totals: Vec<String> = counts.iter().map(|(k, v)| format!("{v} {k}")).collect();
    writeln!(out, "{}", totals.join(", "))?;
    Ok(())
}
