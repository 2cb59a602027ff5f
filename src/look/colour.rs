//! Colours: the maps from a value to a colour, and the colour bar or legend
//! that says what each colour means.
//!
//! - Height: viridis (perceptually uniform, readable without colour vision).
//! - Displacement and noise: turbo, blue (small) to red (large): both ends
//!   are dark enough to stand out on the white background, and a point that
//!   moved far shows red as in most point-cloud viewers.
//! - Classes: the usual ASPRS colours (ground brown, vegetation greens,
//!   buildings red, water blue, noise magenta); other codes by hash.
//! - Segments: twenty distinct colours by size rank, strong colours for the
//!   largest segments (the ones a reader looks at), pale ones after;
//!   colours repeat from the 21st segment on.

use super::canvas::{Picture, Rgb};
use super::project::mix;
use super::text::{self, Font};

/// A continuous colour map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Map {
    Viridis,
    Turbo,
}

/// matplotlib's viridis at 17 evenly spaced stops (CC0).
const VIRIDIS: [Rgb; 17] = [
    [0x44, 0x01, 0x54],
    [0x48, 0x18, 0x6a],
    [0x47, 0x2d, 0x7b],
    [0x42, 0x40, 0x86],
    [0x3b, 0x52, 0x8b],
    [0x33, 0x63, 0x8d],
    [0x2c, 0x72, 0x8e],
    [0x26, 0x82, 0x8e],
    [0x21, 0x91, 0x8c],
    [0x1f, 0xa0, 0x88],
    [0x28, 0xae, 0x80],
    [0x3f, 0xbc, 0x73],
    [0x5e, 0xc9, 0x62],
    [0x84, 0xd4, 0x4b],
    [0xad, 0xdc, 0x30],
    [0xd8, 0xe2, 0x19],
    [0xfd, 0xe7, 0x25],
];

impl Map {
    /// The colour at `t` in [0, 1] (clamped).
    pub fn at(self, t: f64) -> Rgb {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        match self {
            Map::Viridis => {
                let x = t * (VIRIDIS.len() - 1) as f64;
                let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
                let f = x - i as f64;
                let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
                [0, 1, 2].map(|c| (f64::from(a[c]) * (1.0 - f) + f64::from(b[c]) * f).round() as u8)
            }
            Map::Turbo => {
                // Google's polynomial fit of turbo (Apache-2.0).
                let poly = |c: [f64; 6]| {
                    let v = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
                    (v.clamp(0.0, 1.0) * 255.0).round() as u8
                };
                [
                    poly([
                        0.13572138,
                        4.61539260,
                        -42.66032258,
                        132.13108234,
                        -152.94239396,
                        59.28637943,
                    ]),
                    poly([
                        0.09140261,
                        2.19418839,
                        4.84296658,
                        -14.18503333,
                        4.27729857,
                        2.82956604,
                    ]),
                    poly([
                        0.10667330,
                        12.64194608,
                        -60.58204836,
                        110.36276771,
                        -89.90310912,
                        27.34824973,
                    ]),
                ]
            }
        }
    }
}

/// Twenty distinct colours (Tableau 20), the ten strong ones first, for
/// segments and unnamed classes.
const PALETTE: [Rgb; 20] = [
    [0x1f, 0x77, 0xb4],
    [0xff, 0x7f, 0x0e],
    [0x2c, 0xa0, 0x2c],
    [0xd6, 0x27, 0x28],
    [0x94, 0x67, 0xbd],
    [0x8c, 0x56, 0x4b],
    [0xe3, 0x77, 0xc2],
    [0x17, 0xbe, 0xcf],
    [0xbc, 0xbd, 0x22],
    [0x7f, 0x7f, 0x7f],
    [0xae, 0xc7, 0xe8],
    [0xff, 0xbb, 0x78],
    [0x98, 0xdf, 0x8a],
    [0xff, 0x98, 0x96],
    [0xc5, 0xb0, 0xd5],
    [0xc4, 0x9c, 0x94],
    [0xf7, 0xb6, 0xd2],
    [0xc7, 0xc7, 0xc7],
    [0xdb, 0xdb, 0x8d],
    [0x9e, 0xda, 0xe5],
];

/// The colour of the segment of size rank `rank` (0: the largest).
pub fn segment_colour(rank: usize) -> Rgb {
    PALETTE[rank % PALETTE.len()]
}

/// The colour of a categorical value by hash.
fn hashed(v: f64) -> Rgb {
    PALETTE[(mix(v.to_bits()) % PALETTE.len() as u64) as usize]
}

/// The colour of an ASPRS class code.
pub fn class_colour(code: u8) -> Rgb {
    match code {
        0 => [0xb4, 0xb4, 0xb4],
        1 => [0x80, 0x80, 0x80],
        2 => [0xa0, 0x52, 0x2d],
        3 => [0x9a, 0xcd, 0x32],
        4 => [0x3c, 0xb0, 0x43],
        5 => [0x00, 0x64, 0x00],
        6 => [0xd6, 0x27, 0x28],
        7 => [0xff, 0x00, 0xff],
        9 => [0x1f, 0x77, 0xb4],
        10 => [0x6a, 0x3d, 0x9a],
        11 => [0x40, 0x40, 0x40],
        17 => [0xff, 0x7f, 0x0e],
        18 => [0xe3, 0x77, 0xc2],
        other => hashed(f64::from(other)),
    }
}

/// What the colours of a picture mean.
#[derive(Clone, Debug)]
pub enum Scale {
    /// Values from `lo` to `hi` through `map`; values beyond are clamped.
    Continuous {
        map: Map,
        lo: f64,
        hi: f64,
        /// What the values are, with their unit: `displacement (m)`.
        label: String,
        /// Said under the bar, e.g. that the top is the 99th percentile.
        note: String,
    },
    /// Class codes, with the number of points of each (all points).
    Classes { counts: Vec<(u8, u64)> },
    /// Segments, ranked by size.
    Segments(Segments),
}

/// Segment ids ranked by their number of points, largest first (ties by
/// id), for colours by rank.
#[derive(Clone, Debug)]
pub struct Segments {
    /// Size rank of each id (by the bits of its value).
    rank: std::collections::HashMap<u64, usize>,
    /// (id, points), largest first.
    sizes: Vec<(f64, u64)>,
}

impl Segments {
    /// Ranks the segment ids in `ids` (one per point; NaN is not counted).
    pub fn of(ids: &[f64]) -> Segments {
        let mut count = std::collections::HashMap::<u64, u64>::new();
        for v in ids.iter().filter(|v| !v.is_nan()) {
            *count.entry(v.to_bits()).or_default() += 1;
        }
        let mut sizes: Vec<(f64, u64)> = count
            .into_iter()
            .map(|(b, n)| (f64::from_bits(b), n))
            .collect();
        sizes.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.total_cmp(&b.0)));
        let rank = sizes
            .iter()
            .enumerate()
            .map(|(r, &(id, _))| (id.to_bits(), r))
            .collect();
        Segments { rank, sizes }
    }

    /// How many distinct segments.
    pub fn len(&self) -> usize {
        self.sizes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sizes.is_empty()
    }

    fn colour(&self, v: f64) -> Rgb {
        self.rank
            .get(&v.to_bits())
            .map_or(hashed(v), |&r| segment_colour(r))
    }
}

impl Scale {
    /// The colour of value `v`.
    pub fn colour(&self, v: f64) -> Rgb {
        match self {
            Scale::Continuous { map, lo, hi, .. } => {
                let span = hi - lo;
                map.at(if span > 0.0 { (v - lo) / span } else { 0.5 })
            }
            Scale::Classes { .. } => class_colour(v.clamp(0.0, 255.0) as u8),
            Scale::Segments(s) => s.colour(v),
        }
    }

    /// Draws the bar or legend in the column at `x` (width `w`) from `y`
    /// down; returns the height used.
    pub fn draw(&self, pic: &mut Picture, x: f64, y: f64, w: f64, bar_height: f64) -> f64 {
        const INK: Rgb = [0x20, 0x20, 0x20];
        let line = Font::Regular.line() + 2.0;
        match self {
            Scale::Continuous {
                map,
                lo,
                hi,
                label,
                note,
            } => {
                pic.text(x, y, label, Font::Bold, INK);
                let top = y + line + 6.0;
                let bar_w = 22.0;
                let rows = bar_height.max(1.0) as usize;
                for r in 0..rows {
                    let t = 1.0 - r as f64 / (rows - 1).max(1) as f64;
                    pic.fill(x, top + r as f64, bar_w, 1.0, map.at(t));
                }
                pic.outline(x, top, bar_w, bar_height, INK);
                for (v, tick) in ticks(*lo, *hi) {
                    let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
                    let ty = (top + (1.0 - t) * (bar_height - 1.0)).round();
                    pic.fill(x + bar_w, ty, 5.0, 1.0, INK);
                    let half = 0.5 * Font::Regular.line();
                    pic.text(x + bar_w + 8.0, ty - half, &tick, Font::Regular, INK);
                }
                let mut used = line + 6.0 + bar_height + 6.0;
                for part in wrap(note, w, Font::Regular) {
                    pic.text(x, y + used, &part, Font::Regular, INK);
                    used += line;
                }
                used
            }
            Scale::Classes { counts } => {
                pic.text(x, y, "class (points)", Font::Bold, INK);
                let mut used = line + 4.0;
                for &(code, n) in counts {
                    let swatch = Font::Regular.line() - 4.0;
                    pic.fill(x, y + used + 2.0, swatch, swatch, class_colour(code));
                    let name = crate::info::class_name(code).unwrap_or("");
                    let label = format!("{code:>2} {name}");
                    pic.text(x + swatch + 6.0, y + used, &label, Font::Regular, INK);
                    let n = text::count(n);
                    let right = x + w - Font::Regular.width(&n);
                    pic.text(right, y + used, &n, Font::Regular, INK);
                    used += line;
                }
                used
            }
            Scale::Segments(segs) => {
                pic.text(x, y, "segment (points)", Font::Bold, INK);
                let mut used = line + 4.0;
                // The largest segments, in their colours.
                for (r, &(id, n)) in segs.sizes.iter().take(LEGEND_SEGMENTS).enumerate() {
                    let swatch = Font::Regular.line() - 4.0;
                    pic.fill(x, y + used + 2.0, swatch, swatch, segment_colour(r));
                    pic.text(
                        x + swatch + 6.0,
                        y + used,
                        &format!("{id}"),
                        Font::Regular,
                        INK,
                    );
                    let n = text::count(n);
                    pic.text(
                        x + w - Font::Regular.width(&n),
                        y + used,
                        &n,
                        Font::Regular,
                        INK,
                    );
                    used += line;
                }
                let s = format!(
                    "{} segments, coloured by size (colours repeat after {})",
                    text::count(segs.len() as u64),
                    PALETTE.len()
                );
                for part in wrap(&s, w, Font::Regular) {
                    pic.text(x, y + used, &part, Font::Regular, INK);
                    used += line;
                }
                used
            }
        }
    }
}

/// Segments listed in the legend.
const LEGEND_SEGMENTS: usize = 8;

/// Round tick values between `lo` and `hi` with their labels: steps of 1,
/// 2 or 5 × 10ⁿ, three to seven of them, labelled alike (`0.02`, `0.04`;
/// `2e-5`, `4e-5`).
pub fn ticks(lo: f64, hi: f64) -> Vec<(f64, String)> {
    let span = hi - lo;
    if !span.is_finite() || span <= 0.0 {
        return vec![(lo, text::number(lo))];
    }
    let e = (span / 5.0).log10().floor() as i32;
    let mag = 10f64.powi(e);
    let m = [1i64, 2, 5, 10]
        .into_iter()
        .find(|&m| span / (m as f64 * mag) <= 7.0)
        .unwrap_or(10);
    let step = m as f64 * mag;
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    // k·m·10^e as one rounding of an integer ratio, so that ticks read
    // 0.6 and not 0.6000000000000001.
    let at = |k: i64| {
        if e < 0 {
            (k * m) as f64 / 10f64.powi(-e)
        } else {
            (k * m) as f64 * mag
        }
    };
    let label = |v: f64| {
        if e >= -4 {
            format!("{v:.*}", (-e).max(0) as usize)
        } else if v == 0.0 {
            "0".to_string()
        } else {
            format!("{v:e}")
        }
    };
    (first..=last).map(|k| (at(k), label(at(k)))).collect()
}

/// `s` cut at spaces into lines no wider than `w` pixels.
pub fn wrap(s: &str, w: f64, font: Font) -> Vec<String> {
    let max = ((w / font.advance()).floor() as usize).max(1);
    let mut lines: Vec<String> = Vec::new();
    let mut cur = String::new();
    for word in s.split_whitespace() {
        if !cur.is_empty() && cur.chars().count() + 1 + word.chars().count() > max {
            lines.push(std::mem::take(&mut cur));
        }
        if !cur.is_empty() {
            cur.push(' ');
        }
        cur.push_str(word);
    }
    if !cur.is_empty() {
        lines.push(cur);
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_run_from_their_first_to_their_last_colour() {
        assert_eq!(Map::Viridis.at(0.0), VIRIDIS[0]);
        assert_eq!(Map::Viridis.at(1.0), VIRIDIS[16]);
        assert_eq!(Map::Viridis.at(2.0), VIRIDIS[16]);
        let [r0, _, b0] = Map::Turbo.at(0.15);
        let [r1, _, b1] = Map::Turbo.at(0.9);
        assert!(b0 > r0 && r1 > b1, "turbo runs from blue to red");
    }

    #[test]
    fn ticks_are_round_and_inside() {
        let values = |t: Vec<(f64, String)>| t.into_iter().map(|(v, _)| v).collect::<Vec<_>>();
        let labels = |t: Vec<(f64, String)>| t.into_iter().map(|(_, l)| l).collect::<Vec<_>>();
        assert_eq!(values(ticks(0.0, 1.0)), vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
        assert_eq!(
            labels(ticks(0.0, 0.0137)),
            vec!["0.000", "0.002", "0.004", "0.006", "0.008", "0.010", "0.012"]
        );
        assert_eq!(
            labels(ticks(0.0, 5e-5)),
            vec!["0", "1e-5", "2e-5", "3e-5", "4e-5", "5e-5"]
        );
        assert_eq!(labels(ticks(20.0, 56.0)), vec!["20", "30", "40", "50"]);
        assert_eq!(values(ticks(3.0, 3.0)), vec![3.0]);
    }

    #[test]
    fn segments_are_coloured_by_size_rank() {
        let s = Segments::of(&[5.0, 7.0, 7.0, 7.0, 5.0, 9.0, f64::NAN]);
        assert_eq!(s.len(), 3);
        assert_eq!(s.colour(7.0), PALETTE[0]);
        assert_eq!(s.colour(5.0), PALETTE[1]);
        assert_eq!(s.colour(9.0), PALETTE[2]);
    }

    #[test]
    fn wrap_keeps_words_whole() {
        let w = Font::Regular.advance() * 10.0;
        assert_eq!(
            wrap("one two three four", w, Font::Regular),
            vec!["one two", "three four"]
        );
    }
}
