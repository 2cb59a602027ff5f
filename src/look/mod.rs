//! Quick-look pictures of a scan: a top view and a cross-section (a thin
//! vertical slab through the middle, along the scan's longest horizontal
//! axis, seen from the side), before beside after when there is a denoised
//! file, coloured by a per-point value, with a colour bar or legend and the
//! figures that matter (points, points moved, p99 and max displacement, the
//! estimated noise σ) printed on the picture.
//!
//! [`render`] takes positions and values and returns a [`Look`] (the
//! picture and its figures); [`from_files`] reads the files, takes from
//! them the values the colouring needs, and renders.
//!
//! The files:
//! - [`project`]: the two views, the slab, the deterministic subsample.
//! - [`raster`]: points to pixel bins (a density, not overdraw).
//! - [`values`]: displacement, local noise, quantiles.
//! - [`colour`]: colour maps, the colour bar and legends.
//! - [`layout`]: where panels, bar and figures go.
//! - [`canvas`], [`text`]: drawing, glyphs, PNG output.

pub mod canvas;
pub mod colour;
mod layout;
pub mod project;
pub mod raster;
pub mod text;
pub mod values;

pub use canvas::Picture;

use crate::core::geom::Vec3;
use crate::core::Aabb;
use crate::{io, Error, Result};
use colour::{Map, Scale};
use raster::Rule;
use std::path::Path;

/// What the points are coloured by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Colouring {
    /// |OUT − IN| per point (or a `displacement` field of IN).
    Displacement,
    /// The `segment` field written by `denoise --write-segment`.
    Segment,
    /// LAS classification, or a PLY `class` / `classification` property.
    Class,
    /// Each point's local noise: RMS distance from the PCA plane of its 16
    /// nearest neighbours.
    Noise,
    /// z.
    Height,
}

impl Colouring {
    fn name(self) -> &'static str {
        match self {
            Colouring::Displacement => "displacement",
            Colouring::Segment => "segment",
            Colouring::Class => "class",
            Colouring::Noise => "local noise",
            Colouring::Height => "height",
        }
    }

    /// What a pixel bin keeps of its points' values (see [`raster`]).
    fn rule(self) -> Rule {
        match self {
            Colouring::Displacement | Colouring::Noise => Rule::Mean,
            Colouring::Height => Rule::Max,
            Colouring::Segment | Colouring::Class => Rule::Nearest,
        }
    }
}

/// How the picture is made.
#[derive(Clone, Debug)]
pub struct Options {
    /// Size of the picture, in pixels.
    pub width: u32,
    pub height: u32,
    /// `None`: displacement when there is an after, else height.
    pub colouring: Option<Colouring>,
    /// At most about this many points are drawn per panel; beyond, a
    /// deterministic subsample. A 1600 × 1000 picture has about 300 000
    /// pixels per panel: two million points are seven per pixel, enough
    /// that almost no pixel of a covered area is left empty by chance
    /// (with three, one in twenty is).
    pub max_points: usize,
    /// Thickness of the cross-section's slab, as a fraction of the scan's
    /// shorter horizontal extent. `None`: [`SLAB_SPACINGS`] estimated point
    /// spacings, thin enough that a roof or a crease keeps its profile and
    /// thick enough that the profile is a line of points, not a dotted one
    /// (1 % of the extent when the spacing cannot be estimated).
    pub slab: Option<f64>,
}

/// The default slab thickness, in estimated point spacings.
pub const SLAB_SPACINGS: f64 = 4.0;

impl Default for Options {
    fn default() -> Self {
        Options {
            width: 1600,
            height: 1000,
            colouring: None,
            max_points: 2_000_000,
            slab: None,
        }
    }
}

/// Smallest and largest picture side.
pub const MIN_SIDE: u32 = 480;
pub const MAX_SIDE: u32 = 8192;

impl Options {
    /// [`Error::InvalidParameter`] for a size out of
    /// [`MIN_SIDE`]..=[`MAX_SIDE`], no points to draw, or a slab fraction
    /// outside (0, 1].
    pub fn validate(&self) -> Result<()> {
        let bad = |name, what: String| Err(Error::InvalidParameter { name, what });
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIDE..=MAX_SIDE).contains(&v) {
                return bad(name, format!("{v} pixels; give {MIN_SIDE} to {MAX_SIDE}"));
            }
        }
        if self.max_points == 0 {
            return bad("max_points", "0; at least one point must be drawn".into());
        }
        if let Some(s) = self.slab.filter(|s| !(*s > 0.0 && *s <= 1.0)) {
            return bad("slab", format!("{s}; give a fraction in (0, 1]"));
        }
        Ok(())
    }
}

/// The points to draw and what they are coloured by.
#[derive(Clone, Debug)]
pub struct Scene<'a> {
    pub before: &'a [Vec3],
    /// The same points after denoising, in the same order.
    pub after: Option<&'a [Vec3]>,
    pub colouring: Colouring,
    /// One value per point, for the colourings that read them from a file:
    /// class codes, segment ids, or (without `after`) displacements.
    pub field: Option<&'a [f64]>,
    /// The first line of the picture (e.g. the file names).
    pub title: String,
    /// The length unit's symbol (`m`), or "" when unknown.
    pub unit: String,
}

/// How far points moved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moved {
    /// Points whose displacement is above zero.
    pub moved: usize,
    pub p99: f64,
    pub max: f64,
}

/// The figures printed on the picture.
#[derive(Clone, Debug, PartialEq)]
pub struct Figures {
    pub points: usize,
    /// Points drawn in the top view and in the section (per panel).
    pub drawn: [usize; 2],
    /// With an after (or a displacement field).
    pub displacement: Option<Moved>,
    /// [`crate::core::estimate_noise`] of before and after.
    pub sigma_before: Option<f64>,
    pub sigma_after: Option<f64>,
}

/// A rendered quick look.
#[derive(Clone, Debug)]
pub struct Look {
    pub picture: Picture,
    pub figures: Figures,
}

/// Renders `scene`.
///
/// [`Error::InvalidParameter`] for bad options, an `after` or `field` whose
/// length is not the number of points, a colouring whose values are missing
/// (class and segment need `field`; displacement needs `after` or `field`),
/// or no finite point.
pub fn render(scene: &Scene<'_>, options: &Options) -> Result<Look> {
    options.validate()?;
    let n = scene.before.len();
    let bad = |name, what: String| Error::InvalidParameter { name, what };
    if let Some(a) = scene.after {
        if a.len() != n {
            return Err(bad("after", format!("{} points for {n} before", a.len())));
        }
    }
    if let Some(f) = scene.field {
        if f.len() != n {
            return Err(bad("field", format!("{} values for {n} points", f.len())));
        }
    }
    let bounds = Aabb::of(scene.before.iter().copied())
        .ok_or_else(|| bad("before", "no finite point to draw".into()))?;
    let noise_before = crate::core::estimate_noise(scene.before);
    let noise_after = scene.after.and_then(crate::core::estimate_noise);
    let slab = match (options.slab, noise_before) {
        (Some(fraction), _) => project::Slab::Fraction(fraction),
        (None, Some(e)) if e.spacing > 0.0 => project::Slab::Thickness(SLAB_SPACINGS * e.spacing),
        (None, _) => project::Slab::Fraction(0.01),
    };
    let views = project::views(&bounds, slab);
    let drawn: [Vec<u32>; 2] =
        [0, 1].map(|v| project::select(scene.before, &views[v], options.max_points));

    let displacement: Option<Vec<f64>> = match (scene.after, scene.field) {
        (Some(a), _) => Some(values::displacement(scene.before, a)),
        (None, Some(f)) if scene.colouring == Colouring::Displacement => Some(f.to_vec()),
        _ => None,
    };
    let needs = |what: &str| {
        bad(
            "colouring",
            format!("{} needs {what}", scene.colouring.name()),
        )
    };
    let per_point: Option<&[f64]> = match scene.colouring {
        Colouring::Displacement => Some(
            displacement
                .as_deref()
                .ok_or_else(|| needs("a denoised file or a displacement field"))?,
        ),
        Colouring::Class | Colouring::Segment => {
            Some(scene.field.ok_or_else(|| needs("a per-point field"))?)
        }
        Colouring::Noise | Colouring::Height => None,
    };

    let mut panels: Vec<(&str, &[Vec3])> = vec![("before", scene.before)];
    if let Some(a) = scene.after {
        panels.push(("after", a));
    }
    let columns: Vec<layout::Column<'_>> = panels
        .iter()
        .map(|&(name, points)| layout::Column {
            name,
            points,
            drawn: [0, 1].map(|v| {
                let idx = &drawn[v][..];
                let vals = match (scene.colouring, per_point) {
                    (_, Some(f)) => idx.iter().map(|&i| f[i as usize]).collect(),
                    (Colouring::Noise, _) => values::local_noise(points, idx),
                    _ => idx.iter().map(|&i| points[i as usize][2]).collect(),
                };
                (idx, vals)
            }),
        })
        .collect();

    let unit = if scene.unit.is_empty() {
        "file units".to_string()
    } else {
        scene.unit.clone()
    };
    let scale = match scene.colouring {
        Colouring::Displacement => {
            let d = per_point.unwrap_or(&[]);
            let max = values::quantile(d.iter().copied(), 1.0).unwrap_or(0.0);
            let p99 = values::quantile(d.iter().copied(), 0.99).unwrap_or(0.0);
            Scale::Continuous {
                map: Map::Turbo,
                lo: 0.0,
                hi: if p99 > 0.0 { p99 } else { max },
                label: format!("displacement ({unit})"),
                note: format!(
                    "|after - before| per point; the top of the bar is the 99th percentile (max {})",
                    text::number(max)
                ),
            }
        }
        Colouring::Noise => {
            let before_vals = columns[0].drawn.iter().flat_map(|(_, v)| v.iter().copied());
            let hi = values::quantile(before_vals, 0.99).unwrap_or(0.0);
            Scale::Continuous {
                map: Map::Turbo,
                lo: 0.0,
                hi,
                label: format!("local noise ({unit})"),
                note: "RMS distance from the PCA plane of each point's 16 nearest neighbours; \
                       the top of the bar is the 99th percentile before"
                    .to_string(),
            }
        }
        Colouring::Height => {
            let z = || drawn[0].iter().map(|&i| scene.before[i as usize][2]);
            Scale::Continuous {
                map: Map::Viridis,
                lo: values::quantile(z(), 0.005).unwrap_or(bounds.min[2]),
                hi: values::quantile(z(), 0.995).unwrap_or(bounds.max[2]),
                label: format!("height z ({unit})"),
                note: "0.5th to 99.5th percentile of z".to_string(),
            }
        }
        Colouring::Class => Scale::Classes {
            counts: class_counts(per_point.unwrap_or(&[])),
        },
        Colouring::Segment => Scale::Segments(colour::Segments::of(per_point.unwrap_or(&[]))),
    };

    let figures = Figures {
        points: n,
        drawn: [drawn[0].len(), drawn[1].len()],
        displacement: displacement.as_deref().map(|d| Moved {
            moved: d.iter().filter(|&&x| x > 0.0).count(),
            p99: values::quantile(d.iter().copied(), 0.99).unwrap_or(0.0),
            max: values::quantile(d.iter().copied(), 1.0).unwrap_or(0.0),
        }),
        sigma_before: noise_before.map(|e| e.sigma),
        sigma_after: noise_after.map(|e| e.sigma),
    };
    let subtitle = format!(
        "colour: {} · top view above, cross-section below{}",
        scene.colouring.name(),
        if scene.after.is_some() {
            " · before left, after right"
        } else {
            ""
        }
    );
    let sheet = layout::Sheet {
        title: scene.title.clone(),
        subtitle,
        views: &views,
        columns,
        scale: &scale,
        rule: scene.colouring.rule(),
        figures: &figures,
        unit: &scene.unit,
    };
    let picture = layout::draw(&sheet, options.width, options.height)
        .ok_or_else(|| bad("width", "the picture could not be allocated".into()))?;
    Ok(Look { picture, figures })
}

/// Points per class code (values outside 0..=255 are not counted).
fn class_counts(codes: &[f64]) -> Vec<(u8, u64)> {
    let mut counts = [0u64; 256];
    for &c in codes {
        if (0.0..=255.0).contains(&c) {
            counts[c as usize] += 1;
        }
    }
    (0..=255u8)
        .filter(|&c| counts[c as usize] > 0)
        .map(|c| (c, counts[c as usize]))
        .collect()
}

/// Reads `input` (and the denoised `output`, which must hold the same
/// points in the same order) and renders their quick look.
///
/// Errors name the file: a file that cannot be read, an `output` with
/// another point count ([`Error::Mismatch`]), a colouring whose field the
/// files lack ([`Error::InvalidParameter`], saying how to get it).
pub fn from_files(input: &Path, output: Option<&Path>, options: &Options) -> Result<Look> {
    options.validate()?;
    let before = io::read(input)?;
    let after = output.map(io::read).transpose()?;
    if let (Some(a), Some(path)) = (&after, output) {
        if a.len() != before.len() {
            return Err(Error::Mismatch {
                path: path.to_path_buf(),
                what: format!(
                    "{} points, but {} has {}: give the denoised file of the same input \
                     (same points, same order)",
                    a.len(),
                    input.display(),
                    before.len()
                ),
            });
        }
    }
    let colouring = options.colouring.unwrap_or(if after.is_some() {
        Colouring::Displacement
    } else {
        Colouring::Height
    });
    // Fields are looked for in the denoised file first: `--write-segment`
    // puts the segments there.
    let find = |names: &[&str]| -> Option<Vec<f64>> {
        let sets = after.iter().chain(std::iter::once(&before));
        sets.flat_map(|s| names.iter().filter_map(|n| s.scalar(n)))
            .next()
    };
    let missing = |what: &str| Error::InvalidParameter {
        name: "colour",
        what: format!(
            "{}: {what}",
            output
                .filter(|_| colouring == Colouring::Segment)
                .unwrap_or(input)
                .display()
        ),
    };
    let field = match colouring {
        Colouring::Class => Some(find(&["classification", "class"]).ok_or_else(|| {
            missing("no classification (a LAS classification, or a PLY property 'class' or 'classification')")
        })?),
        Colouring::Segment => Some(find(&["segment"]).ok_or_else(|| {
            missing("no 'segment' field; write one with `msdenoise denoise --write-segment`")
        })?),
        Colouring::Displacement if after.is_none() => Some(
            before.scalar("displacement").ok_or_else(|| {
                missing("no denoised file given and no 'displacement' field (`msdenoise denoise --write-displacement` writes one)")
            })?,
        ),
        _ => None,
    };
    let name = |p: &Path| {
        p.file_name().map_or_else(
            || p.display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        )
    };
    let title = match output {
        Some(o) => format!("{} -> {}", name(input), name(o)),
        None => name(input),
    };
    let scene = Scene {
        before: before.positions(),
        after: after.as_ref().map(|a| a.positions()),
        colouring,
        field: field.as_deref(),
        title,
        unit: crate::info::length_unit(input)
            .unwrap_or_default()
            .to_string(),
    };
    render(&scene, options)
}
