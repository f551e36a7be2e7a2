//! Progress bars for long runs, in one style (indicatif). Hidden when stderr is not a terminal,
//! so logs of CI runs stay readable.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` items with a message in front, showing rate and remaining time.
pub fn bar(len: u64, message: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template(
        "{msg:>12} [{bar:40.cyan/blue}] {pos}/{len} ({per_sec}, {eta} left)",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(message.to_owned());
    bar
}
