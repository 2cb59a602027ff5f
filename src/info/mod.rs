//! What `msdenoise info` says about a file, as a value: [`describe`]
//! returns a [`FileInfo`] whose `Display` is the command's output (and
//! whose fields a binding can read).
//!
//! For every format: the point count, bounds, non-finite points, and the
//! estimated spacing and noise with the automatic k and pass count. For
//! LAS/LAZ ([`las`]) the header (version, point format, record length,
//! scale, offset, global-encoding bits), the CRS, and counts by class, by
//! return number and number of returns, and of the flags; the points are
//! streamed and counted as they are read, never held all at once. For PLY
//! ([`ply`]) the elements with their properties and types, and the class
//! counts when the vertices have a class property.

pub mod las;
pub mod ply;

use crate::core::{self, noise::NoiseEstimate, Aabb};
use crate::io::{self, Format};
use crate::Result;
use std::fmt;
use std::path::{Path, PathBuf};

/// Everything `msdenoise info` prints about a file.
#[derive(Clone, Debug)]
pub struct FileInfo {
    pub path: PathBuf,
    pub format: Format,
    pub points: u64,
    /// Bounds of the finite points; `None` when there are none.
    pub bounds: Option<Aabb>,
    pub non_finite: u64,
    /// The noise estimate; `None` when not taken (see `noise_skipped`).
    pub noise: Option<NoiseEstimate>,
    /// Why there is no noise estimate, when the file has points but the
    /// estimate was not taken.
    pub noise_skipped: Option<String>,
    /// XYZ and PLY: the per-point attributes besides x, y, z.
    pub attributes: Vec<String>,
    pub las: Option<las::LasInfo>,
    pub ply: Option<ply::PlyInfo>,
}

/// Describes the file at `path` (by its extension's format).
pub fn describe(path: &Path) -> Result<FileInfo> {
    let format = Format::from_path(path)?;
    match format {
        Format::Las | Format::Laz => las::describe(path, format),
        Format::Ply | Format::Xyz => describe_in_memory(path, format),
    }
}

/// PLY and XYZ: read whole, as every other command reads them.
fn describe_in_memory(path: &Path, format: Format) -> Result<FileInfo> {
    let set = io::read(path)?;
    let positions = set.positions();
    let mut info = FileInfo {
        path: path.to_path_buf(),
        format,
        points: positions.len() as u64,
        bounds: Aabb::of(positions.iter().copied()),
        non_finite: positions
            .iter()
            .filter(|p| !p.iter().all(|v| v.is_finite()))
            .count() as u64,
        noise: core::estimate_noise(positions),
        noise_skipped: None,
        attributes: set.scalar_names(),
        las: None,
        ply: None,
    };
    if format == Format::Ply {
        info.ply = Some(ply::describe(path, &set)?);
    }
    Ok(info)
}

/// The ASPRS name of a LAS class code (LAS 1.4, R15), for the codes that
/// have one.
pub fn class_name(code: u8) -> Option<&'static str> {
    Some(match code {
        0 => "never classified",
        1 => "unclassified",
        2 => "ground",
        3 => "low vegetation",
        4 => "medium vegetation",
        5 => "high vegetation",
        6 => "building",
        7 => "low noise",
        9 => "water",
        10 => "rail",
        11 => "road surface",
        17 => "bridge deck",
        18 => "high noise",
        _ => return None,
    })
}

/// The symbol of the file's length unit (`m`, `ft`, `ftUS`) when its CRS
/// says it; `None` for formats without a CRS, a file without one, or a
/// unit not recognised.
pub fn length_unit(path: &Path) -> Option<&'static str> {
    match Format::from_path(path).ok()? {
        Format::Las | Format::Laz => las::read_crs(path).ok()?.length_unit(),
        Format::Ply | Format::Xyz => None,
    }
}

impl fmt::Display for FileInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "file:    {}", self.path.display())?;
        writeln!(f, "format:  {:?}", self.format)?;
        writeln!(f, "points:  {}", self.points)?;
        match &self.bounds {
            Some(b) => {
                writeln!(f, "bounds:  min {:?}", b.min)?;
                writeln!(f, "         max {:?}", b.max)?;
            }
            None => writeln!(f, "bounds:  (no finite point)")?,
        }
        if self.non_finite > 0 {
            writeln!(f, "non-finite points: {}", self.non_finite)?;
        }
        if let Some(e) = &self.noise {
            writeln!(
                f,
                "spacing: {:.6e} (median in-plane spacing, {} samples, k = {})",
                e.spacing, e.samples, e.k
            )?;
            writeln!(f, "noise:   {:.6e} ({:.3} × spacing)", e.sigma, e.ratio())?;
            if e.thickness > 0.0 {
                writeln!(
                    f,
                    "thin:    {:.1} % of the samples see two faces, {:.6e} apart{}",
                    100.0 * e.thin_share,
                    e.thickness,
                    if e.mostly_thin_parts() {
                        " (k held to their distance)"
                    } else {
                        ""
                    }
                )?;
            }
            let (k, it) = core::noise::choose_k_and_iterations(e);
            writeln!(f, "auto:    k = {k}, iterations = {it}")?;
        }
        if let Some(why) = &self.noise_skipped {
            writeln!(f, "noise:   not estimated: {why}")?;
        }
        if let Some(l) = &self.las {
            write!(f, "{l}")?;
        }
        if let Some(p) = &self.ply {
            write!(f, "{p}")?;
        } else if !self.attributes.is_empty() {
            writeln!(f, "attributes: {}", self.attributes.join(" "))?;
        }
        Ok(())
    }
}

/// Writes `counts` as `label: value count` lines under a heading, with the
/// ASPRS name after the code when `names` is set.
fn write_counts(
    f: &mut fmt::Formatter<'_>,
    heading: &str,
    counts: &[(i64, u64)],
    names: bool,
) -> fmt::Result {
    writeln!(f, "{heading}")?;
    for &(code, n) in counts {
        let name = u8::try_from(code)
            .ok()
            .filter(|_| names)
            .and_then(class_name)
            .unwrap_or("");
        writeln!(f, "  {code:>3} {name:<18} {n:>12}")?;
    }
    Ok(())
}
