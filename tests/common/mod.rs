//! Shared test helpers: one GPU device per test binary.
#![allow(dead_code)]

use percept::Device;
use std::sync::{Arc, OnceLock};

/// The test device, or None when there is no adapter. Under CI=true a missing
/// adapter fails the test instead of skipping it.
pub fn device() -> Option<Arc<Device>> {
    static DEVICE: OnceLock<Result<Arc<Device>, String>> = OnceLock::new();
    match DEVICE.get_or_init(|| Device::new().map(Arc::new).map_err(|e| e.to_string())) {
        Ok(d) => Some(d.clone()),
        Err(e) => {
            if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
                panic!("CI=true but no GPU adapter: {e}");
            }
            eprintln!("skipping GPU part: {e}");
            None
        }
    }
}
