//! `percept export`: the inference weights of a training checkpoint.
//!
//! A run's per-epoch checkpoint holds what `--resume` needs: parameters,
//! state (batch-norm statistics, a loss's σ) and the optimizer's moments and
//! step, which are about two thirds of the file. Only the final write of a
//! run drops the optimizer part (`inference_checkpoint`); a run stopped or
//! snapshotted before its planned end never gets that file. Exporting gives
//! it, as `torch.save(model.state_dict())` would: the same tensors bit for
//! bit and the same metadata (its `step` against `steps` says where in the
//! planned run the weights were taken).

use super::checkpoint::Checkpoint;
use super::trainer::inference_checkpoint;
use crate::{Error, Result};
use std::path::Path;

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exported {
    /// The model named in the metadata (`digits-mlp`, `fusionvae`, ...).
    pub model: String,
    /// Tensors written (parameters and state).
    pub kept: usize,
    /// Optimizer tensors left out, and their bytes.
    pub dropped: usize,
    pub dropped_bytes: usize,
}

impl Exported {
    /// The one-line report of the command line.
    pub fn summary(&self, out: &Path, ck: &Checkpoint) -> String {
        let at = match (ck.metadata.get("step"), ck.metadata.get("steps")) {
            (Some(step), Some(steps)) if step != steps => format!(", step {step} of a {steps}-step run"),
            (Some(step), _) => format!(", step {step}"),
            _ => String::new(),
        };
        let dropped = match self.dropped {
            0 => "it held no optimizer state".to_string(),
            n => format!("dropped {n} optimizer tensors ({:.1} MB)", self.dropped_bytes as f64 / 1e6),
        };
        format!("wrote {}: {} tensors of the {} model{at}; {dropped}", out.display(), self.kept, self.model)
    }
}

/// Writes the inference weights of the checkpoint at `weights` to `out`
/// (atomically), returning the written checkpoint and what was dropped.
/// Refuses to write over `weights` itself: that would lose the optimizer
/// state a resumed run needs.
pub fn export(weights: &Path, out: &Path) -> Result<(Checkpoint, Exported)> {
    let ck = Checkpoint::load(weights)?;
    let model = ck.metadata.get("model").cloned().ok_or_else(|| {
        Error::file(weights, "is not a percept checkpoint: its metadata names no 'model' (percept train writes one)")
    })?;
    if same_file(weights, out) {
        return Err(Error::file(
            out,
            "is the checkpoint being exported: writing over it would lose its optimizer state; give another --out",
        ));
    }
    let exported = inference_checkpoint(&ck);
    let dropped: Vec<_> = ck.tensors.iter().filter(|(n, _)| !exported.tensors.contains_key(*n)).collect();
    let dropped_bytes = dropped.iter().map(|(_, t)| t.numel() * t.dtype().size()).sum();
    let report = Exported { model, kept: exported.tensors.len(), dropped: dropped.len(), dropped_bytes };
    exported.save(out)?;
    Ok((exported, report))
}

/// Whether two paths name one existing file (through links and `..`).
fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}
