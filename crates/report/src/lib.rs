//! Figures and HTML pages for truepose's reports, with no dependence on the machine they are
//! made or viewed on: plots are drawn with plotters in the bundled font (Truepose Sans, a
//! subset of DejaVu Sans; `assets/README.md`), PNGs are rasterised here, SVGs and pages embed
//! the font as a data URI, and [`browser`] checks a page in headless Chromium with no system
//! fonts at all.
//!
//! Data are plotted as given, in the units their labels name; non-finite values are skipped,
//! an empty or all-NaN chart becomes a "No data" figure. Not real-time: this allocates freely.
//!
//! ```
//! use truepose_report::{Chart, Figure, Series, render_png, render_svg};
//!
//! let fig = Figure {
//!     id: "pose-errors".into(),
//!     title: "Position error per validation pose".into(),
//!     caption: "Before and after calibration.".into(),
//!     x_label: "validation pose".into(),
//!     y_label: "position error (mm)".into(),
//!     chart: Chart::Bars {
//!         categories: vec!["P1".into(), "P2".into()],
//!         series: vec![
//!             Series::new("before", vec![2.1, 1.8]),
//!             Series::new("after", vec![0.12, 0.09]),
//!         ],
//!     },
//! };
//! let png = render_png(&fig, 900, 500)?;
//! assert!(png.starts_with(b"\x89PNG"));
//! let svg = render_svg(&fig, 900, 500)?;
//! assert!(svg.contains("@font-face{font-family:'Truepose Sans'"));
//! # Ok::<(), truepose_report::ReportError>(())
//! ```

#![warn(missing_docs)]
#![cfg_attr(test, allow(clippy::expect_used, clippy::unwrap_used))]

mod backend;
pub mod browser;
mod error;
mod escape;
mod font;
mod page;
mod plot;

use plotters::prelude::{BitMapBackend, IntoDrawingArea, SVGBackend};

use crate::backend::Typeset;
use crate::escape::escape;
use crate::plot::{Theme, draw_figure, validate};

pub use crate::error::ReportError;
pub use crate::font::FONT_FAMILY;
pub use crate::page::{Block, Page, Section, render_page};

/// Width of a page's figures in pixels (CSS px for the SVG).
pub const DEFAULT_WIDTH: u32 = 900;
/// Height of a page's figures in pixels.
pub const DEFAULT_HEIGHT: u32 = 500;
/// Smallest width and height [`render_png`] and [`render_svg`] lay out.
pub const MIN_SIZE: (u32, u32) = (240, 160);
/// Largest width or height [`render_png`] and [`render_svg`] accept.
pub const MAX_SIDE: u32 = 4096;

/// PNGs up to this many pixels are drawn at twice their size and averaged down
/// (anti-aliasing of lines and markers, which plotters' bitmap backend does not smooth).
const SUPERSAMPLE_MAX_PIXELS: u64 = 4 * 1024 * 1024;

/// One figure: a chart with its title and axis labels, and the caption a page shows under it.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File stem of the figure's files (`<id>.png`, `<id>.svg`): 1 to 64 characters from
    /// `[a-z0-9_-]`, unique within a page.
    pub id: String,
    /// Title drawn at the top of the figure.
    pub title: String,
    /// Caption shown under the figure in a page (not drawn in the image).
    pub caption: String,
    /// x-axis title, with its unit (`"x (mm)"`).
    pub x_label: String,
    /// y-axis title, with its unit (`"position error (mm)"`).
    pub y_label: String,
    /// What is plotted.
    pub chart: Chart,
}

/// The kinds of chart. Series are coloured in order from one palette: the first a muted
/// red-orange, the second blue — by convention "before" and "after" calibration.
#[derive(Debug, Clone, PartialEq)]
pub enum Chart {
    /// grouped bars per category (e.g. per-pose error before / after calibration, the source paper's Fig. 9): one value per category per series
    Bars {
        /// Category names, left to right.
        categories: Vec<String>,
        /// One bar per category each; `values.len()` must equal `categories.len()` (a
        /// non-finite value draws no bar).
        series: Vec<Series>,
    },
    /// histograms of several series over the same bins (e.g. residuals before/after)
    Histogram {
        /// The samples of each series.
        series: Vec<Series>,
        /// Number of equal bins over the finite samples of all series, 1..=10 000.
        bins: usize,
    },
    /// x–y lines and/or markers
    Lines {
        /// The series; each is a line, or markers only ([`XySeries::markers`]).
        series: Vec<XySeries>,
        /// Logarithmic y axis (points with y ≤ 0 are then skipped).
        log_y: bool,
    },
    /// a scalar over a 2-D grid (e.g. predicted 1σ position uncertainty over a workspace plane), with a colour bar; NaN = no data (drawn grey)
    Heatmap {
        /// Cell centres along x, finite and strictly increasing.
        x: Vec<f64>,
        /// Cell centres along y, finite and strictly increasing.
        y: Vec<f64>,
        /// `values[iy][ix]`: one row per y, one value per x in each.
        values: Vec<Vec<f64>>,
        /// Unit of the values, shown by the colour bar (`"mm"`).
        unit: String,
    },
    /// HdrHistogram's percentile-distribution plot: y = latency, x = percentile on the log scale 1/(1−p) labelled 0%, 90%, 99%, 99.9%, 99.99%, 99.999%; several series overlaid (for comparing two runs)
    PercentileDistribution {
        /// `points` are (percentile in [0, 100), value); other percentiles are skipped.
        series: Vec<XySeries>,
    },
}

/// A named series of values (bars: one per category; histogram: the samples).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry (an empty name gets none).
    pub name: String,
    /// The values; non-finite ones are skipped.
    pub values: Vec<f64>,
}

impl Series {
    /// A series named `name`.
    pub fn new(name: impl Into<String>, values: Vec<f64>) -> Self {
        Self { name: name.into(), values }
    }
}

/// A named series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct XySeries {
    /// Legend entry (an empty name gets none).
    pub name: String,
    /// The points, in drawing order; a non-finite point breaks the line.
    pub points: Vec<(f64, f64)>,
    /// `true`: a marker at each point and no line (a scatter); `false`: a line through the
    /// points in order.
    pub markers: bool,
}

impl XySeries {
    /// A line through `points`.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points, markers: false }
    }

    /// A marker at each of `points`.
    pub fn markers(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points, markers: true }
    }
}

/// Checks a figure id: 1 to 64 characters from `[a-z0-9_-]`.
pub(crate) fn check_id(id: &str) -> Result<(), ReportError> {
    let ok = (1..=64).contains(&id.len())
        && id.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-');
    if ok { Ok(()) } else { Err(ReportError::InvalidId { id: id.to_owned() }) }
}

/// Everything that is checked before drawing: id, size, the chart's shape, the font.
fn prepare(fig: &Figure, width: u32, height: u32) -> Result<(), ReportError> {
    check_id(&fig.id)?;
    if !(MIN_SIZE.0..=MAX_SIDE).contains(&width) || !(MIN_SIZE.1..=MAX_SIDE).contains(&height) {
        return Err(ReportError::InvalidSize {
            id: fig.id.clone(),
            width,
            height,
            min_width: MIN_SIZE.0,
            min_height: MIN_SIZE.1,
            max: MAX_SIDE,
        });
    }
    validate(fig)?;
    font::face()?;
    Ok(())
}

fn draw_error(fig: &Figure) -> impl Fn(plot::PlotError) -> ReportError + '_ {
    |e| ReportError::Draw { id: fig.id.clone(), message: e.0 }
}

/// The figure as PNG bytes, `width` × `height` pixels (8-bit RGB).
///
/// # Errors
/// [`ReportError::InvalidId`], [`ReportError::InvalidSize`] (outside [`MIN_SIZE`] ..=
/// [`MAX_SIDE`]), [`ReportError::InvalidChart`] for data not of the chart's shape, and
/// drawing or encoding failures.
pub fn render_png(fig: &Figure, width: u32, height: u32) -> Result<Vec<u8>, ReportError> {
    prepare(fig, width, height)?;
    let ss: u32 = if u64::from(width) * u64::from(height) <= SUPERSAMPLE_MAX_PIXELS { 2 } else { 1 };
    let (w, h) = (width * ss, height * ss);
    let mut big = vec![0_u8; w as usize * h as usize * 3];
    {
        let root = Typeset::bitmap(BitMapBackend::with_buffer(&mut big, (w, h))).into_drawing_area();
        draw_figure(&root, &Theme { scale: f64::from(ss) }, fig).map_err(draw_error(fig))?;
    }
    let pixels = if ss == 1 { big } else { downsample(&big, width as usize, height as usize, ss as usize) };
    encode_png(&pixels, width, height).map_err(|e| ReportError::Png { id: fig.id.clone(), message: e.to_string() })
}

/// Averages `ss` × `ss` blocks of an RGB image of (`width` · `ss`) × (`height` · `ss`).
fn downsample(big: &[u8], width: usize, height: usize, ss: usize) -> Vec<u8> {
    let stride = width * ss * 3;
    let n = (ss * ss) as u32;
    let mut out = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            for c in 0..3 {
                let mut sum = 0_u32;
                for dy in 0..ss {
                    let row = (y * ss + dy) * stride;
                    for dx in 0..ss {
                        sum += u32::from(big[row + (x * ss + dx) * 3 + c]);
                    }
                }
                out.push(((sum + n / 2) / n) as u8);
            }
        }
    }
    out
}

fn encode_png(pixels: &[u8], width: u32, height: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(pixels)?;
    writer.finish()?;
    Ok(out)
}

/// The figure as a standalone SVG document of `width` × `height` CSS pixels. Its text is
/// `<text>` in the bundled font, embedded as an `@font-face` data URI in a `<style>` element,
/// so that the file renders the same on a machine with no fonts.
///
/// # Errors
/// As [`render_png`].
pub fn render_svg(fig: &Figure, width: u32, height: u32) -> Result<String, ReportError> {
    Ok(SvgFigure::render(fig, width, height)?.standalone())
}

/// A figure drawn as SVG once, to be written standalone or inlined in a page.
#[derive(Debug)]
pub(crate) struct SvgFigure {
    /// `<svg xmlns=… width=… height=… viewBox=…` (unclosed, for the attributes that differ).
    open: String,
    /// The escaped title.
    title: String,
    /// Everything after plotters' opening tag, up to and including `</svg>`.
    body: String,
}

impl SvgFigure {
    pub(crate) fn render(fig: &Figure, width: u32, height: u32) -> Result<Self, ReportError> {
        prepare(fig, width, height)?;
        let mut buf = String::new();
        {
            let backend = Typeset::vector(SVGBackend::with_string(&mut buf, (width, height)));
            draw_figure(&backend.into_drawing_area(), &Theme { scale: 1.0 }, fig).map_err(draw_error(fig))?;
        }
        // plotters opens with `<svg width=… height=… viewBox=… xmlns=…>`; it is replaced whole.
        let body = match (buf.starts_with("<svg"), buf.find('>')) {
            (true, Some(end)) => &buf[end + 1..],
            _ => {
                return Err(ReportError::Draw {
                    id: fig.id.clone(),
                    message: "plotters' SVG does not start with an <svg> element".to_owned(),
                });
            }
        };
        let family = format!("font-family=\"{FONT_FAMILY}\"");
        Ok(Self {
            open: format!(
                "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" \
                 viewBox=\"0 0 {width} {height}\""
            ),
            title: escape(&fig.title),
            body: body.replace(&family, &format!("font-family=\"{FONT_FAMILY}, sans-serif\"")),
        })
    }

    /// A standalone document: XML declaration, `<title>`, the font embedded.
    pub(crate) fn standalone(&self) -> String {
        format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{}>\n<title>{}</title>\n\
             <style>{}\ntext{{font-family:{}}}\nrect{{shape-rendering:crispEdges}}</style>\n{}",
            self.open,
            self.title,
            font::font_face_css(),
            font::FONT_STACK,
            self.body
        )
    }

    /// For a page that declares the font and the styles itself.
    pub(crate) fn inline(&self) -> String {
        format!("{} class=\"tp-plot\" role=\"img\" aria-label=\"{}\">\n{}", self.open, self.title, self.body)
    }
}

#[cfg(test)]
mod tests;
