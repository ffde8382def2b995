//! What the models' commands share: the backend choice, the adapter's name in
//! reports and the progress bar of long loops.

use crate::{Device, Error, Result};
use std::sync::Arc;

/// The adapter's label, or "the CPU reference" for the CPU executor.
pub fn adapter_label(device: Option<&Arc<Device>>) -> String {
    device.map(|d| d.label()).unwrap_or_else(|| "the CPU reference".to_string())
}

pub use crate::progress::bar;

/// Where a command runs: the GPU through Vulkan (the default), or the CPU
/// reference executor. The one place `--backend`'s words are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Gpu,
    Cpu,
}

impl Backend {
    pub fn parse(word: &str) -> Result<Backend> {
        match word {
            "gpu" => Ok(Backend::Gpu),
            "cpu" => Ok(Backend::Cpu),
            other => Err(Error::Invalid(format!("--backend {other}: expected gpu or cpu"))),
        }
    }
}

/// The device for `--backend gpu`, None for `--backend cpu` (the reference);
/// `AnyExecutor::new` takes either.
pub fn backend_device(backend: &str) -> Result<Option<Arc<Device>>> {
    Ok(match Backend::parse(backend)? {
        Backend::Gpu => Some(Arc::new(Device::new()?)),
        Backend::Cpu => None,
    })
}
