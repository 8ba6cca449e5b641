//! Histograms of several series over the same bins (residuals before / after calibration):
//! translucent fills with a solid step outline, so that overlapping series stay readable.
//! The bins span the finite values of all series; y is the count per bin.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axis::{Axis, extent, usable, widen};
use super::{Mesh, PlotError, Swatch, Theme, cartesian, draw_header, legend_of, series_color};
use crate::{Figure, Series};

/// The most bins a histogram may ask for.
pub(crate) const MAX_BINS: usize = 10_000;

/// Opacity of a histogram's fill.
pub(crate) const FILL_ALPHA: f64 = 0.28;

/// Counts of `values` in `bins` equal bins over `lo..=hi` (non-finite values skipped).
pub(crate) fn counts(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<u64> {
    let mut counts = vec![0_u64; bins];
    let width = (hi - lo) / bins as f64;
    for v in values.iter().filter_map(|v| usable(*v)) {
        let i = ((v - lo) / width).floor();
        // The top edge belongs to the last bin; values outside (none, by construction) are dropped.
        let i = if v == hi { bins - 1 } else { i as usize };
        if let Some(c) = counts.get_mut(i) {
            *c += 1;
        }
    }
    counts
}

/// Draws the histograms; `Ok(false)` when no series has a finite value.
pub(super) fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    fig: &Figure,
    series: &[Series],
    bins: usize,
) -> Result<bool, PlotError> {
    let Some((lo, hi)) = extent(series.iter().flat_map(|s| s.values.iter().copied())) else {
        return Ok(false);
    };
    let (lo, hi) = widen(lo, hi);
    let all: Vec<Vec<u64>> = series.iter().map(|s| counts(&s.values, lo, hi, bins)).collect();
    let max = all.iter().flatten().copied().max().unwrap_or(0).max(1);

    let legend = legend_of(series.iter().map(|s| s.name.as_str()), |_| Swatch::Outline);
    let top = draw_header(root, th, &fig.title, &legend)?;
    let (_, body) = root.split_vertically(top);
    let (body_w, body_h) = body.dim_in_pixel();
    // The axis is the bins' range (already resolvable, so kept as is), ticks inside it.
    let x = Axis::linear(lo, hi, (f64::from(body_w) / th.scale / 100.0) as usize, false);
    let y = Axis::linear(0.0, max as f64 * 1.08, (f64::from(body_h) / th.scale / 60.0) as usize, true);
    let mesh = Mesh { x_desc: &fig.x_label, y_desc: &fig.y_label, x_ticks: true, right: 0.0 };
    let mut chart = cartesian(&body, th, &x, &y, mesh)?;

    let width = (hi - lo) / bins as f64;
    let edge = |i: usize| if i == bins { hi } else { lo + i as f64 * width };
    for (si, counts) in all.iter().enumerate() {
        let color = series_color(si);
        chart.draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(i, c)| {
            Rectangle::new([(edge(i), 0.0), (edge(i + 1), *c as f64)], color.mix(FILL_ALPHA).filled())
        }))?;
        let mut outline = Vec::with_capacity(2 * bins + 2);
        outline.push((lo, 0.0));
        for (i, c) in counts.iter().enumerate() {
            outline.push((edge(i), *c as f64));
            outline.push((edge(i + 1), *c as f64));
        }
        outline.push((hi, 0.0));
        chart.draw_series(std::iter::once(PathElement::new(outline, color.stroke_width(th.stroke(1.5)))))?;
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_put_every_finite_value_in_one_bin() {
        let values = [0.0, 0.1, 0.5, 0.99, 1.0, f64::NAN, f64::INFINITY, 0.5];
        let c = counts(&values, 0.0, 1.0, 2);
        assert_eq!(c, [2, 4]);
        assert_eq!(counts(&values, 0.0, 1.0, 1), [6]);
    }
}
