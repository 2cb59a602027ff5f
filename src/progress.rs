//! Progress on the terminal with indicatif: one line per step, with its
//! point count and time. Nothing is drawn when stderr is not a terminal.

use crate::core::Progress;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::sync::Mutex;

/// A [`Progress`] that draws indicatif bars on stderr.
pub struct TerminalProgress {
    multi: MultiProgress,
    current: Mutex<Option<ProgressBar>>,
}

impl TerminalProgress {
    /// Bars on stderr, or hidden when `quiet` (indicatif also hides them
    /// when stderr is not a terminal).
    pub fn new(quiet: bool) -> TerminalProgress {
        let target = if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        TerminalProgress {
            multi: MultiProgress::with_draw_target(target),
            current: Mutex::new(None),
        }
    }
}

impl Progress for TerminalProgress {
    fn begin(&self, step: &str, total: u64) {
        let bar = self.multi.add(ProgressBar::new(total));
        let style = ProgressStyle::with_template(
            "{spinner} {prefix:>10} {human_len} points {elapsed_precise} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_spinner());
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

    fn end(&self, _step: &str) {
        if let Ok(mut c) = self.current.lock() {
            if let Some(bar) = c.take() {
                bar.finish_with_message("done");
            }
        }
    }
}
