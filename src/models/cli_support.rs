//! What the models' commands share: the adapter's name in reports and the
//! progress bar of long loops (hidden when stderr is not a terminal).

use crate::Device;
use std::io::IsTerminal;
use std::sync::Arc;

/// The adapter's label, or "the CPU reference" for the CPU executor.
pub fn adapter_label(device: Option<&Arc<Device>>) -> String {
    device.map(|d| d.label()).unwrap_or_else(|| "the CPU reference".to_string())
}

/// A bar of `len` steps labelled `what`.
pub fn bar(len: usize, what: &str) -> indicatif::ProgressBar {
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(&format!("{what} [{{bar:30}}] {{pos}}/{{len}} {{elapsed}}<{{eta}}"))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b
}
