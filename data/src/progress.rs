//! The terminal progress bar of long generation runs (indicatif), kept here so every caller
//! shows the same bar.

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar over `total` samples on stderr; indicatif hides it when stderr is not a
/// terminal, so logs and CI output stay clean.
pub fn sample_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style = ProgressStyle::with_template(
        "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} ({per_sec}, eta {eta})",
    )
    // The template is a constant; the fallback only keeps this total.
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}
