//! What a run did, in one shape for the in-memory path and the tiled
//! engine: the parameters used, counts, times per stage, memory.

use super::select::ClassCounts;
use super::Job;
use crate::core::{self, PassStats, Settings, Status};
use crate::ooc::{OocReport, Outcome};
use serde::Serialize;
use std::path::PathBuf;

/// The report of one job (`--report FILE.json` writes it as JSON).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub input: PathBuf,
    pub output: PathBuf,
    /// `in-memory` or `tiled`.
    pub engine: &'static str,
    /// Which writer wrote the output: `mmap patch` (LAS copied and X, Y, Z
    /// patched), `streamed` (one pass over the input in point order),
    /// `in-memory writer`, or for points held in memory
    /// ([`super::points`]) `none: returned to the caller`.
    pub output_written_by: &'static str,
    pub threads: usize,
    /// The budget used: `--memory`, or lower to fit `memory_limit`.
    pub memory_budget_bytes: u64,
    /// The system's limit on the process's memory, when it lowered the
    /// budget.
    pub memory_limit: Option<super::limits::Limit>,
    pub points: u64,
    /// Points with a non-finite coordinate, left where they were.
    pub non_finite: u64,
    /// Points denoised: finite and selected.
    pub taking_part: u64,
    /// Which points were selected: the rule, the counts per class.
    pub selection: ClassCounts,
    /// What the surface test made of the points taking part.
    pub surface: SurfaceCounts,
    /// The parameters used, once the automatic choices were made.
    pub settings: Settings,
    /// Figures of each pass (the tiled engine reports the bandwidth).
    pub passes: Vec<PassStats>,
    pub seconds: Seconds,
    pub memory: Memory,
    /// The tiled engine's own figures: plan, regions, halo, bins.
    pub tiled: Option<OocReport>,
    /// A catalog part's halo: how it was run.
    pub part: Option<PartFigures>,
}

/// How a part of a catalog was run (see `job::catalog`).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct PartFigures {
    /// The halo margin that left every own point clean.
    pub margin: f64,
    /// Runs it took (the margin doubles after each tainted one).
    pub attempts: usize,
    /// Points in the run: the part's files and their halo.
    pub points_in_run: u64,
}

/// Points the surface test held back or flagged (see `core::surface`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct SurfaceCounts {
    /// Whether the test ran (it needs a noise estimate and the mean-shift
    /// method; the cap alone holds for every method).
    pub tested: bool,
    /// In a volume (vegetation): not moved.
    pub volume: u64,
    /// Isolated or far off its neighbours' surface: not moved, flagged.
    pub outlier: u64,
    /// Moved farther than the cap: put back, flagged.
    pub capped: u64,
}

impl SurfaceCounts {
    /// Counts of a run's status bytes.
    pub fn of(status: &[u8], tested: bool) -> SurfaceCounts {
        let mut c = SurfaceCounts {
            tested,
            ..Default::default()
        };
        for &s in status {
            match Status::from_u8(s) {
                Status::Volume => c.volume += 1,
                Status::Outlier => c.outlier += 1,
                Status::Capped => c.capped += 1,
                Status::Surface => {}
            }
        }
        c
    }

    /// Points flagged as noise.
    pub fn flagged(&self) -> u64 {
        self.outlier + self.capped
    }
}

/// Seconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Seconds {
    pub read: f64,
    pub noise_estimate: f64,
    /// The k-NN graph (in memory) or the regions: graphs, completeness,
    /// fallback regions and the first pass's ranges (tiled).
    pub neighbors: f64,
    /// Each pass of the four steps.
    pub passes: Vec<f64>,
    pub labels: f64,
    pub write: f64,
    pub wall: f64,
}

/// Peak memory.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Memory {
    /// The program's own memory (heap and anonymous maps).
    pub peak_rss_anon_bytes: u64,
    /// File pages mapped by the program: the input's and the temp files'
    /// maps (page cache, which the kernel can drop).
    pub peak_rss_file_bytes: u64,
    /// Temp files at their largest (the tiled engine's spill, decoded inputs).
    pub temp_bytes_peak: u64,
    /// The run's files (inputs, temp files) in the page cache, mapped or
    /// not, at their largest (tiled path, at stage ends); kept near the
    /// budget once the files outgrow it ([`crate::ooc::cache`]).
    pub peak_page_cache_bytes: u64,
}

impl Memory {
    /// Folds in a (peak anonymous, peak file-backed) observation.
    pub fn observe(&mut self, (anon, file): (u64, u64)) {
        self.peak_rss_anon_bytes = self.peak_rss_anon_bytes.max(anon);
        self.peak_rss_file_bytes = self.peak_rss_file_bytes.max(file);
    }
}

impl Report {
    fn new(
        job: &Job,
        engine: &'static str,
        written_by: &'static str,
        settings: Settings,
    ) -> Report {
        Report {
            input: job.input.clone(),
            output: job.output.clone(),
            engine,
            output_written_by: written_by,
            threads: rayon::current_num_threads(),
            memory_budget_bytes: job.memory,
            memory_limit: None,
            points: 0,
            non_finite: 0,
            taking_part: 0,
            selection: ClassCounts::default(),
            surface: SurfaceCounts::default(),
            settings,
            passes: Vec::new(),
            seconds: Seconds::default(),
            memory: Memory::default(),
            tiled: None,
            part: None,
        }
    }

    /// The report of the in-memory path.
    pub(super) fn in_memory(job: &Job, r: &core::Report) -> Report {
        let mut out = Report::new(job, "in-memory", "in-memory writer", r.settings.clone());
        out.points = r.points as u64;
        out.non_finite = r.non_finite as u64;
        out.taking_part = r.taking_part as u64;
        out.passes = r.passes.clone();
        out.seconds.noise_estimate = r.seconds_noise_estimate;
        out.seconds.neighbors = r.seconds_neighbors;
        out.seconds.passes = r
            .passes
            .iter()
            .map(|p| {
                p.seconds.range + p.seconds.mean_shift + p.seconds.clustering + p.seconds.filter
            })
            .collect();
        out
    }

    /// The report of the tiled engine.
    pub(super) fn tiled(
        job: &Job,
        o: &Outcome,
        written_by: &'static str,
        cache_bytes: u64,
    ) -> Report {
        let r = &o.report;
        let mut out = Report::new(job, "tiled", written_by, o.settings.clone());
        out.points = r.points;
        out.non_finite = r.non_finite;
        out.taking_part = r.taking_part;
        out.passes = r
            .bandwidths
            .iter()
            .map(|&b| PassStats {
                bandwidth: Some(b),
                ..Default::default()
            })
            .collect();
        out.seconds.noise_estimate = r.seconds_noise;
        out.seconds.neighbors = r.seconds_regions;
        out.seconds.passes = r.seconds_sweeps.clone();
        out.seconds.labels = r.seconds_labels;
        out.memory
            .observe((r.peak_rss_anon_bytes, r.peak_rss_file_bytes));
        out.memory.temp_bytes_peak = r.temp_bytes_peak + cache_bytes;
        out.memory.peak_page_cache_bytes = r.peak_page_cache_bytes;
        out.tiled = Some(r.clone());
        out
    }
}
