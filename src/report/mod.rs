//! Reports: the HTML page (tera), its figures (plotters SVG), and the exported tables.

pub mod html;
pub mod plots;

pub use html::{ReportOptions, ReportOutput, render_report};
