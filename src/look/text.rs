//! Text on the pictures: glyphs of Noto Sans Mono, pre-rasterised with
//! anti-aliasing by the `noto-sans-mono-bitmap` crate (no font file, no
//! system font), and how numbers are written.

use noto_sans_mono_bitmap::{
    get_raster, get_raster_width, FontWeight, RasterHeight, RasterizedChar,
};

/// The faces the pictures use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Font {
    /// Labels and figures.
    Regular,
    /// Headings of a block.
    Bold,
    /// The title.
    Title,
}

impl Font {
    fn parts(self) -> (FontWeight, RasterHeight) {
        match self {
            Font::Regular => (FontWeight::Regular, RasterHeight::Size16),
            Font::Bold => (FontWeight::Bold, RasterHeight::Size16),
            Font::Title => (FontWeight::Bold, RasterHeight::Size20),
        }
    }

    /// Height of a line, in pixels.
    pub fn line(self) -> f64 {
        self.parts().1.val() as f64
    }

    /// Width of one character (the face is monospaced), in pixels.
    pub fn advance(self) -> f64 {
        let (w, h) = self.parts();
        get_raster_width(w, h) as f64
    }

    /// Width of `s`, in pixels.
    pub fn width(self, s: &str) -> f64 {
        self.advance() * s.chars().count() as f64
    }
}

/// The glyph of `c`, or of `?` for a character the font lacks.
pub fn glyph(c: char, font: Font) -> RasterizedChar {
    let (w, h) = font.parts();
    get_raster(c, w, h)
        .or_else(|| get_raster('?', w, h))
        .unwrap_or_else(|| unreachable!("'?' is in the basic Latin range the crate is built with"))
}

/// `v` with three significant digits: fixed notation between 0.01 and
/// 10 000, scientific outside (`1.23e-3`).
pub fn number(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a == 0.0 {
        return "0".to_string();
    }
    if !(0.01..10_000.0).contains(&a) {
        return format!("{v:.2e}");
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}

/// A count with thin groups of three digits: `10 000 000`.
pub fn count(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_have_three_significant_digits() {
        assert_eq!(number(0.0), "0");
        assert_eq!(number(0.012345), "0.0123");
        assert_eq!(number(1.5), "1.50");
        assert_eq!(number(123.456), "123");
        assert_eq!(number(0.00123), "1.23e-3");
        assert_eq!(number(-2.5), "-2.50");
        assert_eq!(count(10_000_000), "10 000 000");
        assert_eq!(count(999), "999");
    }

    #[test]
    fn every_glyph_used_exists() {
        for c in "azAZ09 .,:;()[]%×·±µ²=-+/<>|".chars() {
            let (w, h) = Font::Regular.parts();
            assert!(get_raster(c, w, h).is_some(), "{c}");
        }
        assert_eq!(
            glyph('σ', Font::Regular).width(),
            glyph('?', Font::Regular).width()
        );
    }
}
