//! What a tiled run reports ([`OocReport`]), and how resident memory is
//! measured: [`rss`] reads it now, [`RssSampler`] keeps its peak from a
//! thread of its own. The engine samples at its stage ends and on a 100 ms
//! sampler; the file driver's ([`crate::job`]) read and write stages have
//! peaks of their own, which a sampler of its own catches.

use super::super::spill::TempDir;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Duration;

use crate::core::range::Bandwidth;

/// Figures of a tiled run, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct OocReport {
    pub points: u64,
    pub taking_part: u64,
    /// Points with a non-finite coordinate.
    pub non_finite: u64,
    pub grid_dims: [usize; 3],
    pub grid_cell: f64,
    pub tile_target: u64,
    pub tiles: usize,
    /// Bins the points were spilled into (tiles cut before k was known).
    pub bins: usize,
    /// Tiles as (cell box lo, hi, points).
    pub plan: Vec<([usize; 3], [usize; 3], u64)>,
    /// Regions processed per sweep (tiles and fallback regions).
    pub regions: usize,
    /// Whether every sweep rebuilt the regions from the bins instead of
    /// reading them back ([`super::TempSpace::Small`]).
    pub regions_rebuilt: bool,
    /// Free bytes on the temp directory's file system before the regions
    /// stage (0: not known), what `--temp-space auto` went by.
    pub temp_free_bytes: u64,
    pub fallback_regions: usize,
    /// Interior points whose first region could not finish them.
    pub reprocessed_points: u64,
    /// Loaded points over all regions / finite points.
    pub halo_overhead: f64,
    pub loaded_points: u64,
    /// Tiles whose region was larger than the regions' share of the budget,
    /// built as regions of parts instead (see `engine::ledger`).
    pub split_tiles: usize,
    /// Tiles built a second time from a wider box, because the points they
    /// could not finish would have needed large fallback regions.
    pub widened_tiles: usize,
    /// The regions' share of the budget, and the most of it their leases
    /// held at once (at the model's bytes a point).
    pub region_memory_bytes: u64,
    pub peak_region_memory_bytes: u64,
    /// Sweeps of the noise estimate (one per neighbourhood size tried).
    pub noise_sweeps: usize,
    /// Bandwidth used per pass.
    pub bandwidths: Vec<Bandwidth>,
    pub seconds_scan: f64,
    pub seconds_bin: f64,
    pub seconds_noise: f64,
    pub seconds_regions: f64,
    pub seconds_sweeps: Vec<f64>,
    pub seconds_labels: f64,
    pub seconds_finalize: f64,
    /// Bytes of temp files at their largest.
    pub temp_bytes_peak: u64,
    /// Bin bytes raw and as stored.
    pub bin_bytes_raw: u64,
    pub bin_bytes_stored: u64,
    /// Peak resident memory seen at stage ends, from /proc/self/status.
    pub peak_rss_anon_bytes: u64,
    pub peak_rss_file_bytes: u64,
    pub vm_hwm_bytes: u64,
    /// Peak bytes of the run's files (inputs, temp files) in the page cache,
    /// mapped or not, seen at stage ends ([`crate::ooc::cache`]).
    pub peak_page_cache_bytes: u64,
    /// Whether the files outgrew their limit and their page cache was
    /// trimmed.
    pub page_cache_trimmed: bool,
    /// That limit, in bytes ([`crate::ooc::cache::trim_limit`], or
    /// `--page-cache`).
    pub page_cache_limit_bytes: u64,
}

impl OocReport {
    /// Takes the stage-end sample: resident memory now and the size of the
    /// temp directory, kept where larger than seen before.
    pub(super) fn sample_memory(&mut self, temp: Option<&TempDir>) {
        let (anon, file, hwm) = rss();
        self.add_rss_peaks((anon, file));
        self.vm_hwm_bytes = self.vm_hwm_bytes.max(hwm);
        if let Some(t) = temp {
            self.temp_bytes_peak = self.temp_bytes_peak.max(t.disk_usage());
        }
    }

    /// Keeps peaks of (anonymous, file-backed) resident bytes seen
    /// elsewhere, e.g. by an [`RssSampler`].
    pub(super) fn add_rss_peaks(&mut self, (anon, file): (u64, u64)) {
        self.peak_rss_anon_bytes = self.peak_rss_anon_bytes.max(anon);
        self.peak_rss_file_bytes = self.peak_rss_file_bytes.max(file);
    }
}

/// Resident memory now: (anonymous, file-backed, peak total) in bytes, from
/// `/proc/self/status`; zeros where unavailable.
pub fn rss() -> (u64, u64, u64) {
    let Ok(s) = std::fs::read_to_string("/proc/self/status") else {
        return (0, 0, 0);
    };
    let field = |name: &str| {
        s.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
            .map_or(0, |kb| kb * 1024)
    };
    (field("RssAnon:"), field("RssFile:"), field("VmHWM:"))
}

/// The peaks a sampler thread keeps, and its stop flag.
#[derive(Default)]
struct Peaks {
    stop: AtomicBool,
    anon: AtomicU64,
    file: AtomicU64,
}

/// Samples resident memory on a thread of its own while alive, keeping the
/// peaks of its anonymous and file-backed parts: the peaks of a stage that
/// allocates and frees between two stage-end samples. `VmHWM` cannot tell
/// them apart (it is the peak of the sum).
///
/// The thread samples at start, then every interval, and once more when
/// told to stop; stopping wakes it, so [`RssSampler::finish`] does not
/// wait for the interval to run out. Where no thread can be started the
/// peaks stay zero: they are figures for the report, not a bound the run
/// depends on.
pub struct RssSampler {
    peaks: Arc<Peaks>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl RssSampler {
    /// Starts sampling every `interval`.
    pub fn start(interval: Duration) -> RssSampler {
        let peaks = Arc::new(Peaks::default());
        let shared = Arc::clone(&peaks);
        let thread = std::thread::Builder::new()
            .name("rss-sampler".into())
            .spawn(move || loop {
                let (anon, file, _) = rss();
                shared.anon.fetch_max(anon, Relaxed);
                shared.file.fetch_max(file, Relaxed);
                if shared.stop.load(Relaxed) {
                    return;
                }
                std::thread::park_timeout(interval);
            })
            .ok();
        RssSampler { peaks, thread }
    }

    /// Peak (anonymous, file-backed) resident bytes seen so far.
    pub fn peaks(&self) -> (u64, u64) {
        (self.peaks.anon.load(Relaxed), self.peaks.file.load(Relaxed))
    }

    /// Stops the thread after one last sample; the peak (anonymous,
    /// file-backed) resident bytes seen.
    pub fn finish(mut self) -> (u64, u64) {
        self.stop();
        self.peaks()
    }

    fn stop(&mut self) {
        self.peaks.stop.store(true, Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            // A sampler that panicked has no peaks to add: nothing to report.
            let _ = t.join();
        }
    }
}

impl Drop for RssSampler {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sampler_takes_a_last_sample_when_it_finishes() {
        // An interval longer than the test: the block is seen at the
        // latest by the last sample, taken by finish().
        let sampler = RssSampler::start(Duration::from_secs(3600));
        let block = vec![1u8; 64 << 20];
        let (anon, _) = sampler.finish();
        assert!(block.iter().all(|&b| b == 1));
        assert!(anon >= 48 << 20, "peak anonymous RSS {anon} bytes");
    }
}
