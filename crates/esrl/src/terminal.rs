//! The command line's [`Observer`]: a progress bar on standard error for long work, and its
//! notes printed there.

use esrl_run::observe::Observer;
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;

/// Progress bars over `unit`s (hidden when quiet) and notes, on standard error.
pub struct Terminal {
    quiet: bool,
    unit: &'static str,
    bar: Mutex<Option<ProgressBar>>,
}

impl Terminal {
    /// Bars counting `unit`s ("regions", "runs"); no bars at all when `quiet` (notes still
    /// print).
    pub fn new(quiet: bool, unit: &'static str) -> Terminal {
        Terminal { quiet, unit, bar: Mutex::new(None) }
    }

    fn with_bar(&self, f: impl FnOnce(&mut Option<ProgressBar>)) {
        f(&mut self.bar.lock().unwrap_or_else(|e| e.into_inner()));
    }
}

impl Observer for Terminal {
    fn start(&self, what: &str, total: u64) {
        let bar = if self.quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
        // Episodes come with their rate and the trainer's status; regions with their count.
        let rate = if self.unit == "episodes" { "  {per_sec}" } else { "" };
        let status = if self.unit == "episodes" { "  {msg}" } else { "" };
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {}{rate}  eta {{eta}}{status}",
                self.unit
            ))
            .expect("template")
            .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        self.with_bar(|b| *b = Some(bar));
    }

    fn advance(&self) {
        self.with_bar(|b| {
            if let Some(bar) = b {
                bar.inc(1);
            }
        });
    }

    fn total(&self, total: u64) {
        self.with_bar(|b| {
            if let Some(bar) = b {
                bar.set_length(total);
            }
        });
    }

    fn progress(&self, done: u64, status: &str) {
        self.with_bar(|b| {
            if let Some(bar) = b {
                bar.set_message(status.to_string());
                bar.set_position(done);
            }
        });
    }

    fn detail(&self, text: &str) {
        if !self.quiet {
            self.note(text);
        }
    }

    fn finish(&self) {
        self.with_bar(|b| {
            if let Some(bar) = b.take() {
                bar.finish_and_clear();
            }
        });
    }

    fn note(&self, text: &str) {
        // Above the bar, which is drawn again below.
        let printed =
            self.bar.lock().unwrap_or_else(|e| e.into_inner()).as_ref().map(|bar| bar.suspend(|| eprintln!("{text}")));
        if printed.is_none() {
            eprintln!("{text}");
        }
    }
}
