//! The picture being drawn: an opaque RGB canvas over a `tiny_skia`
//! pixmap, with the few primitives the quick look needs (filled and
//! outlined rectangles, pixel blends, text) and PNG output.

use super::text::{self, Font};
use crate::{Error, Result};
use std::path::Path;
use tiny_skia::{Color, Paint, Pixmap, PremultipliedColorU8, Rect, Transform};

/// An RGB colour.
pub type Rgb = [u8; 3];

/// A finished picture.
#[derive(Clone)]
pub struct Picture {
    pixmap: Pixmap,
}

impl std::fmt::Debug for Picture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Picture")
            .field("width", &self.width())
            .field("height", &self.height())
            .finish()
    }
}

impl Picture {
    /// A picture of one colour; `None` if a side is 0.
    pub(crate) fn new(width: u32, height: u32, background: Rgb) -> Option<Picture> {
        let mut pixmap = Pixmap::new(width, height)?;
        let [r, g, b] = background;
        pixmap.fill(Color::from_rgba8(r, g, b, 255));
        Some(Picture { pixmap })
    }

    pub fn width(&self) -> u32 {
        self.pixmap.width()
    }

    pub fn height(&self) -> u32 {
        self.pixmap.height()
    }

    /// The colour at `(x, y)`, if inside.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        let p = self.pixmap.pixel(x, y)?.demultiply();
        Some([p.red(), p.green(), p.blue()])
    }

    /// The picture as PNG bytes.
    pub fn png(&self) -> Result<Vec<u8>> {
        self.pixmap
            .encode_png()
            .map_err(|e| Error::Picture(e.to_string()))
    }

    /// Writes the picture as a PNG file; the path must end in `.png` (so
    /// that a slip of `-o` cannot replace a point cloud).
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let png = path.extension().and_then(|e| e.to_str());
        if !png.is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            return Err(Error::InvalidParameter {
                name: "output",
                what: format!(
                    "{}: pictures are written as PNG; give a .png path",
                    path.display()
                ),
            });
        }
        std::fs::write(path, self.png()?).map_err(|e| Error::io(path, e))
    }

    /// Fills the rectangle (clipped to the picture).
    pub(crate) fn fill(&mut self, x: f64, y: f64, w: f64, h: f64, colour: Rgb) {
        let Some(rect) = Rect::from_xywh(x as f32, y as f32, w as f32, h as f32) else {
            return;
        };
        let mut paint = Paint::default();
        let [r, g, b] = colour;
        paint.set_color_rgba8(r, g, b, 255);
        paint.anti_alias = false;
        self.pixmap
            .fill_rect(rect, &paint, Transform::identity(), None);
    }

    /// A one-pixel outline just inside the rectangle.
    pub(crate) fn outline(&mut self, x: f64, y: f64, w: f64, h: f64, colour: Rgb) {
        self.fill(x, y, w, 1.0, colour);
        self.fill(x, y + h - 1.0, w, 1.0, colour);
        self.fill(x, y, 1.0, h, colour);
        self.fill(x + w - 1.0, y, 1.0, h, colour);
    }

    /// Mixes `colour` into the pixel at `(x, y)` with weight `t` in [0, 1].
    pub(crate) fn blend(&mut self, x: usize, y: usize, colour: Rgb, t: f64) {
        let (w, h) = (self.width() as usize, self.height() as usize);
        if x >= w || y >= h {
            return;
        }
        let px = &mut self.pixmap.pixels_mut()[y * w + x];
        let old = [px.red(), px.green(), px.blue()];
        let mix = |a: u8, b: u8| (f64::from(a) * (1.0 - t) + f64::from(b) * t).round() as u8;
        let [r, g, b] = [0, 1, 2].map(|c| mix(old[c], colour[c]));
        if let Some(p) = PremultipliedColorU8::from_rgba(r, g, b, 255) {
            *px = p;
        }
    }

    /// Writes `s` with its top-left corner at `(x, y)`; returns its width.
    pub(crate) fn text(&mut self, x: f64, y: f64, s: &str, font: Font, colour: Rgb) -> f64 {
        let mut cx = x.round() as i64;
        let top = y.round() as i64;
        for c in s.chars() {
            let glyph = text::glyph(c, font);
            for (gy, row) in glyph.rows().enumerate() {
                for (gx, &a) in row.iter().enumerate() {
                    let (px, py) = (cx + gx as i64, top + gy as i64);
                    if a > 0 && px >= 0 && py >= 0 {
                        self.blend(px as usize, py as usize, colour, f64::from(a) / 255.0);
                    }
                }
            }
            cx += glyph.width() as i64;
        }
        cx as f64 - x.round()
    }
}
