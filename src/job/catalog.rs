//! Many files as one scan: a catalog of tiles (or flight lines, or the
//! parts of a large survey) denoised together, one output per input.
//!
//! The files are the parts of one [`PointSource`], in the order given, a
//! file's points numbered after the previous file's: the tiled engine runs
//! once over them all, so every point's neighbourhood reaches across file
//! borders wherever it must, and the outputs are, point for point, the
//! result of denoising the concatenation of the inputs as one scan and
//! splitting it back (the engine's guarantee: the in-memory result of the
//! whole). Files may overlap and differ in format, scale and offset: the
//! engine works on positions. One noise estimate, k, pass count and set of
//! bandwidths hold for the whole catalog; the selection's default rule is
//! decided on the whole catalog's classes (a file without classes counts
//! as class 0). Memory is the one budget of the tiled engine.

use super::report::{Report, SurfaceCounts};
use super::source::FileSource;
use super::{flag_noise, limits, select, write, Job, Results};
use crate::core::geom::Vec3;
use crate::io::PointClass;
use crate::ooc::source::{Input, PointSource};
use crate::ooc::{self, spill::TempDir};
use crate::progress::Progress;
use crate::{Error, Result};
use std::time::Instant;

/// Files read one after another as one source; file `i`'s point `j` is
/// point `starts[i] + j`.
struct Concat<'a> {
    parts: Vec<&'a dyn PointSource>,
    starts: Vec<u64>,
    len: u64,
}

impl<'a> Concat<'a> {
    fn new(parts: Vec<&'a dyn PointSource>) -> Concat<'a> {
        let mut starts = Vec::with_capacity(parts.len());
        let mut len = 0;
        for p in &parts {
            starts.push(len);
            len += p.len();
        }
        Concat { parts, starts, len }
    }
}

impl PointSource for Concat<'_> {
    fn len(&self) -> u64 {
        self.len
    }

    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        for (p, &s) in self.parts.iter().zip(&self.starts) {
            p.for_each_chunk(&mut |start, chunk| f(s + start, chunk))?;
        }
        Ok(())
    }
}

/// What a catalog run did: a report per file written, in order, and the
/// files that failed (with `keep_going`).
#[derive(Debug, Default)]
pub struct Catalog {
    pub reports: Vec<Report>,
    pub failed: Vec<Failure>,
}

/// An input that could not be read or written, and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Failure {
    pub input: std::path::PathBuf,
    pub error: String,
}

/// Denoises the catalog `jobs` (one per input, with its output; the first
/// job's parameters, selection, fields, budget and temp directory hold for
/// all) as one scan; one report per file, in order. With `keep_going`, an
/// input that cannot be read is left out of the scan (the others are then
/// the result of their own concatenation) and one whose output cannot be
/// written is skipped; both are listed in [`Catalog::failed`]. Without it,
/// the first such error ends the run.
pub fn run_catalog(all_jobs: &[Job], keep_going: bool, progress: &dyn Progress) -> Result<Catalog> {
    if all_jobs.is_empty() {
        return Ok(Catalog::default());
    }
    for j in all_jobs {
        j.validate()?;
    }
    let mut failed = Vec::new();
    for (a, j) in all_jobs.iter().enumerate() {
        if let Some(b) = all_jobs[..a]
            .iter()
            .position(|o| super::same_target(&o.output, &j.output))
        {
            return Err(Error::Incompatible(format!(
                "{} and {} would both be written to {}",
                all_jobs[b].input.display(),
                j.input.display(),
                j.output.display()
            )));
        }
    }
    let start = Instant::now();
    let (memory, limit) = limits::fit_budget(all_jobs[0].memory);
    let first = &Job {
        memory,
        ..all_jobs[0].clone()
    };
    let options = first.options();
    let t = Instant::now();
    let mut jobs: Vec<&Job> = Vec::new();
    let mut sources: Vec<FileSource> = Vec::new();
    for j in all_jobs {
        match FileSource::open(&j.input, options.spill_dir.as_deref()) {
            Ok(s) => {
                jobs.push(j);
                sources.push(s);
            }
            Err(e) if keep_going => failed.push(Failure {
                input: j.input.clone(),
                error: e.to_string(),
            }),
            Err(e) => return Err(e),
        }
    }
    if jobs.is_empty() {
        return Ok(Catalog {
            reports: Vec::new(),
            failed,
        });
    }
    check_crs(&jobs)?;
    let concat = Concat::new(sources.iter().map(|s| s.points()).collect());
    let marks_dir = match &options.spill_dir {
        Some(d) => Some(TempDir::new(d)?),
        None => None,
    };
    // The catalog's classes, file after file; a file without them counts as
    // class 0 (when another file has them).
    let has: Vec<bool> = jobs
        .iter()
        .zip(&sources)
        .map(|(j, s)| match crate::io::Format::from_path(&j.input)? {
            // Every LAS record has a class; a PLY may have a class property.
            crate::io::Format::Las | crate::io::Format::Laz => Ok(true),
            crate::io::Format::Xyz => Ok(false),
            crate::io::Format::Ply => s.for_each_class_chunk(&j.input, &mut |_, _| Ok(())),
        })
        .collect::<Result<_>>()?;
    let each = |f: &mut dyn FnMut(u64, &[PointClass]) -> Result<()>| -> Result<bool> {
        if !has.iter().any(|&h| h) {
            return Ok(false);
        }
        for ((j, s), (&off, &h)) in jobs
            .iter()
            .zip(&sources)
            .zip(concat.starts.iter().zip(&has))
        {
            if h {
                s.for_each_class_chunk(&j.input, &mut |start, cs| f(off + start, cs))?;
            } else {
                let none = vec![
                    PointClass {
                        class: 0,
                        return_number: 1,
                        number_of_returns: 1,
                        withheld: false
                    };
                    ooc::source::CHUNK
                ];
                let n = s.points().len();
                let mut at = 0;
                while at < n {
                    let m = (n - at).min(ooc::source::CHUNK as u64) as usize;
                    f(off + at, &none[..m])?;
                    at += m as u64;
                }
            }
        }
        Ok(true)
    };
    let keep_classes = first.noise_class.is_some();
    let dir = marks_dir.as_ref().map(|d| d.path());
    let mut marks = select::mark(
        &first.select,
        &first.input,
        concat.len(),
        &each,
        dir,
        keep_classes,
    )?;
    let seconds_read = t.elapsed().as_secs_f64();
    let input = Input {
        points: &concat,
        selected: marks.selected.as_ref().map(|s| s.as_slice()),
    };
    let mut outcome = ooc::engine::run_selected(input, &first.engine_params(), &options, progress)?;
    if first.classify_only {
        concat.copy_into(outcome.positions.as_mut_slice())?;
    }
    let starts = concat.starts.clone();
    drop(concat);
    let status = outcome.status.as_ref().map(|s| s.as_slice());
    let classification = flag_noise(
        first.noise_class,
        status.unwrap_or(&[]),
        marks.classes.as_mut(),
    );
    let mut reports = Vec::with_capacity(jobs.len());
    for ((j, source), &s) in jobs.iter().zip(sources).zip(&starts) {
        let t = Instant::now();
        let n = source.points().len() as usize;
        let range = s as usize..s as usize + n;
        let results = Results {
            positions: &outcome.positions.as_slice()[range.clone()],
            normals: &outcome.normals.as_slice()[range.clone()],
            labels: outcome
                .labels
                .as_ref()
                .map(|l| &l.as_slice()[range.clone()]),
            classification: classification.map(|c| &c[range.clone()]),
        };
        let cache_bytes = source.cache_bytes();
        let job = Job {
            input: j.input.clone(),
            output: j.output.clone(),
            ..first.clone()
        };
        let written_by = match write::tiled(&job, source, &results) {
            Ok(w) => w,
            Err(e) if keep_going => {
                failed.push(Failure {
                    input: j.input.clone(),
                    error: e.to_string(),
                });
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut r = Report::tiled(&job, &outcome, written_by, cache_bytes);
        r.points = n as u64;
        r.surface = SurfaceCounts::of(
            status.map_or(&[][..], |st| &st[range.clone()]),
            status.is_some(),
        );
        r.selection = marks.counts.clone();
        r.memory_limit = limit.clone();
        r.seconds.read = seconds_read;
        r.seconds.write = t.elapsed().as_secs_f64();
        r.seconds.wall = start.elapsed().as_secs_f64();
        reports.push(r);
    }
    Ok(Catalog { reports, failed })
}

/// Refuses a catalog whose LAS/LAZ files declare different coordinate
/// systems (a file that declares none is taken to share the others'): their
/// points could not be neighbours.
fn check_crs(jobs: &[&Job]) -> Result<()> {
    use crate::info::las::{header_crs, Crs};
    use crate::io::Format;
    let mut seen: Option<(&Job, Crs)> = None;
    for &j in jobs {
        if !matches!(Format::from_path(&j.input)?, Format::Las | Format::Laz) {
            continue;
        }
        let crs = header_crs(&j.input)?;
        if crs == Crs::None {
            continue;
        }
        match &seen {
            None => seen = Some((j, crs)),
            Some((first, c)) if *c != crs => {
                return Err(Error::Incompatible(format!(
                    "{} and {} declare different coordinate systems ({} against {}); a catalog needs one",
                    first.input.display(),
                    j.input.display(),
                    describe(c),
                    describe(&crs)
                )))
            }
            _ => {}
        }
    }
    Ok(())
}

/// A CRS in a few words, for an error.
fn describe(c: &crate::info::las::Crs) -> String {
    use crate::info::las::Crs;
    match c {
        Crs::None => "none".into(),
        Crs::Wkt(w) => match c.epsg() {
            Some(e) => format!("WKT, EPSG:{e}"),
            None => format!("WKT {}", w.chars().take(40).collect::<String>()),
        },
        Crs::GeoTiff { epsg, .. } => match epsg {
            Some(e) => format!("GeoTIFF keys, EPSG:{e}"),
            None => "GeoTIFF keys without an EPSG code".into(),
        },
    }
}
