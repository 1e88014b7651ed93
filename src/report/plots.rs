//! Figures as SVG text, one function per chart, a fixed palette, text drawn from embedded font
//! bytes (no system font libraries).

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::sync::Once;

/// Okabe–Ito: distinguishable with the common colour-vision deficiencies.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A font that fails to register would make every label panic later; fail loudly here.
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font is invalid"));
    });
}

/// A figure plotters could not draw (its backend's error, as text: plotters' error type is
/// generic over the backend).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct PlotError(String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(error: DrawingAreaErrorKind<E>) -> Self {
        PlotError(error.to_string())
    }
}

/// One panel's data: its axis label and one series per method.
pub struct Panel<T> {
    pub label: String,
    pub series: Vec<(String, T)>,
}

fn style_mesh<'a, DB: DrawingBackend + 'a, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(RGBColor(215, 215, 215))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(PlotError::from)
}

fn legend<'a, DB: DrawingBackend + 'a, X: Ranged, Y: Ranged>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    position: SeriesLabelPosition,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(PlotError::from)
}

/// Draws one method's line in `color`; `labelled` also puts it in the legend.
fn draw_line<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    name: &str,
    labelled: bool,
) -> Result<(), PlotError> {
    let series = chart.draw_series(LineSeries::new(points, color.stroke_width(2)))?;
    if labelled {
        series.label(name).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
        });
    }
    Ok(())
}

/// A white SVG with `count` panels of `panel_width` × `height` pixels side by side under
/// `title`; `draw(p, area)` fills panel `p`.
fn panels_svg(
    title: &str,
    panel_width: u32,
    height: u32,
    count: usize,
    mut draw: impl FnMut(
        usize,
        &DrawingArea<SVGBackend, plotters::coord::Shift>,
    ) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    register_fonts();
    let mut svg = String::new();
    {
        let width = panel_width * count.max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        for (p, area) in root.split_evenly((1, count.max(1))).iter().enumerate() {
            draw(p, area)?;
        }
        root.present()?;
    }
    Ok(svg)
}

/// Empirical CDFs, one panel per metric (values sorted ascending): step lines, x = the metric,
/// y = the fraction of test sequences with an error at most x. The legend is in the last panel.
pub fn cdf_panels_svg(title: &str, panels: &[Panel<Vec<f64>>]) -> Result<String, PlotError> {
    panels_svg(title, 420, 400, panels.len(), |p, area| {
        let panel = &panels[p];
        let x_max = panel
            .series
            .iter()
            .flat_map(|(_, v)| v.iter().copied())
            .filter(|x| x.is_finite())
            .fold(0.0_f64, f64::max)
            .max(1e-6)
            * 1.05;
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, 0.0..1.0)?;
        style_mesh(&mut chart, &panel.label, "fraction of sequences")?;
        for (i, (name, values)) in panel.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let n = values.len() as f64;
            let mut points = vec![(0.0, 0.0)];
            for (k, &x) in values.iter().enumerate().filter(|(_, x)| x.is_finite()) {
                points.push((x, k as f64 / n));
                points.push((x, (k + 1) as f64 / n));
            }
            if let Some(&(last_x, _)) = points.last() {
                points.push((x_max.max(last_x), 1.0));
            }
            draw_line(&mut chart, points, color, name, p + 1 == panels.len())?;
        }
        if p + 1 == panels.len() {
            legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        Ok(())
    })
}

/// Calibration curves, one panel per test group: the share of velocity errors within k σ
/// against the share a Gaussian has there (`eval::uncertainty`), one line per method, over the
/// dashed diagonal of a calibrated σ. Below it, σ is too small; above, too large.
pub fn calibration_panels_svg(
    title: &str,
    panels: &[Panel<Vec<(f64, f64)>>],
) -> Result<String, PlotError> {
    panels_svg(title, 420, 420, panels.len(), |p, area| {
        let panel = &panels[p];
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
        style_mesh(&mut chart, "expected coverage", &panel.label)?;
        let grey = RGBColor(150, 150, 150);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, 0.0), (1.0, 1.0)],
                6,
                4,
                grey.stroke_width(1),
            ))?
            .label("calibrated")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
        for (i, (name, points)) in panel.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let mut line = vec![(0.0, 0.0)];
            line.extend(
                points
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite()),
            );
            draw_line(&mut chart, line, color, name, true)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    })
}

/// Horizontal bars of a mean per method with a ±std whisker (where there is one), one panel per
/// quantity; method names label the bars of the first panel.
///
/// (Long: one chart's layout and drawing in plotters' builder style; each call configures one part
/// of the chart.)
pub fn bar_panels_svg(title: &str, panels: &[Panel<(f64, f64)>]) -> Result<String, PlotError> {
    register_fonts();
    let rows = panels.first().map_or(0, |p| p.series.len()).max(1);
    let longest = panels.first().map_or(0, |p| {
        p.series
            .iter()
            .map(|(n, _)| n.chars().count())
            .max()
            .unwrap_or(0)
    });
    // About 7 pixels per character of a 13-pixel label, within reason.
    let name_area = (longest as u32 * 7 + 12).clamp(60, 320);
    let height = (90 + 28 * rows as u32).max(220);
    let mut svg = String::new();
    {
        let width = name_area + 380 * panels.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        let (names, rest) = root.split_horizontally(name_area);
        let areas = rest.split_evenly((1, panels.len().max(1)));
        for (p, (panel, area)) in panels.iter().zip(&areas).enumerate() {
            let x_max = panel
                .series
                .iter()
                .map(|(_, (mean, std))| mean + if std.is_finite() { *std } else { 0.0 })
                .filter(|x| x.is_finite())
                .fold(0.0_f64, f64::max)
                .max(1e-9)
                * 1.1;
            let mut chart = ChartBuilder::on(area)
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(if p == 0 { 0 } else { 10 })
                .build_cartesian_2d(0.0..x_max, -0.5..rows as f64 - 0.5)?;
            chart
                .configure_mesh()
                .x_desc(panel.label.as_str())
                .disable_y_mesh()
                .y_labels(0)
                .light_line_style(RGBColor(242, 242, 242))
                .bold_line_style(RGBColor(215, 215, 215))
                .label_style(("sans-serif", 13))
                .draw()?;
            for (i, (_, (mean, std))) in panel.series.iter().enumerate() {
                let color = PALETTE[i % PALETTE.len()];
                let y = (rows - 1 - i) as f64;
                if !mean.is_finite() {
                    continue;
                }
                chart.draw_series([Rectangle::new(
                    [(0.0, y - 0.35), (*mean, y + 0.35)],
                    color.filled(),
                )])?;
                if std.is_finite() && *std > 0.0 {
                    let (lo, hi) = ((mean - std).max(0.0), mean + std);
                    let whisker = vec![
                        PathElement::new(vec![(lo, y), (hi, y)], BLACK.stroke_width(1)),
                        PathElement::new(
                            vec![(lo, y - 0.15), (lo, y + 0.15)],
                            BLACK.stroke_width(1),
                        ),
                        PathElement::new(
                            vec![(hi, y - 0.15), (hi, y + 0.15)],
                            BLACK.stroke_width(1),
                        ),
                    ];
                    chart.draw_series(whisker)?;
                }
            }
            if p == 0 {
                // The names, right-aligned beside the first panel's bars.
                let plot_top = 10; // the chart's margin
                let plot_height = (area.dim_in_pixel().1 as i32 - 10 - 40 - plot_top).max(1);
                for (i, (name, _)) in panel.series.iter().enumerate() {
                    let y = plot_top + ((i as f64 + 0.5) * plot_height as f64 / rows as f64) as i32;
                    names.draw(&Text::new(
                        name.clone(),
                        (name_area as i32 - 6, y),
                        ("sans-serif", 13)
                            .into_font()
                            .color(&BLACK)
                            .pos(Pos::new(HPos::Right, VPos::Center)),
                    ))?;
                }
            }
        }
        root.present()?;
    }
    Ok(svg)
}

/// Learning curves: one panel per quantity (e.g. training and validation loss), loss against
/// epoch, one line per method, each panel with its legend.
pub fn curve_panels_svg(
    title: &str,
    panels: &[Panel<Vec<(f64, f64)>>],
) -> Result<String, PlotError> {
    line_panels_svg(title, "epoch", Some(1.0), panels)
}

/// Robustness curves: one panel per metric, the metric against the perturbation `x_desc`, one
/// line (with its points marked) per method.
pub fn robustness_panels_svg(
    title: &str,
    x_desc: &str,
    panels: &[Panel<Vec<(f64, f64)>>],
) -> Result<String, PlotError> {
    line_panels_svg(title, x_desc, None, panels)
}

/// Lines against x, one panel per quantity, each panel with its legend; x runs from `x_from`
/// (else the smallest x) to the largest.
fn line_panels_svg(
    title: &str,
    x_desc: &str,
    x_from: Option<f64>,
    panels: &[Panel<Vec<(f64, f64)>>],
) -> Result<String, PlotError> {
    panels_svg(title, 520, 400, panels.len(), |p, area| {
        let panel = &panels[p];
        let points = || {
            panel
                .series
                .iter()
                .flat_map(|(_, v)| v.iter().copied())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
        };
        let x0 = x_from.unwrap_or_else(|| points().map(|(x, _)| x).fold(f64::MAX, f64::min));
        let x0 = if x0 == f64::MAX { 0.0 } else { x0 };
        let x1 = points().map(|(x, _)| x).fold(x0 + 1e-9, f64::max);
        let (mut y0, mut y1) = points().fold((f64::MAX, f64::MIN), |(lo, hi), (_, y)| {
            (lo.min(y), hi.max(y))
        });
        if y0 > y1 {
            (y0, y1) = (0.0, 1.0);
        }
        let pad = 0.05 * (y1 - y0).max(1e-9);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        style_mesh(&mut chart, x_desc, &panel.label)?;
        for (i, (name, values)) in panel.series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let line: Vec<(f64, f64)> = values
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            if x_from.is_none() {
                chart.draw_series(line.iter().map(|&xy| Circle::new(xy, 3, color.filled())))?;
            }
            // Every panel has its legend: the panels' series differ (a run's loss weights are
            // drawn beside the methods' losses), so one legend could not name them all.
            draw_line(&mut chart, line, color, name, true)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// One panel of a heat map: a value per (row, column), `None` where there is none.
pub struct HeatPanel {
    pub label: String,
    pub rows: Vec<String>,
    pub columns: Vec<String>,
    pub values: Vec<Vec<Option<f64>>>,
    /// Cells drawn with a black frame (the cross-dataset matrix's diagonal).
    pub marked: Vec<(usize, usize)>,
}

/// Heat maps side by side, one per panel, on one colour scale (white to the palette's blue,
/// the largest value darkest), each cell with its value written in it.
pub fn heat_map_panels_svg(title: &str, panels: &[HeatPanel]) -> Result<String, PlotError> {
    let all = || {
        panels
            .iter()
            .flat_map(|p| p.values.iter().flatten().flatten().copied())
            .filter(|v| v.is_finite())
    };
    let (low, high) = all().fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let span = if high > low { high - low } else { 1.0 };
    let columns = panels
        .iter()
        .map(|p| p.columns.len())
        .max()
        .unwrap_or(1)
        .max(1);
    let rows = panels
        .iter()
        .map(|p| p.rows.len())
        .max()
        .unwrap_or(1)
        .max(1);
    let (cell_w, cell_h, left, top) = (110i32, 44i32, 130i32, 70i32);
    let width = (left + cell_w * columns as i32 + 20) as u32;
    let height = (top + cell_h * rows as i32 + 30) as u32;
    panels_svg(title, width, height, panels.len(), |p, area| {
        let panel = &panels[p];
        let text = |size| ("sans-serif", size).into_font().color(&BLACK);
        area.draw(&Text::new(panel.label.clone(), (left, 30), text(14)))?;
        for (c, column) in panel.columns.iter().enumerate() {
            let x = left + cell_w * c as i32 + cell_w / 2;
            let style = text(12).pos(Pos::new(HPos::Center, VPos::Bottom));
            area.draw(&Text::new(format!("→ {column}"), (x, top - 6), style))?;
        }
        for (r, row) in panel.rows.iter().enumerate() {
            let y = top + cell_h * r as i32 + cell_h / 2;
            let style = text(12).pos(Pos::new(HPos::Right, VPos::Center));
            area.draw(&Text::new(row.clone(), (left - 8, y), style))?;
            for c in 0..panel.columns.len() {
                let (x0, y0) = (left + cell_w * c as i32, top + cell_h * r as i32);
                let corners = [(x0, y0), (x0 + cell_w - 2, y0 + cell_h - 2)];
                let value = panel.values[r][c].filter(|v| v.is_finite());
                let fill = match value {
                    Some(v) => {
                        let t = (v - low) / span;
                        let blend = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * t) as u8;
                        RGBColor(blend(240, 0), blend(246, 84), blend(252, 147))
                    }
                    None => RGBColor(250, 250, 250),
                };
                area.draw(&Rectangle::new(corners, fill.filled()))?;
                if panel.marked.contains(&(r, c)) {
                    area.draw(&Rectangle::new(corners, BLACK.stroke_width(2)))?;
                }
                let label = value.map_or("–".to_string(), |v| format!("{v:.2}"));
                let ink = if value.is_some_and(|v| (v - low) / span > 0.55) {
                    WHITE
                } else {
                    BLACK
                };
                let style = ("sans-serif", 13)
                    .into_font()
                    .color(&ink)
                    .pos(Pos::new(HPos::Center, VPos::Center));
                area.draw(&Text::new(label, (x0 + cell_w / 2, y0 + cell_h / 2), style))?;
            }
        }
        Ok(())
    })
}

/// Ground-truth and predicted 2-D trajectories of one sequence, on equal axes (a metre is as
/// long across as up), the ground truth in black.
pub fn trajectory_svg(
    title: &str,
    truth: &[[f64; 2]],
    series: &[(String, Vec<[f64; 2]>)],
) -> Result<String, PlotError> {
    register_fonts();
    let (width, height) = (640u32, 480u32);
    let all = truth
        .iter()
        .chain(series.iter().flat_map(|(_, points)| points.iter()))
        .filter(|p| p[0].is_finite() && p[1].is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in all {
        (x0, x1, y0, y1) = (x0.min(p[0]), x1.max(p[0]), y0.min(p[1]), y1.max(p[1]));
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    // Pad, then widen the shorter side so both axes have the same metres per pixel (the plot
    // area is about 560 × 380 pixels after the label areas).
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let aspect = 560.0 / 380.0;
    let mut half_x = 0.5 * (x1 - x0) + pad;
    let mut half_y = 0.5 * (y1 - y0) + pad;
    if half_x / half_y < aspect {
        half_x = half_y * aspect;
    } else {
        half_y = half_x / aspect;
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(cx - half_x..cx + half_x, cy - half_y..cy + half_y)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(215, 215, 215))
            .label_style(("sans-serif", 13))
            .draw()?;
        let line = |points: &[[f64; 2]]| -> Vec<(f64, f64)> {
            points
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .map(|p| (p[0], p[1]))
                .collect()
        };
        chart
            .draw_series(LineSeries::new(line(truth), BLACK.stroke_width(2)))?
            .label("ground truth")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        for (i, (name, points)) in series.iter().enumerate() {
            // Black is the ground truth's; the palette's last colour is skipped.
            let color = PALETTE[i % (PALETTE.len() - 1)];
            draw_line(&mut chart, line(points), color, name, true)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()?;
        root.present()?;
    }
    Ok(svg)
}
