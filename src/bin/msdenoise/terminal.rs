//! The terminal's view of a run: one indicatif line per step, with points
//! done, rate and ETA where the step reports them. Hidden with `--quiet`,
//! and by indicatif itself when stderr is not a terminal.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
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
