//! Where everything goes on the picture: a title band; a grid of panels,
//! one column per file (before, after) and one row per view (top view
//! above, cross-section below); on the right the colour bar or legend, the
//! figures, and how a pixel's colour was chosen.

use super::canvas::{Picture, Rgb};
use super::colour::{wrap, Scale};
use super::project::{axis_name, View, ViewKind};
use super::raster::{choose_cell, shade, Bins, Placement, Rule};
use super::text::{self, Font};
use super::Figures;
use crate::core::geom::Vec3;

const BACKGROUND: Rgb = [0xff, 0xff, 0xff];
const INK: Rgb = [0x20, 0x20, 0x20];
const FRAME: Rgb = [0xa0, 0xa0, 0xa0];
const MARGIN: f64 = 12.0;
/// Share of the panels' height the top view gets; the section has the rest.
const TOP_SHARE: f64 = 0.6;

/// One file's points and the values each view colours them by.
pub struct Column<'a> {
    /// "before", "after".
    pub name: &'static str,
    pub points: &'a [Vec3],
    /// Per view: the indices drawn and their values.
    pub drawn: [(&'a [u32], Vec<f64>); 2],
}

/// Everything the picture shows.
pub struct Sheet<'a> {
    pub title: String,
    pub subtitle: String,
    pub views: &'a [View; 2],
    pub columns: Vec<Column<'a>>,
    pub scale: &'a Scale,
    pub rule: Rule,
    pub figures: &'a Figures,
    /// The unit's symbol, or "" when the file does not say.
    pub unit: &'a str,
}

/// Draws the sheet on a `width × height` picture.
pub fn draw(sheet: &Sheet<'_>, width: u32, height: u32) -> Option<Picture> {
    let mut pic = Picture::new(width, height, BACKGROUND)?;
    let (w, h) = (f64::from(width), f64::from(height));
    let line = Font::Regular.line() + 2.0;

    let title_w = w - 2.0 * MARGIN;
    pic.text(
        MARGIN,
        MARGIN,
        &clip(&sheet.title, title_w, Font::Title),
        Font::Title,
        INK,
    );
    let sub_y = MARGIN + Font::Title.line() + 4.0;
    pic.text(
        MARGIN,
        sub_y,
        &clip(&sheet.subtitle, title_w, Font::Regular),
        Font::Regular,
        INK,
    );
    let top = sub_y + line + 8.0;

    let side_w = (0.22 * w).clamp(210.0, 320.0);
    let side_x = w - MARGIN - side_w;
    let grid_w = side_x - 2.0 * MARGIN;
    let grid_h = h - top - MARGIN;
    let ncol = sheet.columns.len() as f64;
    let col_w = ((grid_w - (ncol - 1.0) * MARGIN) / ncol).floor();
    let row_h = [
        (TOP_SHARE * (grid_h - MARGIN)).floor(),
        ((1.0 - TOP_SHARE) * (grid_h - MARGIN)).floor(),
    ];
    let row_y = [top, top + row_h[0] + MARGIN];

    for (v, view) in sheet.views.iter().enumerate() {
        let frame_h = row_h[v] - line;
        let (pw, ph) = ((col_w - 2.0).max(1.0), (frame_h - 2.0).max(1.0));
        let place = placement(view, &sheet.columns[0], pw as usize, ph as usize);
        // The bin size and full-strength count come from the first column,
        // so that before and after are drawn alike.
        let first = &sheet.columns[0];
        let (idx, vals) = &first.drawn[v];
        let base =
            choose_cell(|cell| Bins::of(first.points, idx, vals, view, &place, cell, sheet.rule));
        let full = base.full_density();
        for (c, col) in sheet.columns.iter().enumerate() {
            let x = MARGIN + c as f64 * (col_w + MARGIN);
            let y = row_y[v];
            let label = panel_label(col.name, view, &place, sheet.unit);
            pic.text(
                x,
                y,
                &clip(&label, col_w, Font::Regular),
                Font::Regular,
                INK,
            );
            pic.outline(x, y + line, col_w, frame_h, FRAME);
            let bins = if c == 0 {
                base.clone()
            } else {
                let (idx, vals) = &col.drawn[v];
                Bins::of(col.points, idx, vals, view, &place, base.cell, sheet.rule)
            };
            paint(
                &mut pic,
                &bins,
                x + 1.0,
                y + line + 1.0,
                &place,
                sheet.scale,
                full,
            );
        }
    }

    // The side column: scale, figures, how pixels were chosen.
    let mut y = top;
    let bar_h = (0.3 * h).clamp(80.0, 320.0);
    y += sheet.scale.draw(&mut pic, side_x, y, side_w, bar_h) + 12.0;
    for (font, row) in figure_lines(sheet.figures, sheet.unit) {
        pic.text(side_x, y, &row, font, INK);
        y += line;
    }
    y += 8.0;
    let how = match sheet.rule {
        Rule::Mean => "pixel colour: the mean of its points' values",
        Rule::Max => "pixel colour: the largest value among its points",
        Rule::Nearest => "pixel colour: its point nearest the viewer",
    };
    let notes = format!("{how}; pale to full colour: few points to many (log of the count).");
    for part in wrap(&notes, side_w, Font::Regular) {
        if y + line > h - MARGIN {
            break;
        }
        pic.text(side_x, y, &part, Font::Regular, INK);
        y += line;
    }
    Some(pic)
}

/// How the view's extent sits in its panel. The section's height range is
/// that of the points in the slab, not of the whole scan.
fn placement(view: &View, first: &Column<'_>, w: usize, h: usize) -> Placement {
    let up = match view.kind {
        ViewKind::Top => view.range[1],
        ViewKind::Section => {
            let (idx, _) = &first.drawn[1];
            let mut r = [f64::INFINITY, f64::NEG_INFINITY];
            for &i in *idx {
                let z = first.points[i as usize][view.up];
                r = [r[0].min(z), r[1].max(z)];
            }
            if r[0] <= r[1] {
                r
            } else {
                view.range[1]
            }
        }
    };
    Placement::fit(view.range[0], up, w, h, view.kind == ViewKind::Section)
}

/// "before · top view" or "after · section at y = 0.5 ± 0.005, vertical ×12".
fn panel_label(name: &str, view: &View, place: &Placement, unit: &str) -> String {
    match (view.kind, view.slab_centre()) {
        (ViewKind::Section, Some((c, half))) => {
            let ex = place.exaggeration();
            let stretch = if ex > 1.01 {
                format!(", vertical ×{}", text::number(ex))
            } else {
                String::new()
            };
            // The centre to the half-thickness's precision: UTM centres
            // need all their digits.
            let decimals = (2 - half.abs().log10().floor() as i32).max(0) as usize;
            format!(
                "{name} · section {} = {c:.decimals$} ± {}{}, along {}{stretch}",
                axis_name(view.depth),
                text::number(half),
                unit_suffix(unit),
                axis_name(view.across),
            )
        }
        _ => format!("{name} · top view (x right, y up)"),
    }
}

fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

/// Paints the bins into the panel whose drawing area starts at `(x0, y0)`.
fn paint(
    pic: &mut Picture,
    bins: &Bins,
    x0: f64,
    y0: f64,
    place: &Placement,
    scale: &Scale,
    full: u32,
) {
    let (x0, y0) = (x0 as usize, y0 as usize);
    for r in 0..bins.rows {
        for c in 0..bins.cols {
            let k = r * bins.cols + c;
            let (n, v) = (bins.count[k], bins.value[k]);
            if n == 0 || !v.is_finite() {
                continue;
            }
            let colour = scale.colour(v);
            let t = shade(bins.density(k), full);
            for dy in 0..bins.cell {
                for dx in 0..bins.cell {
                    let (px, py) = (c * bins.cell + dx, r * bins.cell + dy);
                    if px < place.width && py < place.height {
                        pic.blend(x0 + px, y0 + py, colour, t);
                    }
                }
            }
        }
    }
}

/// The figures block, one line each: headings bold, figures regular.
fn figure_lines(f: &Figures, unit: &str) -> Vec<(Font, String)> {
    let u = unit_suffix(unit);
    let fig = |s: String| (Font::Regular, s);
    let heading = |s: &str| (Font::Bold, s.to_string());
    let mut out = vec![
        fig(format!("points: {}", text::count(f.points as u64))),
        fig(format!(
            "drawn: {} top, {} section",
            text::count(f.drawn[0] as u64),
            text::count(f.drawn[1] as u64)
        )),
    ];
    if let Some(d) = &f.displacement {
        let pct = if f.points > 0 {
            100.0 * d.moved as f64 / f.points as f64
        } else {
            0.0
        };
        out.push(fig(format!(
            "moved: {} ({pct:.1} %)",
            text::count(d.moved as u64)
        )));
        out.push(heading("displacement"));
        out.push(fig(format!("  p99  {}{u}", text::number(d.p99))));
        out.push(fig(format!("  max  {}{u}", text::number(d.max))));
    }
    out.push(heading("noise sigma (estimated)"));
    let sigma = |s: Option<f64>| s.map_or("-".to_string(), |s| format!("{}{u}", text::number(s)));
    if f.sigma_after.is_some() {
        out.push(fig(format!("  before  {}", sigma(f.sigma_before))));
        out.push(fig(format!("  after   {}", sigma(f.sigma_after))));
    } else {
        out.push(fig(format!("  {}", sigma(f.sigma_before))));
    }
    out
}

/// `s`, cut with "..." to fit `w` pixels.
fn clip(s: &str, w: f64, font: Font) -> String {
    let max = (w / font.advance()).floor() as usize;
    if s.chars().count() <= max {
        return s.to_string();
    }
    let keep: String = s.chars().take(max.saturating_sub(3)).collect();
    format!("{keep}...")
}
