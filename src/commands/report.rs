//! `ctin-exp report`: a results folder rendered into its HTML report and exports.

use super::{AppError, default_report_dir, print_report_location, results_dir};
use std::path::{Path, PathBuf};

/// Renders the report of `results` into `out` (default: `reports/<grid name>`).
pub(super) fn report(
    results: &Path,
    out: Option<PathBuf>,
    templates: PathBuf,
    without_timings: bool,
) -> Result<(), AppError> {
    let store = results_dir(results)?;
    let plan = store.read_plan()?;
    let out = out.unwrap_or_else(|| default_report_dir(&plan.grid_name));
    let options = crate::report::ReportOptions {
        templates_dir: Some(templates),
        without_timings,
        pause_between_files: None,
    };
    let output = crate::report::render_report(&store, &out, &options)?;
    print_report_location(&output)
}
