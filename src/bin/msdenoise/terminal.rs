//! The terminal's view of a run: one indicatif line per step, with points
//! done, rate and ETA where the step reports them. Hidden with `--quiet`,
//! and by indicatif itself when stderr is not a terminal.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use msdenoise::job::Report;
use msdenoise::progress::Progress;
use std::sync::Mutex;

/// A [`Progress`] that draws on stderr.
pub struct Bars {
    multi: MultiProgress,
    current: Mutex<Option<ProgressBar>>,
}

impl Bars {
    /// Bars on stderr, or none when `quiet`.
    pub fn new(quiet: bool) -> Bars {
        let target = if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        Bars {
            multi: MultiProgress::with_draw_target(target),
            current: Mutex::new(None),
        }
    }
}

impl Progress for Bars {
    fn begin(&self, step: &str, total: u64) {
        let bar = self.multi.add(ProgressBar::new(total));
        let style = ProgressStyle::with_template(
            "{spinner} {prefix:>10} [{bar:30}] {human_pos}/{human_len} points {per_sec} ETA {eta} ({elapsed})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(step.to_string());
        // The ticker is a thread of its own: none for bars nobody sees.
        if !self.multi.is_hidden() {
            bar.enable_steady_tick(std::time::Duration::from_millis(200));
        }
        if let Ok(mut c) = self.current.lock() {
            *c = Some(bar);
        }
    }

    fn advance(&self, done: u64) {
        if let Ok(c) = self.current.lock() {
            if let Some(bar) = c.as_ref() {
                bar.inc(done);
            }
        }
    }

    fn end(&self, _step: &str) {
        if let Ok(mut c) = self.current.lock() {
            if let Some(bar) = c.take() {
                // Steps that report no progress on the way end full.
                if let Some(len) = bar.length() {
                    bar.set_position(len);
                }
                bar.finish();
            }
        }
    }
}

/// The run's summary on stderr: what was done, where the time went, and
/// (tiled) the plan and memory.
pub fn summary(r: &Report) {
    let s = &r.settings;
    let noise = s
        .noise
        .map(|e| format!(", noise {:.3} × spacing", e.ratio()))
        .unwrap_or_default();
    let rate = r.points as f64 / r.seconds.wall.max(1e-9);
    selection(r);
    let Some(t) = &r.tiled else {
        eprintln!(
            "msdenoise: {} points, method {:?}, k = {}, {} pass(es){noise}; {:.3} s ({:.0} points/s)",
            r.points, s.params.method, s.k, s.iterations, r.seconds.wall, rate
        );
        return;
    };
    let mb = |b: u64| b as f64 / (1 << 20) as f64;
    eprintln!(
        "msdenoise: {} points (tiled), method {:?}, k = {}, {} pass(es){noise}; {} tiles, {} regions, \
         halo overhead {:.1} %, {} points re-processed in {} fallback regions",
        r.points,
        s.params.method,
        s.k,
        s.iterations,
        t.tiles,
        t.regions,
        100.0 * t.halo_overhead,
        t.reprocessed_points,
        t.fallback_regions
    );
    let passes: Vec<String> = r.seconds.passes.iter().map(|x| format!("{x:.2}")).collect();
    eprintln!(
        "msdenoise: time: read {:.2} s, scan {:.2} s, bin {:.2} s, noise {:.2} s, regions {:.2} s, \
         passes [{}] s, labels {:.2} s, write {:.2} s; total {:.2} s ({rate:.0} points/s)",
        r.seconds.read,
        t.seconds_scan,
        t.seconds_bin,
        r.seconds.noise_estimate,
        r.seconds.neighbors,
        passes.join(", "),
        r.seconds.labels,
        r.seconds.write,
        r.seconds.wall,
    );
    eprintln!(
        "msdenoise: memory: peak RSS anon {:.0} MiB, file {:.0} MiB; temp disk peak {:.0} MiB{}",
        mb(r.memory.peak_rss_anon_bytes),
        mb(r.memory.peak_rss_file_bytes),
        mb(r.memory.temp_bytes_peak),
        if t.regions_rebuilt {
            format!(
                " (small: regions rebuilt each pass; {:.0} MiB were free)",
                mb(t.temp_free_bytes)
            )
        } else {
            String::new()
        }
    );
}

/// The selection and the surface test's counts, when there is anything to
/// say (points kept by class, held back or flagged).
fn selection(r: &Report) {
    let sel = &r.selection;
    if sel.kept > 0 {
        let rows: Vec<String> = sel
            .classes
            .iter()
            .map(|c| format!("{} {} {}/{}", c.class, c.name, c.selected, c.points))
            .collect();
        eprintln!(
            "msdenoise: denoised {} of {} points: {}; kept as they were: {} (class, name, selected/points: {})",
            sel.selected,
            r.points,
            sel.rule,
            sel.kept,
            rows.join(", ")
        );
    }
    let s = &r.surface;
    if s.volume + s.flagged() > 0 {
        eprintln!(
            "msdenoise: not moved: {} in volumes (vegetation), {} outliers, {} beyond the cap",
            s.volume, s.outlier, s.capped,
        );
    }
}
