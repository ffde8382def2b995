//! The one progress bar of long loops: on stderr, `what` as its prefix (a
//! caller may change it, as training does per epoch), the position, the
//! elapsed time and an estimate of what is left, and a message. Hidden when
//! stderr is not a terminal (CI logs, pipes) or the caller asks (JSON output),
//! so it never mixes with what a program reads from stdout.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

/// A bar of `len` steps labelled `what`.
pub fn bar(len: usize, what: &str) -> ProgressBar {
    bar_unless(false, len, what)
}

/// `bar`, or a hidden one when `hidden` (e.g. for `--json`).
pub fn bar_unless(hidden: bool, len: usize, what: &str) -> ProgressBar {
    if hidden || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len as u64);
    b.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {elapsed}<{eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b.set_prefix(what.to_string());
    b
}
