//! The one driver: a [`Job`] reads a file, chooses between the in-memory
//! path and the tiled engine by one memory model, denoises and writes the
//! output, and returns one [`Report`] whichever path ran.
//!
//! Stages, each its own module:
//! - [`source`]: the input as the tiled engine reads it (memory-mapped LAS
//!   and binary PLY; LAZ, ASCII PLY and XYZ decoded once into the temp
//!   directory);
//! - [`write`]: the output, from either path's results (the LAS patch, the
//!   streamed writer, or the in-memory writer);
//! - [`report`]: what was done, the same shape for both paths.
//!
//! The library reports progress through [`crate::progress::Progress`] and
//! prints nothing: the terminal belongs to the caller.

pub mod catalog;
pub mod inputs;
pub mod limits;
pub mod points;
pub mod report;
pub mod select;
pub mod source;
pub mod write;

pub use catalog::{run_catalog, run_catalog_part};
pub use report::Report;

use crate::core::geom::Vec3;
use crate::core::{self, Method, Params};
use crate::io::{self, Format};
use crate::ooc::{self, Options};
use crate::progress::Progress;
use crate::{Error, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The engine a job takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    InMemory,
    Tiled,
    /// In memory if the cloud fits at the k its noise estimate selects,
    /// else tiled: decided once the in-memory path has made the estimate
    /// (an automatic k may be anything from 24 to 128, and the in-memory
    /// cost grows with it).
    ByK,
}

/// Which engine runs a job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tiling {
    /// In memory when the input fits the memory budget, else tiled.
    Auto,
    /// Always tiled (same result, bounded memory).
    Always,
    /// Tiled, with this many interior points per tile (tests, benchmarks).
    TilePoints(u64),
}

impl Tiling {
    /// The tiling `--tile-points` and `--out-of-core` ask for.
    pub fn of(tile_points: Option<u64>, out_of_core: bool) -> Tiling {
        match (tile_points, out_of_core) {
            (Some(n), _) => Tiling::TilePoints(n),
            (None, true) => Tiling::Always,
            (None, false) => Tiling::Auto,
        }
    }
}

/// The class `--classify-noise` gives outliers when it names none (and
/// `--classify-only` implies): ASPRS 7, low noise.
pub const DEFAULT_NOISE_CLASS: u8 = 7;

/// The class outliers get ([`Job::noise_class`]) for `--classify-noise
/// [CLASS]` and `--classify-only`.
pub fn noise_class(classify_noise: Option<u8>, classify_only: bool) -> Option<u8> {
    classify_noise.or(classify_only.then_some(DEFAULT_NOISE_CLASS))
}

/// New per-point fields to add to the output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NewFields {
    /// The segment label (step 3's connected components; mean shift only).
    pub segment: bool,
    /// The filtered normal.
    pub normal: bool,
    /// The distance each point moved.
    pub displacement: bool,
}

impl NewFields {
    /// Whether any field is asked for.
    pub fn any(&self) -> bool {
        self.segment || self.normal || self.displacement
    }
}

/// One file to denoise into another.
#[derive(Clone, Debug)]
pub struct Job {
    pub input: PathBuf,
    /// The output; its extension chooses the format.
    pub output: PathBuf,
    pub params: Params,
    /// Which points are denoised (LiDAR classes and returns).
    pub select: select::Selection,
    /// Give outliers this class in the output.
    pub noise_class: Option<u8>,
    /// Move nothing; only classify (with `noise_class`).
    pub classify_only: bool,
    pub fields: NewFields,
    /// Bytes the program's own (anonymous) memory may use.
    pub memory: u64,
    pub tiling: Tiling,
    /// Where the tiled engine's temp directory goes; `None`: next to the output.
    pub tmp_dir: Option<PathBuf>,
    /// Bytes of the run's files (input, temp files) above which the tiled
    /// engine trims their page cache; `None`: [`ooc::cache::trim_limit`].
    pub page_cache: Option<u64>,
    /// What the tiled engine keeps on temp disk ([`ooc::TempSpace`]).
    pub temp_space: ooc::TempSpace,
}

impl Job {
    /// A job with the default parameters, budget (1 GiB) and tiling.
    pub fn new(input: impl Into<PathBuf>, output: impl Into<PathBuf>) -> Job {
        Job {
            input: input.into(),
            output: output.into(),
            params: Params::default(),
            select: select::Selection::default(),
            noise_class: None,
            classify_only: false,
            fields: NewFields::default(),
            memory: 1 << 30,
            tiling: Tiling::Auto,
            tmp_dir: None,
            page_cache: None,
            temp_space: ooc::TempSpace::Auto,
        }
    }

    /// Checks everything that can be checked before the work, so that a
    /// run never fails at its end on something known at its start.
    pub fn validate(&self) -> Result<()> {
        self.validate_settings()?;
        if same_file(&self.input, &self.output) {
            return Err(Error::OverwritesInput {
                path: self.output.clone(),
            });
        }
        Format::from_path(&self.input)?;
        Format::from_path(&self.output)?;
        Ok(())
    }

    /// The checks of [`Job::validate`] that concern no file: the
    /// parameters and the fields asked for.
    pub fn validate_settings(&self) -> Result<()> {
        self.params.validate()?;
        if self.fields.segment && self.params.method != Method::MeanShift {
            return Err(Error::Incompatible(
                "--write-segment needs --method meanshift (the other methods make no segments)"
                    .into(),
            ));
        }
        if self.fields.segment && self.params.iterations == Some(0) {
            return Err(Error::Incompatible(
                "--write-segment needs at least one pass (--iterations 1 or more): zero iterations make no segments".into(),
            ));
        }
        Ok(())
    }

    /// The parameters as the engines take them: segment labels are made
    /// only when they are written.
    fn engine_params(&self) -> Params {
        Params {
            segment_labels: self.fields.segment,
            ..self.params.clone()
        }
    }

    /// Which engine runs this job, as far as it can be told before the
    /// noise estimate.
    pub fn route(&self) -> Result<Route> {
        use crate::ooc::engine::budget::fits_in_memory;
        Ok(match self.tiling {
            Tiling::Always | Tiling::TilePoints(_) => Route::Tiled,
            Tiling::Auto => {
                let n = io::point_count_estimate(&self.input)?;
                if fits_in_memory(n, self.memory, self.params.k) {
                    Route::InMemory
                } else if self.params.k.is_none()
                    && fits_in_memory(n, self.memory, Some(core::noise::MIN_AUTO_K))
                {
                    Route::ByK
                } else {
                    Route::Tiled
                }
            }
        })
    }

    /// The tiled engine's options for this job.
    fn options(&self) -> Options {
        let spill = self.tmp_dir.clone().unwrap_or_else(|| {
            self.output
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .map(Path::to_path_buf)
                .unwrap_or_else(|| PathBuf::from("."))
        });
        Options {
            memory: self.memory,
            tile_points: match self.tiling {
                Tiling::TilePoints(n) => Some(n),
                _ => None,
            },
            cached: ooc::cache::CachedFiles {
                files: vec![self.input.clone()],
                temp_base: Some(spill.clone()),
            },
            spill_dir: Some(spill),
            part: None,
            page_cache: self.page_cache,
            temp_space: self.temp_space,
            normals: self.fields.normal,
        }
    }
}

/// What a run computed, by point index, whichever path computed it.
pub struct Results<'a> {
    pub positions: &'a [Vec3],
    pub normals: &'a [Vec3],
    pub labels: Option<&'a [u64]>,
    /// The classes to write (noise flags), when asked for.
    pub classification: Option<&'a [u8]>,
}

/// Runs a job: read, denoise (in memory or in tiles), write.
pub fn run(job: &Job, progress: &dyn Progress) -> Result<Report> {
    job.validate()?;
    let start = Instant::now();
    // A budget above what the system lets the process have would end in a
    // failed allocation: lowered to fit.
    let (memory, limit) = limits::fit_budget(job.memory);
    let job = &Job {
        memory,
        ..job.clone()
    };
    // The engine samples its own stages; the read and write stages here
    // have peaks of their own.
    let sampler = ooc::engine::RssSampler::start(std::time::Duration::from_millis(20));
    let mut report = match job.route()? {
        Route::Tiled => run_tiled(job, progress)?,
        Route::InMemory => run_in_memory(job, progress, false)?.ok_or_else(unexpected)?,
        Route::ByK => match run_in_memory(job, progress, true)? {
            Some(r) => r,
            None => run_tiled(job, progress)?,
        },
    };
    report.memory_limit = limit;
    report.seconds.wall = start.elapsed().as_secs_f64();
    report.memory.observe(sampler.finish());
    Ok(report)
}

/// An in-memory run that stopped when it was not asked to.
fn unexpected() -> Error {
    Error::Incompatible("internal: the in-memory path stopped before its graph".into())
}

/// The in-memory path; with `by_k`, `None` (nothing written) when the
/// cloud does not fit the budget at the k its noise estimate selects.
fn run_in_memory(job: &Job, progress: &dyn Progress, by_k: bool) -> Result<Option<Report>> {
    let t = Instant::now();
    let set = io::read(&job.input)?;
    let classes = io::classes_of(&set);
    let marks = mark_in_memory(job, set.len(), classes.as_deref())?;
    drop(classes);
    let seconds_read = t.elapsed().as_secs_f64();
    let fits = |s: &core::Settings, n: usize| {
        !by_k || crate::ooc::engine::budget::fits_in_memory(n as u64, job.memory, Some(s.k))
    };
    let Some(run) = InMemory::denoise(job, set.positions(), marks, progress, &fits)? else {
        return Ok(None);
    };
    let t = Instant::now();
    let results = Results {
        positions: if job.classify_only {
            set.positions()
        } else {
            &run.out.positions
        },
        normals: &run.out.normals,
        labels: run.out.labels.as_deref(),
        classification: run.classification(),
    };
    write::in_memory(job, &set, &results)?;
    let mut report = run.report(job);
    report.seconds.read = seconds_read;
    report.seconds.write = t.elapsed().as_secs_f64();
    Ok(Some(report))
}

/// The selection of `job` marked on the classes of `n` points held in
/// memory (`None`: the points have none).
fn mark_in_memory(
    job: &Job,
    n: usize,
    classes: Option<&[io::PointClass]>,
) -> Result<select::Marks> {
    let each = |f: &mut dyn FnMut(u64, &[io::PointClass]) -> Result<()>| -> Result<bool> {
        let Some(cs) = classes else {
            return Ok(false);
        };
        for (c, chunk) in cs.chunks(ooc::source::CHUNK).enumerate() {
            f((c * ooc::source::CHUNK) as u64, chunk)?;
        }
        Ok(true)
    };
    let keep_classes = job.noise_class.is_some();
    select::mark(
        &job.select,
        &job.input,
        n as u64,
        &each,
        None,
        keep_classes,
        None,
    )
}

/// What the in-memory engine made of points held in memory, the selection
/// applied and the noise flagged: the part a file read in memory
/// ([`run`]) and the caller's points ([`points::denoise_points`]) share.
struct InMemory {
    out: core::Denoised,
    /// Each point's [`core::Status`] as a byte.
    status: Vec<u8>,
    /// The selection, its classes with the noise class on the flagged
    /// points.
    marks: select::Marks,
}

impl InMemory {
    /// Denoises `positions` with the selection `marks`; `None` when `fits`
    /// says no at the settings the noise estimate chose.
    fn denoise(
        job: &Job,
        positions: &[Vec3],
        mut marks: select::Marks,
        progress: &dyn Progress,
        fits: &dyn Fn(&core::Settings, usize) -> bool,
    ) -> Result<Option<InMemory>> {
        let selected = marks.selected.as_ref().map(|s| s.as_slice());
        let out = core::denoise_if(positions, selected, &job.engine_params(), progress, fits)?;
        let Some(out) = out else {
            return Ok(None);
        };
        let status: Vec<u8> = out.status.iter().map(|&s| s as u8).collect();
        flag_noise(job.noise_class, &status, marks.classes.as_mut());
        Ok(Some(InMemory { out, status, marks }))
    }

    /// The classes to write (noise flags), when asked for.
    fn classification(&self) -> Option<&[u8]> {
        self.marks.classes.as_ref().map(|c| c.as_slice())
    }

    /// The run's report, but for the read and write times.
    fn report(&self, job: &Job) -> Report {
        let mut report = Report::in_memory(job, &self.out.report);
        report.selection = self.marks.counts.clone();
        report.surface =
            report::SurfaceCounts::of(&self.status, self.out.report.settings.surface.is_some());
        report
    }
}

fn run_tiled(job: &Job, progress: &dyn Progress) -> Result<Report> {
    let options = job.options();
    let t = Instant::now();
    let input = source::FileSource::open(&job.input, options.spill_dir.as_deref())?;
    // The selection's bytes, one a point, in a temp directory of their own.
    let marks_dir = match &options.spill_dir {
        Some(d) => Some(ooc::spill::TempDir::new(d)?),
        None => None,
    };
    let keep_classes = job.noise_class.is_some();
    let each = |f: &mut dyn FnMut(u64, &[io::PointClass]) -> Result<()>| {
        input.for_each_class_chunk(&job.input, f)
    };
    let n = input.points().len();
    let dir = marks_dir.as_ref().map(|d| d.path());
    let mut marks = select::mark(&job.select, &job.input, n, &each, dir, keep_classes, None)?;
    let seconds_read = t.elapsed().as_secs_f64();
    let engine_input = ooc::source::Input {
        points: input.points(),
        selected: marks.selected.as_ref().map(|s| s.as_slice()),
    };
    let mut outcome =
        ooc::engine::run_selected(engine_input, &job.engine_params(), &options, progress)?;
    let t = Instant::now();
    if job.classify_only {
        input.points().copy_into(outcome.positions.as_mut_slice())?;
    }
    let status = outcome.status.as_ref().map(|s| s.as_slice());
    let classification = flag_noise(
        job.noise_class,
        status.unwrap_or(&[]),
        marks.classes.as_mut(),
    );
    let results = Results {
        positions: outcome.positions.as_slice(),
        normals: outcome.normals.as_slice(),
        labels: outcome.labels.as_ref().map(|l| l.as_slice()),
        classification,
    };
    let cache_bytes = input.cache_bytes();
    let written_by = write::tiled(job, &input, &results)?;
    drop(input);
    if outcome.report.page_cache_trimmed {
        // The output, synced when it was renamed into place: its pages are
        // clean, and go with the others', with the input's the write read.
        ooc::cache::CachedFiles {
            files: vec![job.output.clone(), job.input.clone()],
            temp_base: None,
        }
        .trim();
    }
    let mut report = Report::tiled(job, &outcome, written_by, cache_bytes);
    report.selection = marks.counts;
    report.surface = report::SurfaceCounts::of(status.unwrap_or(&[]), outcome.status.is_some());
    report.seconds.read = seconds_read;
    report.seconds.write = t.elapsed().as_secs_f64();
    Ok(report)
}

/// The output's classes, with `--classify-noise`: the classes read, with
/// class `noise` for the points flagged as noise (`status`, one
/// [`core::Status`] byte a point; empty: none flagged).
fn flag_noise<'a>(
    noise: Option<u8>,
    status: &[u8],
    classes: Option<&'a mut ooc::store::Store<u8>>,
) -> Option<&'a [u8]> {
    let (noise, classes) = (noise?, classes?);
    let cs = classes.as_mut_slice();
    for (c, &s) in cs.iter_mut().zip(status) {
        if core::Status::from_u8(s).is_noise() {
            *c = noise;
        }
    }
    Some(classes.as_slice())
}

/// Whether two outputs are the same file: the same path, or the same
/// existing file.
fn same_target(a: &Path, b: &Path) -> bool {
    a == b || same_file(a, b)
}

/// Whether two paths name the same existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Parses a size such as `1G`, `512M`, `64k` or `1000000` (bytes; binary
/// multiples, optional `iB`/`B`).
pub fn parse_size(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let lower = t.to_ascii_lowercase();
    let body = lower
        .strip_suffix("ib")
        .or_else(|| lower.strip_suffix('b'))
        .unwrap_or(&lower);
    let (num, mult) = match body.chars().last() {
        Some('k') => (&body[..body.len() - 1], 1u64 << 10),
        Some('m') => (&body[..body.len() - 1], 1 << 20),
        Some('g') => (&body[..body.len() - 1], 1 << 30),
        Some('t') => (&body[..body.len() - 1], 1 << 40),
        _ => (body, 1),
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a size (examples: 1G, 512M, 100000000)"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{s:?}: the size must be positive"));
    }
    Ok((v * mult as f64) as u64)
}
