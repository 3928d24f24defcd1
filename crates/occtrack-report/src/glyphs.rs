//! Text on the bitmap figures, drawn with each glyph at its own left side bearing.
//!
//! plotters (0.3.7) draws a glyph of its `ab_glyph` font backend with the left edge of its
//! outline at the pen position, dropping the glyph's left side bearing, so the gaps between
//! letters vary with the letters ("fig ure", "qu adrotors"). [`Glyphs`] wraps a drawing backend
//! and draws text itself with `ab_glyph`: each glyph outlined at its pen position (so its
//! bearing and sub-pixel offset are kept), advanced by its advance width and the font's kerning.
//! Everything else (the layout box of the anchors, the vertical placement, rotation, clipping
//! and the colour's coverage mix) is as plotters' default `draw_text`, and every other drawing
//! call goes to the wrapped backend unchanged. The SVG figures are not affected: they carry
//! their text as text.

use ab_glyph::{Font, FontRef, ScaleFont};
use plotters::prelude::DrawingBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind};

/// A backend whose text is drawn glyph by glyph with the embedded font (see the module docs).
pub struct Glyphs<B> {
    inner: B,
    font: FontRef<'static>,
}

impl<B> Glyphs<B> {
    /// `inner` with its text drawn here.
    pub fn new(inner: B) -> Self {
        Self { inner, font: FontRef::try_from_slice(ttf_noto_sans::REGULAR).expect("the embedded font parses") }
    }
}

/// Calls `pixel(x, y, coverage)` for every pixel of `text` at `size` px, with plotters'
/// coordinates: x from the pen's start, the baseline at y = size / 2.
fn rasterize(font: &FontRef<'_>, size: f64, text: &str, mut pixel: impl FnMut(i32, i32, f32)) {
    let scaled = font.as_scaled(size as f32);
    let mut pen = 0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = prev {
            pen += scaled.kern(p, id);
        }
        prev = Some(id);
        let glyph = id.with_scale_and_position(size as f32, ab_glyph::point(pen, 0.0));
        if let Some(outline) = scaled.outline_glyph(glyph) {
            // The bounds are whole pixels; the baseline may not be (odd sizes), so the row is
            // floored: `as` truncates towards zero, which rounds a glyph whose top row is above
            // y = 0 the other way from one whose top row is below, and at 11 px put "t", "d"
            // and "l" one row below "a", "c" and "x".
            let bounds = outline.px_bounds();
            let (x0, y0) = (bounds.min.x.floor() as i32, (size as f32 / 2.0 + bounds.min.y).floor() as i32);
            outline.draw(|x, y, coverage| pixel(x as i32 + x0, y as i32 + y0, coverage));
        }
        pen += scaled.h_advance(id);
    }
}

impl<B: DrawingBackend> DrawingBackend for Glyphs<B> {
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
        (iw, ih): (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, (iw, ih), src)
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        self.inner.estimate_text_size(text, style)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let ((min_x, min_y), (max_x, max_y)) =
            style.layout_box(text).map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let transform = style.transform();
        let (w, h) = self.get_size();
        let mut result = Ok(());
        let font = self.font.clone();
        rasterize(&font, style.size(), text, |x, y, coverage| {
            if result.is_err() {
                return;
            }
            let (x, y) = transform.transform(x + dx - min_x, y + dy - min_y);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if x >= 0 && x < w as i32 && y >= 0 && y < h as i32 {
                let mixed = BackendColor { alpha: color.alpha * f64::from(coverage), rgb: color.rgb };
                result = self.inner.draw_pixel((x, y), mixed);
            }
        });
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The columns a text's pixels cover.
    fn columns(text: &str) -> Vec<i32> {
        let font = FontRef::try_from_slice(ttf_noto_sans::REGULAR).unwrap();
        let mut xs = Vec::new();
        rasterize(&font, 40.0, text, |x, _, c| {
            if c > 0.5 {
                xs.push(x);
            }
        });
        xs.sort_unstable();
        xs.dedup();
        xs
    }

    /// The lowest row each glyph of `text` covers (by more than 0.3: a thin stem such as 'l'
    /// at 11 px covers no pixel by half), glyph by glyph.
    fn bottoms(size: f64, text: &str) -> Vec<i32> {
        let font = FontRef::try_from_slice(ttf_noto_sans::REGULAR).unwrap();
        text.chars()
            .map(|c| {
                let mut bottom = i32::MIN;
                rasterize(&font, size, &c.to_string(), |_, y, cov| {
                    if cov > 0.3 {
                        bottom = bottom.max(y);
                    }
                });
                bottom
            })
            .collect()
    }

    #[test]
    fn letters_on_the_baseline_end_on_one_row() {
        // Letters without descenders stand on the baseline, whatever their height: at every
        // size, odd ones included (a half-pixel baseline), they end on the same pixel row, as
        // they do in the text of a figure. Measured glyph by glyph, independently of the pen.
        for size in [11.0, 12.0, 13.0, 15.0, 20.0, 25.0] {
            let rows = bottoms(size, "actdlxz");
            assert!(rows.iter().all(|r| *r == rows[0]), "size {size}: {rows:?}");
        }
    }

    #[test]
    fn each_glyph_keeps_its_side_bearing() {
        // A glyph alone starts at its left side bearing, not at the pen (an 'l' of Noto Sans at
        // 40 px has a bearing of a few pixels).
        let font = FontRef::try_from_slice(ttf_noto_sans::REGULAR).unwrap();
        let scaled = font.as_scaled(40.0);
        let lsb = scaled.h_side_bearing(scaled.glyph_id('l'));
        assert!(lsb > 2.0, "{lsb}");
        assert_eq!(columns("l")[0], lsb.floor() as i32);
        // The second 'l' of "ll" is the first shifted by the advance: it starts at the pen plus
        // its bearing (without the bearing it would start lsb > 2 px early).
        let one = columns("l");
        let adv = scaled.h_advance(scaled.glyph_id('l'));
        let second: Vec<i32> = columns("ll").into_iter().filter(|x| *x > *one.last().unwrap()).collect();
        assert_eq!(second.len(), one.len());
        assert!(((second[0] - one[0]) as f32 - adv).abs() <= 1.0, "{second:?} {one:?} {adv}");
    }
}
