//! Reports: the HTML page and Markdown summary (tera), their figures (plotters SVG), the
//! exported tables, and the comparison of two results directories.

pub mod compare;
pub mod figures;
pub mod html;
pub mod plots;
pub mod templates;

pub use html::{ReportError, ReportOptions, ReportOutput, render_report};
