//! The bundled font, Truepose Sans (a subset of DejaVu Sans, `assets/README.md`), and the text
//! metrics and rasterisation every figure uses. No system font is ever looked up: plotters gets
//! the font through its `ab_glyph` registry, PNG text is rasterised from it here, and SVG and
//! HTML embed it as an `@font-face` data URI.
//!
//! Sizes: plotters' nominal text size is 1.24 × the em size (plotters-svg writes
//! `font-size = size / 1.24`); [`em_px`] converts, and PNG text uses that em so that it matches
//! the SVG.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, GlyphId, PxScale, ScaleFont, point};
use base64::Engine;
use plotters::style::FontStyle;

use crate::ReportError;

/// The font file, embedded in the binary.
pub(crate) const FONT_TTF: &[u8] = include_bytes!("../assets/TrueposeSans.ttf");

/// The family name under which the bundled font is registered with plotters and declared in
/// every SVG and HTML page.
pub const FONT_FAMILY: &str = "Truepose Sans";

/// The CSS font stack for every text: the bundled family, then only the generic fallback.
pub(crate) const FONT_STACK: &str = "'Truepose Sans', sans-serif";

/// plotters' nominal text size per em (plotters-svg divides by this for `font-size`).
const PLOTTERS_SIZE_PER_EM: f64 = 1.24;

/// The parsed font and the metrics derived from it once.
#[derive(Debug)]
pub(crate) struct Face {
    font: FontRef<'static>,
    units_per_em: f32,
    /// Height of the letter x per em, as browsers compute `ex`.
    x_height_per_em: f32,
}

/// The bundled font, parsed once and registered with plotters once.
pub(crate) fn face() -> Result<&'static Face, ReportError> {
    static FACE: OnceLock<Option<Face>> = OnceLock::new();
    FACE.get_or_init(|| {
        let font = FontRef::try_from_slice(FONT_TTF).ok()?;
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).ok()?;
        let units_per_em = font.units_per_em()?;
        // ab_glyph's outline bounds are y-down in name (`min.y` is the font's y_max).
        let x_height =
            font.outline(font.glyph_id('x')).map_or(0.55 * units_per_em, |o| o.bounds.min.y.max(o.bounds.max.y));
        Some(Face { font, units_per_em, x_height_per_em: x_height / units_per_em })
    })
    .as_ref()
    .ok_or(ReportError::Font)
}

/// The em size in pixels of a plotters nominal text size.
pub(crate) fn em_px(plotters_size: f64) -> f32 {
    (plotters_size / PLOTTERS_SIZE_PER_EM) as f32
}

/// The plotters nominal text size whose em is `em` pixels.
pub(crate) fn plotters_size(em: f64) -> f64 {
    em * PLOTTERS_SIZE_PER_EM
}

/// The `@font-face` rule declaring the bundled font as a data URI.
pub(crate) fn font_face_css() -> String {
    let data = base64::engine::general_purpose::STANDARD.encode(FONT_TTF);
    format!(
        "@font-face{{font-family:'{FONT_FAMILY}';src:url(data:font/ttf;base64,{data}) \
         format('truetype');font-weight:400;font-style:normal;font-display:block}}"
    )
}

/// Horizontal text alignment relative to the anchor point (as SVG's `text-anchor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Align {
    Start,
    Middle,
    End,
}

/// Vertical placement of the text relative to the anchor point, as plotters-svg places it:
/// `Top` puts the baseline 0.76 em below, `Center` 0.5 ex below, `Bottom` 0.5 ex above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Baseline {
    Top,
    Center,
    Bottom,
}

/// Quarter turns of the text about its anchor, clockwise on screen (as SVG's `rotate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Turn {
    None,
    Quarter,
    Half,
    ThreeQuarters,
}

impl Face {
    fn scale(&self, em: f32) -> PxScale {
        // ab_glyph's scale is the pixel height of ascent − descent, not of the em.
        PxScale::from(em * self.font.height_unscaled() / self.units_per_em)
    }

    /// Advance width in pixels of `text` at `em` pixels per em, with kerning.
    pub(crate) fn width(&self, em: f32, text: &str) -> f32 {
        let font = self.font.as_scaled(self.scale(em));
        let mut width = 0.0;
        let mut prev: Option<GlyphId> = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                width += font.kern(p, id);
            }
            width += font.h_advance(id);
            prev = Some(id);
        }
        width
    }

    /// Rasterises `text` with its anchor at `anchor` (pixels), calling `put(x, y, coverage)`
    /// for every covered pixel (coverage in (0, 1]).
    pub(crate) fn raster(
        &self,
        text: &str,
        em: f32,
        anchor: (i32, i32),
        (align, baseline, turn): (Align, Baseline, Turn),
        mut put: impl FnMut(i32, i32, f32),
    ) {
        let font = self.font.as_scaled(self.scale(em));
        let width = self.width(em, text);
        let mut caret = match align {
            Align::Start => 0.0,
            Align::Middle => -width / 2.0,
            Align::End => -width,
        };
        let ex = self.x_height_per_em * em;
        let base_y = match baseline {
            Baseline::Top => 0.76 * em,
            Baseline::Center => 0.5 * ex,
            Baseline::Bottom => -0.5 * ex,
        };
        let mut prev: Option<GlyphId> = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            let glyph = id.with_scale_and_position(font.scale(), point(caret, base_y));
            if let Some(outlined) = font.outline_glyph(glyph) {
                let bounds = outlined.px_bounds();
                let (x0, y0) = (bounds.min.x as i32, bounds.min.y as i32);
                outlined.draw(|gx, gy, coverage| {
                    if coverage > 0.0 {
                        let (lx, ly) = (x0 + gx as i32, y0 + gy as i32);
                        // The pixel [lx, lx+1]×[ly, ly+1] turned about the anchor.
                        let (tx, ty) = match turn {
                            Turn::None => (lx, ly),
                            Turn::Quarter => (-ly - 1, lx),
                            Turn::Half => (-lx - 1, -ly - 1),
                            Turn::ThreeQuarters => (ly, -lx - 1),
                        };
                        put(anchor.0 + tx, anchor.1 + ty, coverage.min(1.0));
                    }
                });
            }
            caret += font.h_advance(id);
            prev = Some(id);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bundled_font_loads_and_covers_the_report_symbols() {
        let face = face().expect("font");
        for c in "°σµΔ²³−×≤≥±·–—’“”…→✓✗√∞‰αβθΩäöüß".chars() {
            assert_ne!(face.font.glyph_id(c).0, 0, "no glyph for {c:?}");
        }
        // A character outside the subset maps to .notdef: the subset is a subset.
        assert_eq!(face.font.glyph_id('中').0, 0);
    }

    #[test]
    fn x_height_is_dejavus() {
        // DejaVu Sans: x-height 1120 of 2048 units per em.
        let face = face().expect("font");
        assert!((face.x_height_per_em - 1120.0 / 2048.0).abs() < 0.01, "{}", face.x_height_per_em);
    }

    #[test]
    fn width_grows_with_text_and_size() {
        let face = face().expect("font");
        let w1 = face.width(12.0, "1.5 mm");
        assert!(w1 > 20.0 && w1 < 60.0, "{w1}");
        assert!(face.width(24.0, "1.5 mm") > 1.9 * w1);
        assert!(face.width(12.0, "1.5 mm RMS") > w1);
        assert_eq!(face.width(12.0, ""), 0.0);
    }

    #[test]
    fn raster_respects_alignment_and_turns() {
        let face = face().expect("font");
        let bounds = |align, turn| {
            let (mut x0, mut x1, mut y0, mut y1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
            face.raster("Wide text", 20.0, (500, 500), (align, Baseline::Top, turn), |x, y, _| {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            });
            (x0, x1, y0, y1)
        };
        let (x0, x1, y0, y1) = bounds(Align::Start, Turn::None);
        assert!((499..=503).contains(&x0) && x1 > 560 && y0 >= 500 && y1 < 525, "{x0} {x1} {y0} {y1}");
        let (x0, x1, ..) = bounds(Align::End, Turn::None);
        assert!(x1 <= 501 && x0 < 440, "{x0} {x1}");
        let (x0, x1, ..) = bounds(Align::Middle, Turn::None);
        assert!(((x0 + x1) / 2 - 500).abs() <= 2, "{x0} {x1}");
        // Turned a three-quarter turn (as y-axis titles are), the text runs upwards.
        let (x0, x1, y0, y1) = bounds(Align::Start, Turn::ThreeQuarters);
        assert!(y1 <= 503 && y0 < 440 && x0 >= 500 && x1 < 525, "{x0} {x1} {y0} {y1}");
    }

    #[test]
    fn font_face_embeds_the_whole_font() {
        let css = font_face_css();
        assert!(css.starts_with("@font-face{font-family:'Truepose Sans';"));
        let b64 = FONT_TTF.len().div_ceil(3) * 4;
        assert!(css.len() > b64 && css.len() < b64 + 300);
    }
}
