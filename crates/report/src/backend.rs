//! A plotters backend wrapper that typesets with the bundled font. Text sizes are measured from
//! the font at the em plotters-svg writes, for both backends; on a bitmap the text is also
//! rasterised here, placed by the same anchor rules as plotters-svg's `<text>` (plotters' own
//! `ab_glyph` drawing ignores glyph side bearings and uses a different em, so PNG and SVG would
//! not match). Everything else is passed through unchanged.

use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind, FontTransform,
};

use crate::font::{Align, Baseline, Turn, em_px, face};

/// The wrapped backend; `raster_text` is true for bitmaps.
pub(crate) struct Typeset<B> {
    inner: B,
    raster_text: bool,
}

impl<B: DrawingBackend> Typeset<B> {
    /// Wraps a vector backend: its text stays text.
    pub(crate) fn vector(inner: B) -> Self {
        Self { inner, raster_text: false }
    }

    /// Wraps a bitmap backend: text is rasterised from the bundled font.
    pub(crate) fn bitmap(inner: B) -> Self {
        Self { inner, raster_text: true }
    }
}

/// The font failed to load (already reported as `ReportError::Font` by the caller's check).
#[derive(Debug)]
struct FontUnavailable;

impl std::fmt::Display for FontUnavailable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the bundled font is unavailable")
    }
}

impl std::error::Error for FontUnavailable {}

impl<B: DrawingBackend> DrawingBackend for Typeset<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        let face = face().map_err(|_| DrawingErrorKind::FontError(Box::new(FontUnavailable)))?;
        let em = em_px(style.size());
        let width = face.width(em, text).ceil() as u32;
        let height = em.ceil() as u32;
        Ok(match style.transform() {
            FontTransform::Rotate90 | FontTransform::Rotate270 => (height, width),
            FontTransform::None | FontTransform::Rotate180 => (width, height),
        })
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        if !self.raster_text {
            return self.inner.draw_text(text, style, pos);
        }
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let face = face().map_err(|_| DrawingErrorKind::FontError(Box::new(FontUnavailable)))?;
        let anchor = style.anchor();
        let align = match anchor.h_pos {
            HPos::Left => Align::Start,
            HPos::Center => Align::Middle,
            HPos::Right => Align::End,
        };
        let baseline = match anchor.v_pos {
            VPos::Top => Baseline::Top,
            VPos::Center => Baseline::Center,
            VPos::Bottom => Baseline::Bottom,
        };
        let turn = match style.transform() {
            FontTransform::None => Turn::None,
            FontTransform::Rotate90 => Turn::Quarter,
            FontTransform::Rotate180 => Turn::Half,
            FontTransform::Rotate270 => Turn::ThreeQuarters,
        };
        let mut result = Ok(());
        let inner = &mut self.inner;
        face.raster(text, em_px(style.size()), pos, (align, baseline, turn), |x, y, c| {
            if result.is_ok() {
                let pixel = BackendColor { alpha: color.alpha * f64::from(c), rgb: color.rgb };
                result = inner.draw_pixel((x, y), pixel);
            }
        });
        result
    }
}
