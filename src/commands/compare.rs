//! `ctin-exp compare`: two results folders side by side, regressions flagged.

use super::{AppError, results_dir};
use std::io::Write;
use std::path::Path;

/// `compare BASE NEW`: the comparison page and summary, the summary on standard output, and
/// exit code 6 on a regression.
pub(super) fn compare(
    base: &Path,
    new: &Path,
    threshold: f64,
    out: &Path,
    templates: &Path,
) -> Result<(), AppError> {
    if !(threshold.is_finite() && threshold >= 0.0) {
        return Err(AppError::Usage(format!(
            "--threshold must be a percentage of at least 0, not {threshold}"
        )));
    }
    let (base_store, new_store) = (results_dir(base)?, results_dir(new)?);
    let output = crate::report::compare::render_compare(
        &base_store,
        &new_store,
        out,
        threshold,
        Some(templates),
    )?;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", output.markdown.trim_end())?;
    writeln!(
        stdout,
        "\n{} run(s) matched; comparison written to {}",
        output.matched_runs,
        output.index.display()
    )?;
    if output.regressions > 0 {
        return Err(AppError::Regression {
            regressions: output.regressions,
            threshold_pct: threshold,
            page: output.index,
        });
    }
    Ok(())
}
