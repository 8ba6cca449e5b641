//! Grouped bars: one slot per category, one bar per series in it (the source paper's Fig. 9,
//! per-pose error before / after calibration). Category `i` spans x ∈ [i, i + 1]; its labels
//! are drawn here (thinned and shortened to fit), not by plotters' mesh.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::axis::{Axis, extent, from_zero, usable};
use super::{INK, MUTED, Mesh, PlotError, Swatch, TICK_EM, Theme, cartesian, draw_header, legend_of, series_color};
use crate::{Figure, Series};

/// Share of a category's slot that its bars fill.
const GROUP_WIDTH: f64 = 0.78;

/// Draws the bars; `Ok(false)` when there is no finite value to draw.
pub(super) fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    fig: &Figure,
    categories: &[String],
    series: &[Series],
) -> Result<bool, PlotError> {
    let Some((lo, hi)) = extent(series.iter().flat_map(|s| s.values.iter().copied())) else {
        return Ok(false);
    };
    if categories.is_empty() {
        return Ok(false);
    }
    let legend = legend_of(series.iter().map(|s| s.name.as_str()), |_| Swatch::Box);
    let top = draw_header(root, th, &fig.title, &legend)?;
    let (_, body) = root.split_vertically(top);

    // Bars start at zero: the axis always includes it, with headroom on the data's side(s).
    let (lo, hi) = from_zero(lo, hi);
    let (_, body_h) = body.dim_in_pixel();
    let y = Axis::linear(lo, hi, (f64::from(body_h) / th.scale / 60.0) as usize, false);
    let n = categories.len();
    let x = Axis { lo: 0.0, hi: n as f64, ticks: Vec::new(), labels: Vec::new(), minor: Vec::new() };
    let mesh = Mesh { x_desc: &fig.x_label, y_desc: &fig.y_label, x_ticks: false, right: 0.0 };
    let mut chart = cartesian(&body, th, &x, &y, mesh)?;

    let k = series.len().max(1) as f64;
    let bar_w = GROUP_WIDTH / k;
    let gap = (0.06 * bar_w).min(0.02);
    for (si, s) in series.iter().enumerate() {
        let color = series_color(si);
        let bars = s.values.iter().enumerate().filter_map(|(ci, v)| {
            let v = usable(*v)?;
            let x0 = ci as f64 + (1.0 - GROUP_WIDTH) / 2.0 + si as f64 * bar_w;
            Some(Rectangle::new([(x0 + gap, 0.0), (x0 + bar_w - gap, v)], color.filled()))
        });
        chart.draw_series(bars)?;
    }
    if lo < 0.0 {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), (n as f64, 0.0)],
            INK.mix(0.6).stroke_width(th.stroke(1.0)),
        )))?;
    }
    draw_category_labels(root, th, &chart, categories)?;
    Ok(true)
}

/// The category names under their slots: every `step`-th one when they do not all fit, each cut
/// with "…" to its room.
fn draw_category_labels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    chart: &ChartContext<'_, DB, super::Coords>,
    categories: &[String],
) -> Result<(), PlotError> {
    let (x_px, y_px) = chart.plotting_area().get_pixel_range();
    let n = categories.len();
    let slot = f64::from(x_px.end - x_px.start) / n as f64;
    let mut widest = 0.0_f64;
    for c in categories {
        widest = widest.max(th.width(TICK_EM, c)?);
    }
    let room_one = slot - f64::from(th.px(6.0));
    // The fewest skipped categories that give each shown label room for ~8 characters or all.
    let wanted = widest.min(th.width(TICK_EM, "MMMMMM")?);
    let step = if room_one > 0.0 && wanted <= room_one {
        1
    } else {
        ((wanted + f64::from(th.px(6.0))) / slot).ceil().max(1.0) as usize
    };
    let room = slot * step as f64 - f64::from(th.px(6.0));
    let y = y_px.end + th.px(2.0 * super::TICK_MARK);
    let tick = MUTED.stroke_width(th.stroke(1.0));
    for (i, name) in categories.iter().enumerate().step_by(step) {
        let cx = chart.backend_coord(&(i as f64 + 0.5, 0.0)).0;
        root.draw(&PathElement::new(vec![(cx, y_px.end), (cx, y_px.end + th.px(super::TICK_MARK))], tick))?;
        let label = fit(th, name, room)?;
        root.draw(&Text::new(label, (cx, y), th.text(TICK_EM, MUTED).pos(Pos::new(HPos::Center, VPos::Top))))?;
    }
    Ok(())
}

/// `text`, shortened with "…" until it is at most `room` device px wide.
fn fit(th: &Theme, text: &str, room: f64) -> Result<String, PlotError> {
    if th.width(TICK_EM, text)? <= room {
        return Ok(text.to_owned());
    }
    let chars: Vec<char> = text.chars().collect();
    for keep in (0..chars.len().min(120)).rev() {
        let candidate: String = chars[..keep].iter().collect::<String>() + "…";
        if th.width(TICK_EM, &candidate)? <= room {
            return Ok(candidate);
        }
    }
    Ok(String::new())
}
