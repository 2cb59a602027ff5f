//! The tiled engine: bin → noise estimate → regions → per-pass sweeps →
//! label merge → finalize. It gives bit for bit what
//! [`crate::core::denoise`] gives on the whole cloud.
//!
//! # Why the results are exact
//!
//! Every point is the interior point of exactly one *region*: a tile, or a
//! fallback region holding the points a tile could not finish. A region
//! holds its interior, every point of the cloud inside its *loaded box*
//! (halo), and its k-NN graph, built once on the input positions. A point's
//! neighbourhood is complete when its k-NN ball lies in the loaded box; each
//! step of a pass needs one more hop of completeness ([`HOPS`] per sweep).
//! Interior points that do not have them go to a fallback region whose box
//! is wider by at least their own k-NN radius, so one isolated outlier makes
//! one small extra region instead of a wide halo for everyone.
//!
//! # Why one sweep per pass
//!
//! The range bandwidth of a pass is a global mean (exact integer sums), and
//! it is needed before step 2 of that pass can start anywhere. So each pass
//! is a sweep over all regions, and between sweeps the state is *spilled*,
//! not recomputed: each region's graph is stored once (compressed), and the
//! current position of every point lives in a per-point array (a file-backed
//! map out of core). A sweep reads a region's graph, takes the current
//! positions of all its points from the array — exact for every point,
//! since each was written by its own region in the previous sweep — runs
//! the filter with the pass's bandwidth, writes its interior's new
//! positions back (those a later region holds, at the sweep's end,
//! [`deferred`]), and sums the next pass's bandwidth terms.
//! Because all loaded positions are exact at the start of a sweep, the halo
//! needs the reach of one pass (plus the terms), not of all passes, and
//! the k-NN search is done once, as in memory.
//!
//! # Segment labels
//!
//! Within a region a label is the smallest global id of a component in that
//! region's view. Every edge of the whole-cloud mode-similarity graph is seen
//! in the region where its first point is interior; two regions' components
//! that share a point are the same segment. So: each interior point stores
//! its region's label; each halo point gives a pair (its label here, its
//! owner's label), merged in a union-find over labels that keeps the
//! smallest as root ([`labels`]). The root of a point's label is then the
//! smallest id of its whole-cloud component.
//!
//! # Stages, one file each
//!
//! [`run`] scans and bins; [`Engine::run`] orders the rest. The [`Engine`]
//! holds what the stages share: the scan, both plans, the bins, the temp
//! directory and the report.
//! - [`budget`]: the memory model (bytes a point, tile size, the shares of
//!   the budget), also behind the CLI's choice of path;
//! - [`bin`]: binning and reading bins back (with a cache of decoded bins);
//! - [`noise`]: the noise estimate over bins, and the automatic settings;
//! - [`tiles`]: the processing tiles for the k found, spacing guesses;
//! - [`halo`]: shapes points are loaded from, containment, loading from bins;
//! - [`regions`]: a tile's region (completeness decided here), sweep 0;
//! - [`fallback`]: regions for the points a tile could not finish;
//! - [`state`]: a region as stored between sweeps, and its codec;
//! - [`arrays`]: the per-point arrays (positions, ranges, normals, labels);
//! - [`sweep`]: one sweep per pass;
//! - [`deferred`]: the writes a sweep holds back until its end;
//! - [`labels`]: the cross-tile label merge (a union-find over labels);
//! - [`finalize`]: global coordinates, the points that took no part as
//!   they were;
//! - [`report`]: the report, resident-memory samples;
//! - [`prefetch`]: load the next item while consuming this one;
//! - [`ledger`]: the regions' share of the budget, leased by each region
//!   in memory.

mod arrays;
mod bin;
pub mod budget;
mod deferred;
mod fallback;
mod finalize;
mod halo;
mod labels;
mod ledger;
mod noise;
mod part;
mod prefetch;
mod regions;
pub mod report;
mod state;
mod sweep;
mod tiles;

pub use ledger::give_back_large_blocks;
pub use part::{Needed, Part};
pub use report::{rss, OocReport, RssSampler};

use super::plan::Plan;
use super::scan::Scan;
use super::source::{Input, PointSource};
use super::spill::TempDir;
use super::store::Store;
use crate::core::geom::{self, Vec3};
use crate::core::sample::BandwidthSample;
use crate::core::{Aabb, Params, Settings};
use crate::ooc::cache::{CachedFiles, PageCache};
use crate::progress::Progress;
use crate::Result;
use arrays::PointArrays;
use bin::Bins;
use labels::LabelPairs;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Graph hops of completeness one sweep needs, counted the way the core
/// counts them: an interior result of a sweep depends on the *values*
/// (positions, ranges, status) of points up to `HOPS` hops away, through
/// the k-NN *rows* of points up to [`ROW_HOPS`] hops away. A sweep's ranges
/// come from the points' own regions, exact for every loaded point, so the
/// chain starts at the modes: mode and influence region for the filter (2),
/// then range and bandwidth terms of the next pass (2). An upper bound for
/// every method; a shortfall is an error, never a silent difference (see
/// `sweep::check_terms`).
pub const HOPS: usize = 4;

/// Hops of points whose k-NN rows a region must hold: the mode of a point
/// [`HOPS`]` − 1` hops out reads its neighbours' spilled ranges and
/// positions, not their rows. So a region is its interior, the points
/// within `ROW_HOPS` hops with their rows, and one ring of values only
/// (dense fandisk, k = 128: 1.85 M points held for 1 M, where rows to
/// `HOPS` hops and a ring beyond held 2.08 M).
pub(super) const ROW_HOPS: usize = HOPS - 1;

/// How far a region reaches, in graph hops: [`HOPS`] of values and
/// [`ROW_HOPS`] of rows where the sweeps are given the ranges (stored by
/// the points' own regions), one hop more of each where every sweep
/// estimates them itself ([`TempSpace::Small`]): the modes `ROW_HOPS` hops
/// out read ranges one hop further, whose estimates need those points'
/// rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Reach {
    pub hops: usize,
    pub row_hops: usize,
}

impl Reach {
    pub fn of(temp_space: TempSpace) -> Reach {
        let more = usize::from(temp_space == TempSpace::Small);
        Reach {
            hops: HOPS + more,
            row_hops: ROW_HOPS + more,
        }
    }

    /// Whether each sweep estimates the ranges of the points it holds
    /// (none are stored between sweeps).
    pub fn estimates_ranges(&self) -> bool {
        self.hops > HOPS
    }
}

/// What the tiled engine keeps on temp disk for the sweeps: the choice
/// between disk and time. All give the same bits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum TempSpace {
    /// Fast where the temp directory's file system has room for it (free
    /// space at least [`TempSpace::fast_peak`]), else small.
    #[default]
    Auto,
    /// Each region's k-NN graph is stored once (compressed, about 35 bytes
    /// a point at k = 24) and read back by every sweep, and so are the
    /// ranges (32 bytes a point).
    Fast,
    /// Nothing per region is stored: every sweep rebuilds each region from
    /// the bins as the regions stage built it (a k-NN search per region and
    /// pass), one hop wider, and estimates the ranges of the points it
    /// holds; the bins stay until the last sweep.
    Small,
}

impl TempSpace {
    /// The fast layout's temp disk at its peak, estimated generously for `n`
    /// points at neighbourhood size `k`: the per-point arrays (positions,
    /// ranges, flags and status, 58 bytes a point; the normals, 24 more,
    /// when `normals`) and the region states, compressed to about a third
    /// of their `9 + 4k` bytes for each point a region holds, halos (up to
    /// the interior's size again) included. Measured: 1 030 MiB at 10 M
    /// LiDAR points, k = 24, against 1 221 MiB here; 432 MB at 1 M dense
    /// points, k = 128, normals kept, against 429 MB.
    pub fn fast_peak(n: u64, k: usize, normals: bool) -> u64 {
        let arrays = 58 + if normals { 24 } else { 0 };
        let states = (9 + 4 * k as u64) * 2 / 3;
        n.saturating_mul(arrays + states)
    }

    /// Auto resolved with the temp file system's free bytes (`None`: not
    /// known, fast) against the fast layout's estimated peak `fast`.
    pub fn resolve(self, free: Option<u64>, fast: u64) -> TempSpace {
        match (self, free) {
            (TempSpace::Auto, Some(free)) if free < fast => TempSpace::Small,
            (TempSpace::Auto, _) => TempSpace::Fast,
            (chosen, _) => chosen,
        }
    }
}

/// Free bytes for an unprivileged writer on the file system of `dir`.
fn free_bytes(dir: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: a valid NUL-terminated path and a zeroed out-parameter.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(path.as_ptr(), &mut st) };
    (rc == 0).then(|| (st.f_bavail as u64).saturating_mul(st.f_frsize as u64))
}

/// Settings of the tiled engine.
#[derive(Clone, Debug)]
pub struct Options {
    /// Bytes the program's own (anonymous) memory may use.
    pub memory: u64,
    /// Interior points per tile, forced (tests); `None`: from the budget.
    pub tile_points: Option<u64>,
    /// Spill to a temp directory made inside this one; `None`: keep bins,
    /// region states and per-point arrays in memory.
    pub spill_dir: Option<PathBuf>,
    /// A run over part of a larger scan, with that scan's global quantities
    /// ([`Part`]); `None`: the source is the whole scan.
    pub part: Option<Part>,
    /// The source's files (inputs, decoded caches), whose page cache the
    /// run measures and trims with its own temp files ([`crate::ooc::cache`]).
    pub cached: CachedFiles,
    /// Bytes of those files above which they are trimmed; `None`:
    /// [`crate::ooc::cache::trim_limit`] of the budget.
    pub page_cache: Option<u64>,
    /// Region states and ranges stored, or rebuilt in every sweep.
    pub temp_space: TempSpace,
    /// Whether the output normals are kept; else [`Outcome::normals`] is
    /// empty (a temp array of 24 bytes a point saved).
    pub normals: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            memory: 1 << 30,
            tile_points: None,
            spill_dir: None,
            part: None,
            cached: CachedFiles::default(),
            page_cache: None,
            temp_space: TempSpace::Auto,
            normals: true,
        }
    }
}

/// The outcome: per-point arrays by original index.
pub struct Outcome {
    pub settings: Settings,
    pub report: OocReport,
    /// New positions (the points that took no part as they were).
    pub positions: Store<Vec3>,
    /// Output normals (zero for the points that took no part); empty
    /// unless [`Options::normals`].
    pub normals: Store<Vec3>,
    /// Segment labels (`u64::MAX` for the points that took no part), for the mean-shift
    /// method with at least one pass.
    pub labels: Option<Store<u64>>,
    /// Each point's [`crate::core::Status`] as a byte, with a surface test
    /// (`Surface` for the points that took no part).
    pub status: Option<Store<u8>>,
    /// The temp directory, alive as long as the file-backed arrays are.
    pub temp: Option<TempDir>,
    /// A part run's needed points that are tainted (their results may
    /// differ from the whole scan's: the trusted boxes were too narrow).
    pub tainted: u64,
    /// Bandwidth-sample points taking part in this run.
    pub sample_points: u64,
}

/// Whether `MSDENOISE_DEBUG_OOC` asks for diagnostics on stderr.
/// What the per-point flags carry besides taint (see [`arrays::PointArrays::flags`]).
#[derive(Clone, Copy)]
struct FlagBits {
    /// The bandwidth-sample bit (and, in a part run, taint).
    sample: bool,
    /// Which points' ranges the side test refitted ([`arrays::refit_bit`]).
    refits: bool,
}

/// Whether a run's sweeps carry the side test's refits from the regions
/// that estimate the ranges to the regions that read them: where a later
/// pass makes the test (see [`crate::core::sides::Refitted`]). The next
/// pass then tests only the refitted points, as in memory, instead of
/// every point it holds (the test was a tenth of a dense run out of core).
fn tracks_refits(settings: &Settings, reach: Reach) -> bool {
    !reach.estimates_ranges()
        && settings.iterations > 1
        && settings.k >= crate::core::sides::MIN_NEIGHBOURS
        && settings.params.method != crate::core::Method::Laplacian
}

fn debug() -> bool {
    std::env::var_os("MSDENOISE_DEBUG_OOC").is_some()
}

/// Running state of one tiled run.
struct Engine<'a> {
    params: &'a Params,
    options: &'a Options,
    scan: Scan,
    /// The tiles the bins were cut for.
    bin_plan: Plan,
    /// The processing tiles (the bins' plan until k is known).
    plan: Plan,
    bins: Bins,
    temp: Option<TempDir>,
    report: OocReport,
    /// Spacing estimate per tile from the grid, times the calibration.
    tile_spacing: Vec<f64>,
    bin_spacing: Vec<f64>,
    /// The bandwidth sample (the whole scan's, for a part).
    sample: Option<BandwidthSample>,
    /// A part's trusted boxes in local coordinates (empty: the whole scan).
    trusted: Vec<Aabb>,
    /// The source's files and the temp directory, against the budget.
    page_cache: PageCache,
    /// [`Options::temp_space`], resolved once k is known.
    temp_space: TempSpace,
    /// The regions' share of the budget, leased by every region in memory.
    ledger: std::sync::Arc<ledger::Ledger>,
}

/// Runs the tiled engine on every point of `source`.
pub fn run(
    source: &dyn PointSource,
    params: &Params,
    options: &Options,
    progress: &dyn Progress,
) -> Result<Outcome> {
    run_selected(Input::all(source), params, options, progress)
}

/// Runs the tiled engine on the points of `source` that take part.
pub fn run_selected(
    source: Input<'_>,
    params: &Params,
    options: &Options,
    progress: &dyn Progress,
) -> Result<Outcome> {
    params.validate()?;
    // The budget is counted in what the allocator gives back.
    give_back_large_blocks();
    let t = Instant::now();
    let temp = match &options.spill_dir {
        Some(d) => Some(TempDir::new(d)?),
        None => None,
    };
    if options.part.is_some() && params.segment_labels {
        return Err(crate::Error::Incompatible(
            "segment labels are components of the whole scan: a part of it cannot number them"
                .into(),
        ));
    }
    let Some(scan) = Scan::run(source, options.part.as_ref().map(|p| p.origin))? else {
        return finalize::none_taking_part(source, params, temp);
    };
    let report = OocReport {
        points: source.len(),
        taking_part: scan.taking_part,
        non_finite: scan.non_finite,
        grid_dims: scan.grid.dims,
        grid_cell: scan.grid.cell,
        seconds_scan: t.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let mut e = Engine::bin(source, params, options, scan, temp, report)?;
    e.sample_memory();
    // Peak resident memory between the stage ends, too.
    let sampler = RssSampler::start(Duration::from_millis(100));
    let result = e.run(source, progress);
    let peaks = sampler.finish();
    result.map(|mut out| {
        out.report.add_rss_peaks(peaks);
        out
    })
}

/// A whole scan's global quantities, found without denoising it: what a
/// plan fixes for the runs over its parts.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// The local origin (the taking-part points' lower corner).
    pub origin: Vec3,
    pub taking_part: u64,
    /// The settings, with the noise estimate they came from.
    pub settings: Settings,
    pub sample: Option<BandwidthSample>,
    /// The engine's report of the scan, bins and noise estimate.
    pub report: OocReport,
}

/// The scan, bins and noise estimate of [`run_selected`], and no more;
/// `None` when no point takes part.
pub fn estimate(source: Input<'_>, params: &Params, options: &Options) -> Result<Option<Estimate>> {
    params.validate()?;
    let temp = match &options.spill_dir {
        Some(d) => Some(TempDir::new(d)?),
        None => None,
    };
    let Some(scan) = Scan::run(source, None)? else {
        return Ok(None);
    };
    let report = OocReport {
        points: source.len(),
        taking_part: scan.taking_part,
        non_finite: scan.non_finite,
        ..Default::default()
    };
    let mut e = Engine::bin(source, params, options, scan, temp, report)?;
    let settings = e.resolve()?;
    Ok(Some(Estimate {
        origin: e.scan.origin,
        taking_part: e.scan.taking_part,
        settings,
        sample: e.sample.clone(),
        report: e.report.clone(),
    }))
}

impl<'a> Engine<'a> {
    /// The bin stage: the bin plan, cut before k is known (it may come from
    /// the noise estimate over the bins) for the largest automatic k, and
    /// every point taking part to its bin. The processing tiles are cut again
    /// once k is known ([`Engine::plan_tiles`]), each reading the bins it
    /// overlaps.
    fn bin(
        source: Input<'_>,
        params: &'a Params,
        options: &'a Options,
        scan: Scan,
        temp: Option<TempDir>,
        mut report: OocReport,
    ) -> Result<Engine<'a>> {
        let target = options
            .tile_points
            .unwrap_or_else(|| budget::tile_points(options.memory, params.k));
        let plan = Plan::new(&scan.grid, target);
        let t = Instant::now();
        let bins = Bins::write(source, &scan, &plan, temp.as_ref(), options.memory)?;
        report.seconds_bin = t.elapsed().as_secs_f64();
        (report.bin_bytes_raw, report.bin_bytes_stored) = bins.bytes();
        let bin_spacing = tiles::spacing_guesses(&scan, &plan);
        let (sample, trusted) = match &options.part {
            Some(p) => (p.sample.clone(), p.local_trusted()),
            None => (BandwidthSample::choose(&scan.grid), Vec::new()),
        };
        report.page_cache_limit_bytes = options
            .page_cache
            .unwrap_or_else(|| crate::ooc::cache::trim_limit(options.memory));
        let mut cached = options.cached.clone();
        if cached.temp_base.is_none() {
            cached.temp_base = options.spill_dir.clone();
        }
        Ok(Engine {
            sample,
            trusted,
            page_cache: PageCache {
                files: cached,
                limit: report.page_cache_limit_bytes,
            },
            params,
            options,
            scan,
            bin_plan: plan.clone(),
            plan,
            bins,
            temp,
            report,
            tile_spacing: bin_spacing.clone(),
            bin_spacing,
            temp_space: options.temp_space,
            ledger: ledger::Ledger::new(budget::regions_bytes(options.memory)),
        })
    }

    /// The stages after binning, in order.
    fn run(mut self, source: Input<'_>, progress: &dyn Progress) -> Result<Outcome> {
        let t = Instant::now();
        let settings = self.resolve()?;
        self.report.seconds_noise = t.elapsed().as_secs_f64();
        self.sample_memory();
        let free = self.temp.as_ref().and_then(|t| free_bytes(t.path()));
        self.report.temp_free_bytes = free.unwrap_or(0);
        self.temp_space = self.options.temp_space.resolve(
            free,
            TempSpace::fast_peak(self.scan.taking_part, settings.k, self.options.normals),
        );
        self.plan_tiles(&settings);

        let n = self.report.points as usize;
        let sample_bits = self.sample.is_some() || self.options.part.is_some();
        let refit_bits = tracks_refits(&settings, self.reach());
        let mut arrays = PointArrays::new(
            self.temp.as_ref(),
            n,
            &settings,
            sample_bits,
            self.options.normals,
            !self.reach().estimates_ranges(),
        )?;
        let t = Instant::now();
        let regions = self.build_regions(&settings, &mut arrays, progress)?;
        self.report_regions(&regions, t);
        // The small temp space's sweeps build their regions from the bins.
        if !self.rebuilds_regions() {
            self.bins.discard()?;
        }

        let pairs = LabelPairs::new(self.temp.as_ref().map(|t| t.path()))?;
        let bits = FlagBits {
            sample: sample_bits,
            refits: refit_bits,
        };
        self.sweeps(&settings, bits, &regions, &mut arrays, &pairs, progress)?;
        drop(regions);
        self.bins.discard()?;
        let mut results = arrays.into_results();

        let t = Instant::now();
        if let Some(labels) = results.labels.as_mut() {
            pairs.merge_into(labels.as_mut_slice())?;
        }
        self.report.seconds_labels = t.elapsed().as_secs_f64();

        let t = Instant::now();
        finalize::finalize(source, self.scan.origin, &settings, &mut results)?;
        let surface = settings.surface.is_some();
        let (tainted, sample_points) = self.count_flags(&results.flags, settings.iterations);
        self.report.seconds_finalize = t.elapsed().as_secs_f64();
        self.sample_memory();
        Ok(Outcome {
            settings,
            report: self.report,
            positions: results.positions,
            normals: results.normals,
            labels: results.labels,
            status: surface.then_some(results.status),
            temp: self.temp,
            tainted,
            sample_points,
        })
    }

    /// The needed points still tainted after the last sweep (a part run),
    /// and the sample points, from the per-point flags.
    fn count_flags(&self, flags: &Store<u8>, iterations: usize) -> (u64, u64) {
        let f = flags.as_slice();
        let sample_points = if self.sample.is_some() {
            f.iter().filter(|&&b| b & part::IN_SAMPLE != 0).count() as u64
        } else {
            self.scan.taking_part
        };
        let Some(p) = &self.options.part else {
            return (0, sample_points);
        };
        let bit = part::taint_bit(iterations);
        let tainted = match &p.needed {
            Needed::Sample => f
                .iter()
                .filter(|&&b| b & part::IN_SAMPLE != 0 && b & bit != 0)
                .count(),
            Needed::Ranges(rs) => rs
                .iter()
                .map(|r| {
                    f[r.start as usize..r.end as usize]
                        .iter()
                        .filter(|&&b| b & bit != 0)
                        .count()
                })
                .sum(),
        };
        (tainted as u64, sample_points)
    }

    /// The regions stage's figures, for the report (`t`: its start).
    fn report_regions(&mut self, regions: &regions::Regions, t: Instant) {
        let s = regions.stats;
        self.report.reprocessed_points = s.reprocessed_points;
        self.report.fallback_regions = s.fallback_regions;
        self.report.loaded_points = s.loaded_points;
        self.report.split_tiles = s.split_tiles;
        self.report.widened_tiles = s.widened_tiles;
        self.report.regions = regions.count;
        self.report.regions_rebuilt = self.rebuilds_regions();
        self.report.halo_overhead =
            s.loaded_points as f64 / self.scan.taking_part.max(1) as f64 - 1.0;
        self.report.seconds_regions = t.elapsed().as_secs_f64();
        self.sample_memory();
    }

    /// The stage-end memory sample, and the page cache's: measured, then
    /// trimmed if the files have outgrown the budget.
    fn sample_memory(&mut self) {
        self.report.sample_memory(self.temp.as_ref());
        self.report.region_memory_bytes = self.ledger.capacity();
        self.report.peak_region_memory_bytes = self.ledger.peak();
        let resident = self.page_cache.files.resident_bytes();
        self.report.peak_page_cache_bytes = self.report.peak_page_cache_bytes.max(resident);
        if self.page_cache.trim_if_over() {
            self.report.page_cache_trimmed = true;
        }
    }

    /// The neighbourhood size a cloud of this many points taking part allows.
    fn k_eff(&self, k: usize) -> usize {
        let n = self
            .options
            .part
            .as_ref()
            .map_or(self.scan.taking_part, |p| p.taking_part);
        k.min(n.saturating_sub(1) as usize)
    }

    /// How far this run's regions reach.
    fn reach(&self) -> Reach {
        Reach::of(self.temp_space)
    }

    /// Whether every sweep builds its regions again instead of reading
    /// them back ([`TempSpace::Small`]).
    fn rebuilds_regions(&self) -> bool {
        self.temp_space == TempSpace::Small
    }

    /// The diagonal of the cloud's bounds.
    fn diagonal(&self) -> f64 {
        geom::norm(self.scan.local_max).max(f64::MIN_POSITIVE)
    }
}

#[cfg(test)]
mod tests {
    use super::TempSpace;

    #[test]
    fn auto_is_small_only_where_the_fast_layout_does_not_fit() {
        let fast = TempSpace::fast_peak(10_000_000, 24, false);
        // The measured peak (1 030 MiB) fits under the estimate.
        assert!(fast >= 1030 << 20, "{fast}");
        let auto = TempSpace::Auto;
        assert_eq!(auto.resolve(Some(fast), fast), TempSpace::Fast);
        assert_eq!(auto.resolve(Some(fast - 1), fast), TempSpace::Small);
        assert_eq!(auto.resolve(None, fast), TempSpace::Fast);
        // A choice made is kept.
        assert_eq!(TempSpace::Fast.resolve(Some(0), fast), TempSpace::Fast);
        assert_eq!(
            TempSpace::Small.resolve(Some(u64::MAX), fast),
            TempSpace::Small
        );
        // Normals and a larger k only add to it.
        assert!(TempSpace::fast_peak(10_000_000, 24, true) > fast);
        assert!(TempSpace::fast_peak(10_000_000, 128, false) > fast);
    }
}
