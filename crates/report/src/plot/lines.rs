//! x–y charts: [`Chart::Lines`](crate::Chart::Lines) (lines through the points in order, or
//! markers only; y linear or log10) and HdrHistogram's percentile-distribution plot, whose x is
//! log10(1 / (1 − p)) labelled 0 %, 90 %, 99 %, 99.9 %, … (as HdrHistogram's plotFiles.html).
//! A non-finite point (or a non-positive y on a log axis) breaks a line; it is never drawn.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axis::{Axis, extent, from_zero, pad, usable, widen};
use super::{Mesh, PlotError, Swatch, Theme, cartesian, draw_header, legend_of, series_color};
use crate::{Figure, XySeries};

/// Line width, CSS px.
pub(crate) const LINE_WIDTH: f64 = 2.0;
/// Marker radius, CSS px.
pub(crate) const MARKER_RADIUS: f64 = 3.5;

/// One series after the transform: runs of consecutive usable points.
struct Runs {
    runs: Vec<Vec<(f64, f64)>>,
    markers: bool,
}

/// Splits `points` at every point that `map` rejects, mapping the others.
fn runs(points: &[(f64, f64)], map: impl Fn(f64, f64) -> Option<(f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for (x, y) in points {
        match map(*x, *y) {
            Some(p) => run.push(p),
            None if !run.is_empty() => runs.push(std::mem::take(&mut run)),
            None => {}
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

/// Draws [`Chart::Lines`](crate::Chart::Lines); `Ok(false)` when no point is usable.
pub(super) fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    fig: &Figure,
    series: &[XySeries],
    log_y: bool,
) -> Result<bool, PlotError> {
    let map = |x: f64, y: f64| {
        let (x, y) = (usable(x)?, usable(y)?);
        if log_y { (y > 0.0).then(|| (x, y.log10())) } else { Some((x, y)) }
    };
    let all: Vec<Runs> = series.iter().map(|s| Runs { runs: runs(&s.points, map), markers: s.markers }).collect();
    let points = || all.iter().flat_map(|s| s.runs.iter().flatten());
    let (Some((x_lo, x_hi)), Some((y_lo, y_hi))) = (extent(points().map(|p| p.0)), extent(points().map(|p| p.1)))
    else {
        return Ok(false);
    };
    let legend = legend(series);
    let top = draw_header(root, th, &fig.title, &legend)?;
    let (_, body) = root.split_vertically(top);
    let (w, h) = body.dim_in_pixel();
    let (x_lo, x_hi) = widen(x_lo, x_hi);
    let x_pad = if series.iter().any(|s| s.markers) { 0.03 } else { 0.0 };
    let (x_lo, x_hi) = pad(x_lo, x_hi, x_pad);
    let x = Axis::linear(x_lo, x_hi, (f64::from(w) / th.scale / 100.0) as usize, false);
    let y = if log_y {
        Axis::log10(10f64.powf(y_lo), 10f64.powf(y_hi))
    } else {
        let (lo, hi) = widen(y_lo, y_hi);
        let (lo, hi) = pad(lo, hi, 0.06);
        Axis::linear(lo, hi, (f64::from(h) / th.scale / 60.0) as usize, false)
    };
    let mesh = Mesh { x_desc: &fig.x_label, y_desc: &fig.y_label, x_ticks: true, right: 0.0 };
    let mut chart = cartesian(&body, th, &x, &y, mesh)?;
    draw_runs(&mut chart, th, &all)?;
    Ok(true)
}

/// Draws [`Chart::PercentileDistribution`](crate::Chart::PercentileDistribution);
/// `Ok(false)` when no point has a percentile in [0, 100) and a finite value.
pub(super) fn draw_percentiles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    th: &Theme,
    fig: &Figure,
    series: &[XySeries],
) -> Result<bool, PlotError> {
    let all: Vec<Runs> = series
        .iter()
        .map(|s| Runs { runs: runs(&s.points, |p, v| Some((percentile_x(p)?, usable(v)?))), markers: s.markers })
        .collect();
    let points = || all.iter().flat_map(|s| s.runs.iter().flatten());
    let (Some((_, x_hi)), Some((y_lo, y_hi))) = (extent(points().map(|p| p.0)), extent(points().map(|p| p.1))) else {
        return Ok(false);
    };
    let legend = legend(series);
    let top = draw_header(root, th, &fig.title, &legend)?;
    let (_, body) = root.split_vertically(top);
    let (_, h) = body.dim_in_pixel();
    let x = percentile_axis(x_hi);
    // Latency axes start at zero, as HdrHistogram's do.
    let (lo, hi) = from_zero(y_lo, y_hi);
    let y = Axis::linear(lo, hi, (f64::from(h) / th.scale / 60.0) as usize, false);
    let mesh = Mesh { x_desc: &fig.x_label, y_desc: &fig.y_label, x_ticks: true, right: 0.0 };
    let mut chart = cartesian(&body, th, &x, &y, mesh)?;
    draw_runs(&mut chart, th, &all)?;
    Ok(true)
}

/// log10(1 / (1 − p/100)) for a percentile p in [0, 100); `None` outside.
pub(crate) fn percentile_x(p: f64) -> Option<f64> {
    (p.is_finite() && (0.0..100.0).contains(&p)).then(|| -(1.0 - p / 100.0).log10())
}

/// The label of decade `k` of the percentile axis: 0 %, 90 %, 99 %, 99.9 %, …
pub(crate) fn percentile_label(k: u32) -> String {
    match k {
        0 => "0%".to_owned(),
        1 => "90%".to_owned(),
        2 => "99%".to_owned(),
        k => format!("99.{}%", "9".repeat(k as usize - 2)),
    }
}

/// The percentile axis from 0 % to the decade at or above `x_hi` (at least 99 %).
fn percentile_axis(x_hi: f64) -> Axis {
    let decades = (x_hi - 1e-9).ceil().clamp(2.0, 16.0) as u32;
    let every = decades.div_ceil(8).max(1);
    let ticks: Vec<u32> = (0..=decades).filter(|k| k % every == 0).collect();
    let minor = (0..decades)
        .flat_map(|k| (2..=9).map(move |m| f64::from(k) + f64::from(m).log10()))
        .filter(|_| every == 1)
        .collect();
    Axis {
        lo: 0.0,
        hi: f64::from(decades),
        ticks: ticks.iter().map(|k| f64::from(*k)).collect(),
        labels: ticks.iter().map(|k| percentile_label(*k)).collect(),
        minor,
    }
}

fn legend(series: &[XySeries]) -> Vec<super::LegendItem> {
    legend_of(series.iter().map(|s| s.name.as_str()), |i| {
        if series.get(i).is_some_and(|s| s.markers) { Swatch::Marker } else { Swatch::Line }
    })
}

fn draw_runs<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, super::Coords>,
    th: &Theme,
    all: &[Runs],
) -> Result<(), PlotError> {
    for (si, s) in all.iter().enumerate() {
        let color = series_color(si);
        for run in &s.runs {
            if s.markers {
                let r = th.px(MARKER_RADIUS).max(1) as u32;
                chart.draw_series(run.iter().map(|p| Circle::new(*p, r, color.filled())))?;
            } else if run.len() == 1 {
                // A lone point of a line: a dot, so that it is not lost.
                let r = th.px(LINE_WIDTH).max(1) as u32;
                chart.draw_series(run.iter().map(|p| Circle::new(*p, r, color.filled())))?;
            } else {
                chart.draw_series(LineSeries::new(run.iter().copied(), color.stroke_width(th.stroke(LINE_WIDTH))))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_scale_is_hdrhistograms() {
        assert_eq!(percentile_x(0.0), Some(0.0));
        assert!((percentile_x(90.0).unwrap_or(f64::NAN) - 1.0).abs() < 1e-12);
        assert!((percentile_x(99.9).unwrap_or(f64::NAN) - 3.0).abs() < 1e-9);
        assert_eq!(percentile_x(100.0), None);
        assert_eq!(percentile_x(-1.0), None);
        assert_eq!(percentile_x(f64::NAN), None);
        let labels: Vec<String> = (0..6).map(percentile_label).collect();
        assert_eq!(labels, ["0%", "90%", "99%", "99.9%", "99.99%", "99.999%"]);
        let axis = percentile_axis(4.2);
        assert_eq!(axis.labels, ["0%", "90%", "99%", "99.9%", "99.99%", "99.999%"]);
        assert_eq!(axis.hi, 5.0);
    }

    #[test]
    fn runs_break_at_rejected_points() {
        let pts = [(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0), (f64::INFINITY, 1.0)];
        let r = runs(&pts, |x, y| Some((usable(x)?, usable(y)?)));
        assert_eq!(r, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }
}
