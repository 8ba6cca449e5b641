//! A scalar over a 2-D grid (the predicted 1σ position uncertainty over a workspace plane):
//! cells centred on the given x and y, edges half-way between centres, colour from viridis
//! (perceptually uniform, readable in grey), a colour bar with the unit on the right, cells
//! without data grey (and a "no data" legend entry when there are any).

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::axis::{Axis, extent, usable};
use super::{
    AXIS, DESC_EM, INK, LegendItem, MUTED, Mesh, NO_DATA, PlotError, Swatch, TICK_EM, Theme, cartesian, draw_header,
};
use crate::Figure;

/// matplotlib's viridis at 0, 0.1, …, 1 (interpolated linearly between).
const VIRIDIS: [(u8, u8, u8); 11] = [
    (0x44, 0x01, 0x54),
    (0x48, 0x24, 0x75),
    (0x41, 0x44, 0x87),
    (0x35, 0x5f, 0x8d),
    (0x2a, 0x78, 0x8e),
    (0x21, 0x91, 0x8c),
    (0x22, 0xa8, 0x84),
    (0x44, 0xbf, 0x70),
    (0x7a, 0xd1, 0x51),
    (0xbd, 0xdf, 0x26),
    (0xfd, 0xe7, 0x25),
];

/// Colour bar geometry, CSS px: gap from the plot, bar width, gap to its labels.
const BAR_GAP: f64 = 18.0;
const BAR_WIDTH: f64 = 14.0;
const BAR_LABEL_GAP: f64 = 6.0;

/// The viridis colour of `t` in [0, 1] (clamped).
pub(crate) fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let f = t * (VIRIDIS.len() - 1) as f64;
    let i = (f.floor() as usize).min(VIRIDIS.len() - 2);
    let w = f - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + (f64::from(q) - f64::from(p)) * w).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The grid's shape: `values[iy][ix]`, one row per y, one value per x in each; the centres
/// finite and strictly increasing.
pub(super) fn validate(x: &[f64], y: &[f64], values: &[Vec<f64>]) -> Result<(), String> {
    if values.len() != y.len() {
        return Err(format!("heatmap has {} rows of values for {} y values", values.len(), y.len()));
    }
    if let Some((iy, row)) = values.iter().enumerate().find(|(_, r)| r.len() != x.len()) {
        return Err(format!("heatmap row {iy} has {} values for {} x values", row.len(), x.len()));
    }
    for (name, centres) in [("x", x), ("y", y)] {
        if let Some(i) = centres.iter().position(|v| !v.is_finite()) {
            return Err(format!("heatmap {name}[{i}] is not finite"));
        }
        if let Some(i) = centres.windows(2).position(|w| !(w[1] > w[0])) {
            return Err(format!("heatmap {name} is not strictly increasing at index {}", i + 1));
        }
    }
    Ok(())
}

/// Cell edges around `centres`: half-way between neighbours, the outer ones mirrored (a single
/// centre gets a cell of width 1).
fn edges(centres: &[f64]) -> Vec<f64> {
    let c: Vec<f64> = centres.iter().map(|v| usable(*v).unwrap_or(0.0)).collect();
    match c.len() {
        0 => Vec::new(),
        1 => vec![c[0] - 0.5, c[0] + 0.5],
        n => {
            let mut e = Vec::with_capacity(n + 1);
            e.push(c[0] - (c[1] - c[0]) / 2.0);
            e.extend(c.windows(2).map(|w| w[0] / 2.0 + w[1] / 2.0));
            e.push(c[n - 1] + (c[n - 1] - c[n - 2]) / 2.0);
            e
        }
    }
}

/// Draws the heatmap (already validated); `Ok(false)` when no cell has a finite value.
pub(super) fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    fig: &Figure,
    x: &[f64],
    y: &[f64],
    values: &[Vec<f64>],
    unit: &str,
) -> Result<bool, PlotError> {
    let Some((v_lo, v_hi)) = extent(values.iter().flatten().copied()) else {
        return Ok(false);
    };
    let scale = Axis::linear(v_lo, v_hi, 6, false);
    let has_gaps = values.iter().flatten().any(|v| !v.is_finite());
    let legend: Vec<LegendItem> = if has_gaps {
        vec![LegendItem { name: "no data".to_owned(), color: NO_DATA, swatch: Swatch::Box }]
    } else {
        Vec::new()
    };
    let top = draw_header(root, th, &fig.title, &legend)?;
    let (_, body) = root.split_vertically(top);
    let (w, h) = body.dim_in_pixel();

    let (ex, ey) = (edges(x), edges(y));
    let (x_lo, x_hi) = (ex[0], ex[ex.len() - 1]);
    let (y_lo, y_hi) = (ey[0], ey[ey.len() - 1]);
    let x_axis = Axis::linear(x_lo, x_hi, (f64::from(w) / th.scale / 110.0) as usize, false);
    let y_axis = Axis::linear(y_lo, y_hi, (f64::from(h) / th.scale / 60.0) as usize, false);
    let mut label_w = 0.0_f64;
    for label in &scale.labels {
        label_w = label_w.max(th.width(TICK_EM, label)?);
    }
    let unit_room = if unit.trim().is_empty() { 0.0 } else { DESC_EM * 1.6 };
    let bar_room = BAR_GAP + BAR_WIDTH + BAR_LABEL_GAP + label_w / th.scale + 6.0 + unit_room;
    let mesh = Mesh { x_desc: &fig.x_label, y_desc: &fig.y_label, x_ticks: true, right: bar_room };
    let mut chart = cartesian(&body, th, &x_axis, &y_axis, mesh)?;

    let span = scale.hi - scale.lo;
    let color_of = |v: f64| usable(v).map_or(NO_DATA, |v| viridis((v - scale.lo) / span));
    for (iy, row) in values.iter().enumerate() {
        chart.draw_series(
            row.iter()
                .enumerate()
                .map(|(ix, v)| Rectangle::new([(ex[ix], ey[iy]), (ex[ix + 1], ey[iy + 1])], color_of(*v).filled())),
        )?;
    }
    draw_color_bar(root, th, &chart, &scale, unit, label_w)?;
    Ok(true)
}

/// The colour bar right of the plot: the gradient, its ticks and labels, the unit turned as the y axis's title.
fn draw_color_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    chart: &ChartContext<'_, DB, super::Coords>,
    scale: &Axis,
    unit: &str,
    label_w: f64,
) -> Result<(), PlotError> {
    let (x_px, y_px) = chart.plotting_area().get_pixel_range();
    let x0 = x_px.end + th.px(BAR_GAP);
    let x1 = x0 + th.px(BAR_WIDTH);
    let (top, bottom) = (y_px.start, y_px.end - 1);
    let height = (bottom - top).max(1);
    for py in top..=bottom {
        let t = f64::from(bottom - py) / f64::from(height);
        root.draw(&Rectangle::new([(x0, py), (x1, py + 1)], viridis(t).filled()))?;
    }
    root.draw(&Rectangle::new([(x0, top), (x1, bottom + 1)], AXIS.stroke_width(th.stroke(1.0))))?;
    let span = scale.hi - scale.lo;
    for (t, label) in scale.ticks.iter().zip(&scale.labels) {
        let py = bottom - ((t - scale.lo) / span * f64::from(height)).round() as i32;
        root.draw(&PathElement::new(vec![(x1, py), (x1 + th.px(3.0), py)], AXIS.stroke_width(th.stroke(1.0))))?;
        root.draw(&Text::new(
            label.clone(),
            (x1 + th.px(BAR_LABEL_GAP), py),
            th.text(TICK_EM, MUTED).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    if !unit.trim().is_empty() {
        let ux = x1 + th.px(BAR_LABEL_GAP) + label_w.ceil() as i32 + th.px(8.0);
        let style = th.text(DESC_EM, INK).transform(FontTransform::Rotate270).pos(Pos::new(HPos::Center, VPos::Top));
        root.draw(&Text::new(unit.to_owned(), (ux, (top + bottom) / 2), style))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_are_half_way() {
        assert_eq!(edges(&[0.0, 10.0, 20.0]), [-5.0, 5.0, 15.0, 25.0]);
        assert_eq!(edges(&[3.0]), [2.5, 3.5]);
        assert!(edges(&[]).is_empty());
    }

    #[test]
    fn viridis_ends_and_clamps() {
        assert_eq!(viridis(0.0), RGBColor(0x44, 0x01, 0x54));
        assert_eq!(viridis(1.0), RGBColor(0xfd, 0xe7, 0x25));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
    }

    #[test]
    fn shape_errors_name_the_row_or_axis() {
        let row = vec![1.0, 2.0];
        assert!(validate(&[0.0, 1.0], &[0.0], std::slice::from_ref(&row)).is_ok());
        let e = validate(&[0.0, 1.0], &[0.0, 1.0], &[row.clone(), vec![1.0]]).unwrap_err();
        assert!(e.contains("row 1"), "{e}");
        let e = validate(&[0.0, 1.0], &[0.0, 1.0], std::slice::from_ref(&row)).unwrap_err();
        assert!(e.contains("1 rows"), "{e}");
        let e = validate(&[1.0, 0.0], &[0.0], std::slice::from_ref(&row)).unwrap_err();
        assert!(e.contains("x is not strictly increasing"), "{e}");
        let e = validate(&[0.0, f64::NAN], &[0.0], &[row]).unwrap_err();
        assert!(e.contains("x[1]"), "{e}");
        // No cells at all is a valid (empty) grid.
        assert!(validate(&[], &[], &[]).is_ok());
    }
}
