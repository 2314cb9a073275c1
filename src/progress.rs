//! The progress bars of every long command: one place for their look and for `--quiet`.

use indicatif::{ProgressBar, ProgressStyle};
use std::time::Duration;

/// A bar of `len` steps drawn with `template` (indicatif syntax), hidden with `--quiet`.
/// `len` may be 0 and set later (`set_length`).
pub fn bar(quiet: bool, len: u64, template: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b
}

/// A bar that also ticks on its own (for steps that take seconds each).
pub fn ticking_bar(quiet: bool, len: u64, template: &str) -> ProgressBar {
    let b = bar(quiet, len, template);
    b.enable_steady_tick(Duration::from_millis(200));
    b
}

/// A spinner with a message (`{msg}` in `template`), hidden with `--quiet`.
pub fn spinner(quiet: bool, template: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let s = ProgressBar::new_spinner();
    s.set_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    s.enable_steady_tick(Duration::from_millis(120));
    s
}
