//! Drawing one [`Figure`] on any plotters backend: the shared look (palette, sizes, title,
//! legend, axes, the "no data" frame) and one module per chart kind. Sizes are CSS pixels times
//! [`Theme::scale`] (PNGs are drawn at twice their size and averaged down, for anti-aliasing).

mod axis;
mod bars;
mod heatmap;
mod histogram;
mod lines;

use plotters::coord::{Shift, cartesian::Cartesian2d};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

pub(crate) use axis::{Axis, Scale};

use crate::font::{FONT_FAMILY, face, plotters_size};
use crate::{Chart, Figure, ReportError};

/// Body text, axis titles.
pub(crate) const INK: RGBColor = RGBColor(0x1f, 0x23, 0x28);
/// Tick labels, legend text, "no data".
pub(crate) const MUTED: RGBColor = RGBColor(0x57, 0x60, 0x6a);
/// Axis lines and tick marks.
const AXIS: RGBColor = RGBColor(0x8c, 0x95, 0x9f);
/// Major grid lines.
const GRID: RGBColor = RGBColor(0xe4, 0xe7, 0xeb);
/// Minor grid lines (log axes).
const MINOR_GRID: RGBColor = RGBColor(0xf1, 0xf3, 0xf5);
/// Heatmap cells without data.
pub(crate) const NO_DATA: RGBColor = RGBColor(0xc8, 0xcd, 0xd3);

/// Series colours in order. The first two carry the reports' convention: before calibration a
/// muted red-orange, after calibration blue.
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(0xd1, 0x60, 0x3d), // before: muted vermilion
    RGBColor(0x2f, 0x6d, 0xb5), // after: blue
    RGBColor(0x4e, 0x9a, 0x5f), // green
    RGBColor(0x8c, 0x6b, 0xb1), // purple
    RGBColor(0xc9, 0x9a, 0x2e), // ochre
    RGBColor(0x3a, 0x9c, 0x9c), // teal
    RGBColor(0x7f, 0x7f, 0x7f), // grey
    RGBColor(0xc2, 0x64, 0x9a), // pink
];

/// The colour of series `i`.
pub(crate) fn series_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Outer margin of a figure, CSS px.
const MARGIN: f64 = 16.0;
/// Em sizes, CSS px.
const TITLE_EM: f64 = 17.0;
const LEGEND_EM: f64 = 13.0;
pub(crate) const TICK_EM: f64 = 12.0;
const DESC_EM: f64 = 13.0;
/// Tick mark length, CSS px (plotters puts labels at twice this from the axis).
const TICK_MARK: f64 = 4.0;

/// A drawing failure inside plotters, as text.
#[derive(Debug)]
pub(crate) struct PlotError(pub String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError(e.to_string())
    }
}

/// Sizes for one rendering.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Theme {
    /// Device pixels per CSS pixel.
    pub scale: f64,
}

impl Theme {
    /// CSS px to device px.
    pub(crate) fn px(&self, v: f64) -> i32 {
        (v * self.scale).round() as i32
    }

    /// A stroke `w` CSS px wide, at least one device pixel.
    pub(crate) fn stroke(&self, w: f64) -> u32 {
        (w * self.scale).round().max(1.0) as u32
    }

    /// Text of `em` CSS px in `color`, anchored top-left.
    pub(crate) fn text(&self, em: f64, color: RGBColor) -> TextStyle<'static> {
        TextStyle {
            font: (FONT_FAMILY, plotters_size(em * self.scale)).into_font(),
            color: color.to_backend_color(),
            pos: Pos::new(HPos::Left, VPos::Top),
        }
    }

    /// The width in device px of `text` at `em` CSS px.
    pub(crate) fn width(&self, em: f64, text: &str) -> Result<f64, PlotError> {
        let face = face().map_err(|e| PlotError(e.to_string()))?;
        Ok(f64::from(face.width((em * self.scale) as f32, text)))
    }
}

/// How a legend entry shows its series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Swatch {
    /// A filled box (bars).
    Box,
    /// A translucent box with a solid edge (histograms).
    Outline,
    /// A line (line series).
    Line,
    /// A dot (marker series).
    Marker,
}

/// One legend entry.
#[derive(Debug, Clone)]
pub(crate) struct LegendItem {
    pub name: String,
    pub color: RGBColor,
    pub swatch: Swatch,
}

/// Entries for the named series, in order (unnamed series get no entry).
pub(crate) fn legend_of<'a>(
    names: impl IntoIterator<Item = &'a str>,
    swatch: impl Fn(usize) -> Swatch,
) -> Vec<LegendItem> {
    names
        .into_iter()
        .enumerate()
        .filter(|(_, n)| !n.trim().is_empty())
        .map(|(i, n)| LegendItem { name: n.to_owned(), color: series_color(i), swatch: swatch(i) })
        .collect()
}

/// Draws the title and the legend rows across the top; returns the height they take.
pub(crate) fn draw_header<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    title: &str,
    legend: &[LegendItem],
) -> Result<i32, PlotError> {
    let (width, _) = root.dim_in_pixel();
    let left = th.px(MARGIN);
    let mut y = th.px(MARGIN * 0.8);
    if !title.trim().is_empty() {
        root.draw(&Text::new(title.to_owned(), (left, y), th.text(TITLE_EM, INK)))?;
        y += th.px(TITLE_EM * 1.55);
    }
    if !legend.is_empty() {
        let row = th.px(LEGEND_EM * 1.6);
        let swatch_w = th.px(18.0);
        let right = i32::try_from(width).unwrap_or(i32::MAX) - th.px(MARGIN);
        let mut x = left;
        for item in legend {
            let text_w = th.width(LEGEND_EM, &item.name)?.ceil() as i32;
            let item_w = swatch_w + th.px(6.0) + text_w;
            if x > left && x + item_w > right {
                x = left;
                y += row;
            }
            let mid = y + th.px(LEGEND_EM * 0.55);
            draw_swatch(root, th, item, (x, mid), swatch_w)?;
            root.draw(&Text::new(
                item.name.clone(),
                (x + swatch_w + th.px(6.0), mid),
                th.text(LEGEND_EM, MUTED).pos(Pos::new(HPos::Left, VPos::Center)),
            ))?;
            x += item_w + th.px(20.0);
        }
        y += row;
    }
    Ok(y + th.px(4.0))
}

fn draw_swatch<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    item: &LegendItem,
    (x, mid): (i32, i32),
    w: i32,
) -> Result<(), PlotError> {
    let half = th.px(5.0);
    match item.swatch {
        Swatch::Box => {
            root.draw(&Rectangle::new([(x, mid - half), (x + w, mid + half)], item.color.filled()))?;
        }
        Swatch::Outline => {
            root.draw(&Rectangle::new(
                [(x, mid - half), (x + w, mid + half)],
                item.color.mix(histogram::FILL_ALPHA).filled(),
            ))?;
            root.draw(&Rectangle::new(
                [(x, mid - half), (x + w, mid + half)],
                item.color.stroke_width(th.stroke(1.5)),
            ))?;
        }
        Swatch::Line => {
            root.draw(&PathElement::new(
                vec![(x, mid), (x + w, mid)],
                item.color.stroke_width(th.stroke(lines::LINE_WIDTH)),
            ))?;
        }
        Swatch::Marker => {
            root.draw(&Circle::new((x + w / 2, mid), th.px(lines::MARKER_RADIUS).max(1) as u32, item.color.filled()))?;
        }
    }
    Ok(())
}

/// What a numeric cartesian chart shows around its data.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mesh<'a> {
    pub x_desc: &'a str,
    pub y_desc: &'a str,
    /// Tick labels and vertical grid lines along x (off for categories, drawn by the caller).
    pub x_ticks: bool,
    /// Extra room right of the plot, CSS px (the heatmap's colour bar).
    pub right: f64,
}

/// The coordinate system of every chart: f64 × f64 with our own key points.
pub(crate) type Coords = Cartesian2d<Scale, Scale>;

/// Lays out a cartesian chart below the header and draws its grid, axes and labels.
pub(crate) fn cartesian<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    th: &Theme,
    x: &Axis,
    y: &Axis,
    mesh: Mesh<'_>,
) -> Result<ChartContext<'a, DB, Coords>, PlotError> {
    let mut y_label_w = 0.0_f64;
    for label in &y.labels {
        y_label_w = y_label_w.max(th.width(TICK_EM, label)?);
    }
    let desc_room = |desc: &str| if desc.trim().is_empty() { 0.0 } else { DESC_EM * 1.5 };
    let y_area = y_label_w.ceil() as i32 + th.px(2.0 * TICK_MARK + 8.0 + desc_room(mesh.y_desc));
    let x_area = th.px(2.0 * TICK_MARK + TICK_EM * 1.3 + 4.0 + desc_room(mesh.x_desc));
    // Room for half the last x label when its tick is at the right end.
    let last_half = match (x.ticks.last(), x.labels.last()) {
        (Some(t), Some(label)) if mesh.x_ticks && x.hi - t <= 0.05 * (x.hi - x.lo) => {
            th.width(TICK_EM, label)? / 2.0 / th.scale
        }
        _ => 0.0,
    };
    let right = (MARGIN * 1.5).max(last_half + 4.0) + mesh.right;
    let mut chart = ChartBuilder::on(area)
        .margin_left(th.px(MARGIN * 0.5))
        .margin_right(th.px(right))
        .margin_top(th.px(6.0))
        .margin_bottom(th.px(MARGIN * 0.6))
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x.scale(mesh.x_ticks), y.scale(true))?;
    let x_fmt = |v: &f64| x.label_of(*v);
    let y_fmt = |v: &f64| y.label_of(*v);
    let mut style = chart.configure_mesh();
    style
        .bold_line_style(GRID.stroke_width(th.stroke(1.0)))
        .light_line_style(MINOR_GRID.stroke_width(th.stroke(1.0)))
        .axis_style(AXIS.stroke_width(th.stroke(1.0)))
        .set_all_tick_mark_size(th.px(TICK_MARK))
        .label_style(th.text(TICK_EM, MUTED))
        .axis_desc_style(th.text(DESC_EM, INK))
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc(mesh.x_desc)
        .y_desc(mesh.y_desc);
    if !mesh.x_ticks {
        style.disable_x_mesh();
    }
    style.draw()?;
    Ok(chart)
}

/// A figure whose chart has nothing to draw: title, an empty frame, "No data".
fn draw_no_data<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, th: &Theme, fig: &Figure) -> Result<(), PlotError> {
    let top = draw_header(root, th, &fig.title, &[])?;
    let (w, h) = root.dim_in_pixel();
    let (w, h) = (i32::try_from(w).unwrap_or(i32::MAX), i32::try_from(h).unwrap_or(i32::MAX));
    let m = th.px(MARGIN);
    let frame = [(m, top), (w - m, h - m)];
    root.draw(&Rectangle::new(frame, GRID.stroke_width(th.stroke(1.0))))?;
    let centre = ((m + w - m) / 2, (top + h - m) / 2);
    root.draw(&Text::new(
        "No data".to_owned(),
        centre,
        th.text(DESC_EM * 1.2, MUTED).pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(())
}

/// Checks that the chart's data has its shape; what is checked here is what can be wrong
/// whatever the values are (lengths, bins), never the values themselves.
pub(crate) fn validate(fig: &Figure) -> Result<(), ReportError> {
    let invalid = |reason: String| ReportError::InvalidChart { id: fig.id.clone(), reason };
    match &fig.chart {
        Chart::Bars { categories, series } => {
            for s in series {
                if s.values.len() != categories.len() {
                    return Err(invalid(format!(
                        "bar series {:?} has {} values for {} categories",
                        s.name,
                        s.values.len(),
                        categories.len()
                    )));
                }
            }
        }
        Chart::Histogram { bins, .. } => {
            if !(1..=histogram::MAX_BINS).contains(bins) {
                return Err(invalid(format!("histogram bins is {bins}, expected 1..={}", histogram::MAX_BINS)));
            }
        }
        Chart::Heatmap { x, y, values, .. } => heatmap::validate(x, y, values).map_err(invalid)?,
        Chart::Lines { .. } | Chart::PercentileDistribution { .. } => {}
    }
    Ok(())
}

/// Draws `fig` (already validated) filling `root`.
pub(crate) fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    fig: &Figure,
) -> Result<(), PlotError> {
    root.fill(&WHITE)?;
    let drawn = match &fig.chart {
        Chart::Bars { categories, series } => bars::draw(root, th, fig, categories, series)?,
        Chart::Histogram { series, bins } => histogram::draw(root, th, fig, series, *bins)?,
        Chart::Lines { series, log_y } => lines::draw_lines(root, th, fig, series, *log_y)?,
        Chart::Heatmap { x, y, values, unit } => heatmap::draw(root, th, fig, x, y, values, unit)?,
        Chart::PercentileDistribution { series } => lines::draw_percentiles(root, th, fig, series)?,
    };
    if !drawn {
        draw_no_data(root, th, fig)?;
    }
    root.present()?;
    Ok(())
}
