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
//!
//! A *part* of the catalog (a shard, one file as a Dask task, the files a
//! resumed run has left) is denoised by [`run_catalog_part`] with the
//! global quantities of a [`CatalogPlan`]: its files whole, and of the
//! others only what lies within a margin of them, trusted as far as the
//! engine's taint check says (see `ooc::engine::Part`); the margin doubles
//! until every point of its files is clean. So any split of the files gives
//! the bytes of one run over all of them.

mod crop;
mod plan;
pub mod resume;

pub use plan::{plan_catalog, CatalogPlan, PlannedFile};

use super::report::{Report, SurfaceCounts};
use super::source::FileSource;
use super::{flag_noise, limits, select, write, Job, Results};
use crate::core::geom::Vec3;
use crate::core::Aabb;
use crate::io::PointClass;
use crate::ooc::engine::{Needed, Part};
use crate::ooc::source::{Input, PointSource};
use crate::ooc::{self, spill::TempDir};
use crate::progress::Progress;
use crate::{Error, Result};
use crop::Crop;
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

/// One file's share of a run's source: whole, or cropped to a part's halo.
struct Piece<'a> {
    /// Index into the catalog's jobs.
    job: usize,
    file: &'a FileSource,
    crop: Option<Crop<'a>>,
}

impl<'a> Piece<'a> {
    /// Job `job`'s whole file.
    fn whole(job: usize, file: &'a FileSource) -> Piece<'a> {
        Piece {
            job,
            file,
            crop: None,
        }
    }

    fn points(&self) -> &dyn PointSource {
        match &self.crop {
            Some(c) => c,
            None => self.file.points(),
        }
    }

    /// The piece's classes, chunk by chunk; `Ok(false)` when its file has none.
    fn classes(
        &self,
        path: &std::path::Path,
        f: &mut dyn FnMut(u64, &[PointClass]) -> Result<()>,
    ) -> Result<bool> {
        match &self.crop {
            None => self.file.for_each_class_chunk(path, f),
            Some(c) => c.classes(&mut |g| self.file.for_each_class_chunk(path, g), f),
        }
    }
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
    check_jobs(all_jobs)?;
    let start = Instant::now();
    let (first, limit) = first_job(all_jobs);
    let options = first.options();
    let t = Instant::now();
    let mut failed = Vec::new();
    let mut opened: Vec<(usize, FileSource)> = Vec::new();
    for (i, j) in all_jobs.iter().enumerate() {
        match FileSource::open(&j.input, options.spill_dir.as_deref()) {
            Ok(s) => opened.push((i, s)),
            Err(e) if keep_going => failed.push(Failure {
                input: j.input.clone(),
                error: e.to_string(),
            }),
            Err(e) => return Err(e),
        }
    }
    if opened.is_empty() {
        return Ok(Catalog {
            reports: Vec::new(),
            failed,
        });
    }
    check_crs(opened.iter().map(|(i, _)| &all_jobs[*i]))?;
    let pieces: Vec<Piece> = opened.iter().map(|(i, f)| Piece::whole(*i, f)).collect();
    let run = Run {
        t_read: t,
        ..Run::new(all_jobs, &first, &limit, &pieces, start)
    };
    let mut out = run.denoise(None, None, &mut |_| true, keep_going, progress)?;
    out.failed.splice(0..0, failed);
    Ok(out)
}

/// Denoises the files `files` (indices into `all_jobs`) of the catalog that
/// `plan` was made for, with the plan's global quantities: the same bytes
/// as [`run_catalog`] over the whole catalog writes for them. The other
/// files are read only where they lie within the plan's margin of these.
/// With `keep_going`, an output that cannot be written is skipped and
/// listed; an unreadable input is an error (it is some file's halo).
pub fn run_catalog_part(
    all_jobs: &[Job],
    plan: &CatalogPlan,
    files: &[usize],
    keep_going: bool,
    progress: &dyn Progress,
) -> Result<Catalog> {
    if files.is_empty() {
        return Ok(Catalog::default());
    }
    check_jobs(all_jobs)?;
    plan.check(all_jobs)?;
    let start = Instant::now();
    let (first, limit) = first_job(all_jobs);
    let options = first.options();
    let own = |i: usize| files.contains(&i);
    let mut margin = plan.margin;
    // Files stay open across attempts: a LAZ neighbour is decoded once.
    let mut opened: Vec<Option<FileSource>> = all_jobs.iter().map(|_| None).collect();
    for attempt in 1..=MARGIN_ATTEMPTS {
        let trusted: Vec<Aabb> = files
            .iter()
            .filter_map(|&i| plan.files[i].bounds())
            .map(|b| expand(&b, margin))
            .collect();
        // Own files whole; of the others, the files the trusted boxes reach.
        let used: Vec<usize> = (0..all_jobs.len())
            .filter(|&i| {
                own(i)
                    || plan.files[i]
                        .bounds()
                        .is_some_and(|b| trusted.iter().any(|t| overlaps(&b, t)))
            })
            .collect();
        for &i in &used {
            if opened[i].is_none() {
                let source = FileSource::open(&all_jobs[i].input, options.spill_dir.as_deref())?;
                opened[i] = Some(source);
            }
        }
        let mut pieces = Vec::with_capacity(used.len());
        for &i in &used {
            let f = opened[i].as_ref().expect("opened above");
            let mut p = Piece::whole(i, f);
            if !own(i) {
                p.crop = Some(Crop::new(f.points(), &trusted)?);
            }
            pieces.push(p);
        }
        let part = Part {
            origin: plan.origin,
            taking_part: plan.taking_part,
            noise: plan.noise,
            sample: plan.sample.clone(),
            bandwidths: Some(plan.bandwidths.clone()),
            trusted,
            // The own files' ranges, known once the pieces are numbered
            // (`Run::engine`).
            needed: Needed::Ranges(Vec::new()),
        };
        let run = Run {
            pieces: &pieces,
            attempt: Some((margin, attempt)),
            ..Run::new(all_jobs, &first, &limit, &[], start)
        };
        let mut clean = |o: &crate::ooc::Outcome| o.tainted == 0;
        match run.denoise(
            Some(part),
            Some(plan.classified),
            &mut clean,
            keep_going,
            progress,
        ) {
            Err(Error::HaloTooNarrow) => margin *= 2.0,
            other => return other,
        }
    }
    Err(Error::Incompatible(format!(
        "the catalog's halo did not settle within {MARGIN_ATTEMPTS} doublings of the plan's margin {}",
        plan.margin
    )))
}

/// How a catalog is run: which share of its files, from which plan.
#[derive(Clone, Debug, Default)]
pub struct CatalogOptions {
    /// Shard `index` (from 0) of `count`: its share of the files.
    pub shard: Option<(usize, usize)>,
    /// These files only (indices into the jobs; a Dask task's one file);
    /// `None`: every file (or the shard's).
    pub files: Option<Vec<usize>>,
    /// The plan to use; `None`: made here when a part needs one.
    pub plan: Option<CatalogPlan>,
    /// Skip the inputs whose output is complete ([`resume::is_complete`]).
    pub resume: bool,
    pub keep_going: bool,
}

/// What [`run`] did: the catalog's reports and failures, and the files it
/// left alone (complete already, with `resume`) or to other shards.
#[derive(Debug, Default)]
pub struct CatalogRun {
    pub catalog: Catalog,
    pub skipped: Vec<std::path::PathBuf>,
    /// The files this run was to denoise (indices into the jobs).
    pub files: Vec<usize>,
}

/// Runs the catalog `all_jobs` as `options` say: the whole in one engine
/// run when that is all there is to do, else its part ([`run_catalog_part`]
/// with the given plan or one made here). The bytes are the same.
pub fn run(
    all_jobs: &[Job],
    options: &CatalogOptions,
    progress: &dyn Progress,
) -> Result<CatalogRun> {
    let mut plan = options.plan.clone();
    let mut files: Vec<usize> = match &options.files {
        Some(f) => f.clone(),
        None => (0..all_jobs.len()).collect(),
    };
    if let Some(&i) = files.iter().find(|&&i| i >= all_jobs.len()) {
        return Err(Error::InvalidParameter {
            name: "files",
            what: format!("file {i} of a catalog of {}", all_jobs.len()),
        });
    }
    if let Some((index, count)) = options.shard {
        if count == 0 || index >= count {
            return Err(Error::InvalidParameter {
                name: "shard",
                what: format!("shard {} of {count} does not exist", index + 1),
            });
        }
        let p = match plan.take() {
            Some(p) => p,
            None => plan_catalog(all_jobs, progress)?,
        };
        files = p.shard(index, count);
        plan = Some(p);
    }
    let mut skipped = Vec::new();
    if options.resume {
        files.retain(|&i| {
            let done = resume::is_complete(&all_jobs[i]);
            if done {
                skipped.push(all_jobs[i].output.clone());
            }
            !done
        });
    }
    let catalog = if files.is_empty() {
        Catalog::default()
    } else if files.len() == all_jobs.len() && plan.is_none() {
        run_catalog(all_jobs, options.keep_going, progress)?
    } else {
        let p = match plan {
            Some(p) => p,
            None => plan_catalog(all_jobs, progress)?,
        };
        run_catalog_part(all_jobs, &p, &files, options.keep_going, progress)?
    };
    Ok(CatalogRun {
        catalog,
        skipped,
        files,
    })
}

/// Doublings of a part's margin tried before giving up.
const MARGIN_ATTEMPTS: usize = 5;

/// `b` grown by `m` on every side.
fn expand(b: &Aabb, m: f64) -> Aabb {
    Aabb {
        min: b.min.map(|v| v - m),
        max: b.max.map(|v| v + m),
    }
}

/// Whether two closed boxes meet.
fn overlaps(a: &Aabb, b: &Aabb) -> bool {
    (0..3).all(|i| a.min[i] <= b.max[i] && b.min[i] <= a.max[i])
}

/// Checks the jobs of a catalog: each valid, no two writing one file.
fn check_jobs(all_jobs: &[Job]) -> Result<()> {
    for j in all_jobs {
        j.validate()?;
    }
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
    Ok(())
}

/// The job whose settings hold for the whole catalog (the first), with the
/// budget fitted to the system's limit.
fn first_job(all_jobs: &[Job]) -> (Job, Option<limits::Limit>) {
    let (memory, limit) = limits::fit_budget(all_jobs[0].memory);
    (
        Job {
            memory,
            ..all_jobs[0].clone()
        },
        limit,
    )
}

/// One engine run over a catalog's pieces, and the writes of its whole
/// pieces.
#[derive(Clone, Copy)]
struct Run<'a> {
    jobs: &'a [Job],
    first: &'a Job,
    limit: &'a Option<limits::Limit>,
    pieces: &'a [Piece<'a>],
    start: Instant,
    t_read: Instant,
    /// A part's margin and attempt (from 1), for the reports.
    attempt: Option<(f64, usize)>,
}

impl<'a> Run<'a> {
    /// A run over `pieces`, its reading started at `start`.
    fn new(
        jobs: &'a [Job],
        first: &'a Job,
        limit: &'a Option<limits::Limit>,
        pieces: &'a [Piece<'a>],
        start: Instant,
    ) -> Run<'a> {
        Run {
            jobs,
            first,
            limit,
            pieces,
            start,
            t_read: start,
            attempt: None,
        }
    }

    /// [`Run::engine`], then, if `accept` takes the outcome (else
    /// [`Error::HaloTooNarrow`]), the whole pieces' outputs written.
    fn denoise(
        &self,
        part: Option<Part>,
        classified: Option<bool>,
        accept: &mut dyn FnMut(&crate::ooc::Outcome) -> bool,
        keep_going: bool,
        progress: &dyn Progress,
    ) -> Result<Catalog> {
        let done = self.engine(part, classified, progress)?;
        if !accept(&done.outcome) {
            return Err(Error::HaloTooNarrow);
        }
        self.write(done, keep_going)
    }

    /// The pieces as one source, and their points marked: the rule of a
    /// `classified` catalog, or of what the pieces hold. The marks' files
    /// are in the returned directory.
    fn mark(
        &self,
        classified: Option<bool>,
    ) -> Result<(Concat<'_>, select::Marks, Option<TempDir>)> {
        let first = self.first;
        let options = first.options();
        let concat = Concat::new(self.pieces.iter().map(|p| p.points()).collect());
        let marks_dir = match &options.spill_dir {
            Some(d) => Some(TempDir::new(d)?),
            None => None,
        };
        // The catalog's classes, piece after piece; a file without them
        // counts as class 0 (when another file has them).
        let has: Vec<bool> = self
            .pieces
            .iter()
            .map(|p| {
                let path = &self.jobs[p.job].input;
                match crate::io::Format::from_path(path)? {
                    // Every LAS record has a class; a PLY may have a class property.
                    crate::io::Format::Las | crate::io::Format::Laz => Ok(true),
                    crate::io::Format::Xyz => Ok(false),
                    crate::io::Format::Ply => p.file.for_each_class_chunk(path, &mut |_, _| Ok(())),
                }
            })
            .collect::<Result<_>>()?;
        let any = classified.is_some() || has.iter().any(|&h| h);
        let each = |f: &mut dyn FnMut(u64, &[PointClass]) -> Result<()>| -> Result<bool> {
            if !any {
                return Ok(false);
            }
            for ((p, &off), &h) in self.pieces.iter().zip(&concat.starts).zip(&has) {
                if h {
                    p.classes(&self.jobs[p.job].input, &mut |start, cs| f(off + start, cs))?;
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
                    let n = p.points().len();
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
        let marks = select::mark(
            &first.select,
            &first.input,
            concat.len(),
            &each,
            dir,
            keep_classes,
            classified,
        )?;
        Ok((concat, marks, marks_dir))
    }

    /// Marks the pieces' points (the rule of a `classified` catalog, or of
    /// what the pieces hold) and runs the engine over them (a `part` of the
    /// catalog, or the whole).
    fn engine(
        &self,
        part: Option<Part>,
        classified: Option<bool>,
        progress: &dyn Progress,
    ) -> Result<Engined> {
        let first = self.first;
        let mut options = first.options();
        options.cached.files = self
            .pieces
            .iter()
            .map(|p| self.jobs[p.job].input.clone())
            .collect();
        let (concat, marks, marks_dir) = self.mark(classified)?;
        let seconds_read = self.t_read.elapsed().as_secs_f64();
        let input = Input {
            points: &concat,
            selected: marks.selected.as_ref().map(|s| s.as_slice()),
        };
        options.part = part.map(|mut p| {
            if let Needed::Ranges(r) = &mut p.needed {
                *r = concat
                    .starts
                    .iter()
                    .zip(self.pieces)
                    .filter(|(_, p)| p.crop.is_none())
                    .map(|(&s, p)| s..s + p.points().len())
                    .collect();
            }
            p
        });
        let mut outcome =
            ooc::engine::run_selected(input, &first.engine_params(), &options, progress)?;
        if first.classify_only {
            concat.copy_into(outcome.positions.as_mut_slice())?;
        }
        Ok(Engined {
            outcome,
            marks,
            starts: concat.starts.clone(),
            seconds_read,
            _marks_dir: marks_dir,
        })
    }

    /// The outputs of the whole pieces, from the engine's results.
    fn write(&self, done: Engined, keep_going: bool) -> Result<Catalog> {
        let Engined {
            outcome,
            mut marks,
            starts,
            seconds_read,
            ..
        } = done;
        let first = self.first;
        let whole: Vec<bool> = self.pieces.iter().map(|p| p.crop.is_none()).collect();
        let status = outcome.status.as_ref().map(|s| s.as_slice());
        let classification = flag_noise(
            first.noise_class,
            status.unwrap_or(&[]),
            marks.classes.as_mut(),
        );
        let mut reports = Vec::new();
        let mut failed = Vec::new();
        for ((piece, &s), _) in self
            .pieces
            .iter()
            .zip(&starts)
            .zip(&whole)
            .filter(|(_, &w)| w)
        {
            let t = Instant::now();
            let j = &self.jobs[piece.job];
            let source = piece.file;
            let n = source.points().len() as usize;
            let range = s as usize..s as usize + n;
            let results = Results {
                positions: &outcome.positions.as_slice()[range.clone()],
                // Empty unless asked for.
                normals: outcome.normals.as_slice().get(range.clone()).unwrap_or(&[]),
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
            let written = write::tiled(&job, source, &results)
                .and_then(|w| resume::write_record(&job).map(|()| w));
            let written_by = match written {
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
            if outcome.report.page_cache_trimmed {
                // Synced when renamed into place: clean pages, dropped, with
                // the input's the write read.
                crate::ooc::cache::CachedFiles {
                    files: vec![job.output.clone(), job.input.clone()],
                    temp_base: None,
                }
                .trim();
            }
            let mut r = Report::tiled(&job, &outcome, written_by, cache_bytes);
            r.points = n as u64;
            r.surface = SurfaceCounts::of(
                status.map_or(&[][..], |st| &st[range.clone()]),
                status.is_some(),
            );
            r.selection = marks.counts.clone();
            r.memory_limit = self.limit.clone();
            r.part = self
                .attempt
                .map(|(margin, attempts)| super::report::PartFigures {
                    margin,
                    attempts,
                    points_in_run: outcome.report.points,
                });
            r.seconds.read = seconds_read;
            r.seconds.write = t.elapsed().as_secs_f64();
            r.seconds.wall = self.start.elapsed().as_secs_f64();
            reports.push(r);
        }
        Ok(Catalog { reports, failed })
    }
}

/// What an engine run over a catalog's pieces left.
struct Engined {
    outcome: crate::ooc::Outcome,
    marks: select::Marks,
    /// Each piece's first point in the run's numbering.
    starts: Vec<u64>,
    seconds_read: f64,
    /// The marks' files live as long as the marks.
    _marks_dir: Option<TempDir>,
}

/// Refuses a catalog whose LAS/LAZ files declare different coordinate
/// systems (a file that declares none is taken to share the others'): their
/// points could not be neighbours.
fn check_crs<'a>(jobs: impl IntoIterator<Item = &'a Job>) -> Result<()> {
    use crate::info::las::{header_crs, Crs};
    use crate::io::Format;
    let mut seen: Option<(&Job, Crs)> = None;
    for j in jobs {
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
