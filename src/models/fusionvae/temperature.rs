//! Sampling at a temperature below 1, as NVAE does for its pictures: every
//! prior's standard deviation is scaled by t (`Config::temperature`, in the
//! Generate graph), and the generator's batch-norm running statistics are
//! re-estimated from samples at that temperature. The statistics a model
//! learned belong to t = 1; at t < 1 the generator's activations spread
//! less, so normalising them with the old statistics washes the samples out
//! (NVAE re-estimates them before drawing its samples; here t = 0.6
//! without it only blurred the strokes: the README's K = 0 pictures). The
//! readjustment samples the unconditional prior (K = 0), the distribution
//! the running statistics of a generator describe; the context encoder's
//! statistics (the views' path) are left as trained.

use super::Config;
use super::graph::{self, Mode};
use super::job::run_tasks;
use crate::Result;
use crate::data::fusion::{MAX_VIEWS, Task};
use crate::data::mnist::PIXELS;
use crate::device::Device;
use crate::graph::{AnyExecutor, Plan};
use crate::train::checkpoint::Checkpoint;
use crate::train::trainer::{checkpoint_of, load_for_inference};
use std::sync::Arc;

/// Samples per readjustment batch.
pub const READJUST_BATCH: usize = 32;
/// Batches: with batch norm's momentum of 0.1 the running statistics keep
/// 0.9^100 (3e-5) of the trained ones.
pub const READJUST_RUNS: usize = 100;
/// Noise offsets of the readjustment, apart from those pictures use (1000 + sample).
const READJUST_OFFSET: u64 = 1 << 20;

/// Whether a batch-norm statistic belongs to the generator's path (not the views' encoder).
fn readjusted(name: &str) -> bool {
    (name.ends_with(".running_mean") || name.ends_with(".running_var")) && !name.starts_with("context.")
}

/// `ck` with the running statistics of the generator's batch norms
/// re-estimated from `runs` batches (`READJUST_RUNS` for `percept fuse`) of
/// prior samples at `cfg.temperature`. Deterministic: fixed noise offsets,
/// fixed order.
pub fn readjust_batch_norm(
    cfg: &Config,
    ck: &Checkpoint,
    runs: usize,
    device: Option<&Arc<Device>>,
) -> Result<Checkpoint> {
    let cfg = Config { bn_batch_stats: true, ..cfg.clone() };
    let plan = Plan::new(&graph::build(&cfg, Mode::Generate, READJUST_BATCH)?.graph)?;
    let mut exe = AnyExecutor::new(device, &plan)?;
    load_for_inference(&mut exe, ck, true)?;
    let blank = Task { target: [0.0; PIXELS], views: [[0.0; PIXELS]; MAX_VIEWS] };
    let tasks = vec![blank; READJUST_BATCH];
    let bar = crate::progress::bar(runs, "readjusting batch norm");
    for run in 0..runs {
        run_tasks(&mut exe, READJUST_BATCH, &tasks, 0, READJUST_OFFSET + run as u64, false)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let stats = checkpoint_of(&exe, &ck.metadata)?;
    let mut out = ck.clone();
    for (name, t) in stats.tensors.into_iter().filter(|(n, _)| readjusted(n)) {
        out.tensors.insert(name, t);
    }
    Ok(out)
}
