//! Progress bars on stderr for long work.

use indicatif::{ProgressBar, ProgressStyle};

pub fn bar(len: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64).with_message(what.to_string());
    bar.set_style(ProgressStyle::with_template("{msg:>16} [{bar:30}] {pos}/{len} {elapsed}").unwrap().progress_chars("=> "));
    bar
}
