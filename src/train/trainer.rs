//! The training loop: epochs of batches from a `DataSource`, the learning
//! rate from a schedule, metrics as JSON lines, a progress bar with loss and
//! throughput, an evaluation hook and a checkpoint after every epoch, and
//! resumption from a checkpoint. Same seed, same data order and same adapter
//! give a bit-identical loss curve, interrupted or not.

use super::checkpoint::Checkpoint;
use super::optimizer::{GRAD_NORM_OUTPUT, LR_INPUT, STEP_STATE};
use super::schedule::LrSchedule;
use crate::graph::{Executor, ValueKind};
use crate::tensor::Tensor;
use crate::{Error, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Where batches come from. A batch must depend only on (epoch, index), so
/// that resumed runs see the same data as uninterrupted ones.
pub trait DataSource {
    /// Batches per epoch.
    fn batches(&self) -> usize;
    /// Samples per batch (for the throughput figure).
    fn batch_size(&self) -> usize;
    /// The graph inputs of batch `index` of `epoch`.
    fn batch(&self, epoch: usize, index: usize) -> Result<Vec<(String, Tensor)>>;
}

#[derive(Clone, Debug)]
pub struct TrainConfig {
    pub epochs: usize,
    pub schedule: LrSchedule,
    /// JSON lines: one per step and one per epoch (appended).
    pub metrics: Option<PathBuf>,
    /// Written (atomically) after every epoch.
    pub checkpoint: Option<PathBuf>,
    pub progress: bool,
    /// Extra metadata stored in every checkpoint (model name, seed, ...).
    pub metadata: BTreeMap<String, String>,
}

/// How far a run has got: epochs completed and optimizer steps taken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrainState {
    pub epoch: usize,
    pub step: usize,
}

#[derive(Clone, Debug)]
pub struct EpochReport {
    pub epoch: usize,
    pub mean_loss: f64,
    pub metrics: Vec<(String, f64)>,
    pub seconds: f64,
}

pub struct Trainer<'a, E: Executor> {
    pub exe: &'a mut E,
    pub cfg: TrainConfig,
    pub state: TrainState,
    /// Every step's loss, in order (this run only).
    pub losses: Vec<f32>,
}

/// All parameters and state values of an executor, with metadata.
pub fn checkpoint_of<E: Executor>(exe: &E, metadata: &BTreeMap<String, String>) -> Result<Checkpoint> {
    let mut ck = Checkpoint { metadata: metadata.clone(), ..Checkpoint::new() };
    for (name, _, _) in exe.persistent_values() {
        ck.tensors.insert(name.clone(), exe.read_value(&name)?);
    }
    Ok(ck)
}

/// Sets every parameter and state value of an executor (optimizer moments
/// and step included) from a checkpoint after checking names, dtypes and
/// shapes; every mismatch is reported at once. The rule for resuming
/// training; inference loads with `load_for_inference`.
pub fn load_into<E: Executor>(exe: &mut E, ck: &Checkpoint) -> Result<()> {
    let wanted = exe.persistent_values();
    let expected: Vec<(String, crate::TensorInfo)> = wanted.iter().map(|(n, i, _)| (n.clone(), i.clone())).collect();
    ck.check(&expected)?;
    for (name, _, kind) in &wanted {
        let t = &ck.tensors[name];
        match kind {
            ValueKind::Parameter => exe.set_parameter(name, t)?,
            _ => exe.set_state(name, t)?,
        }
    }
    Ok(())
}

/// Loads a checkpoint (training or inference) into an evaluation executor:
/// parameters and BN statistics; optimizer state is ignored; every other
/// mismatch is reported at once. The one rule for inference: every model's
/// `eval`, `infer`, `pose` and `fuse` loads through it. `partial`: the graph uses only part of the
/// model (generation has no target encoder), so unused tensors are fine.
pub fn load_for_inference<E: Executor>(exe: &mut E, ck: &Checkpoint, partial: bool) -> Result<()> {
    let wanted = exe.persistent_values();
    let mut view = ck.clone();
    view.tensors.retain(|n, _| wanted.iter().any(|(w, _, _)| w == n) || !(partial || n.starts_with("optimizer.")));
    let expected: Vec<(String, crate::TensorInfo)> = wanted.iter().map(|(n, i, _)| (n.clone(), i.clone())).collect();
    view.check(&expected)?;
    for (name, _, kind) in &wanted {
        match kind {
            ValueKind::Parameter => exe.set_parameter(name, &view.tensors[name])?,
            _ => exe.set_state(name, &view.tensors[name])?,
        }
    }
    Ok(())
}

/// The checkpoint without optimizer state: what `percept eval` and `fuse` need.
pub fn inference_checkpoint(ck: &Checkpoint) -> Checkpoint {
    let mut out = ck.clone();
    out.tensors.retain(|n, _| !n.starts_with("optimizer."));
    out
}

/// Sets named initial values (a model's `init` list) as parameters or state
/// values, by what the executor says each name is.
pub fn set_values<E: Executor>(exe: &mut E, values: &[(String, Tensor)]) -> Result<()> {
    let kinds = exe.persistent_values();
    for (name, t) in values {
        match kinds.iter().find(|(n, _, _)| n == name).map(|(_, _, k)| *k) {
            Some(ValueKind::Parameter) => exe.set_parameter(name, t)?,
            _ => exe.set_state(name, t)?,
        }
    }
    Ok(())
}

impl<'a, E: Executor> Trainer<'a, E> {
    pub fn new(exe: &'a mut E, cfg: TrainConfig) -> Trainer<'a, E> {
        Trainer { exe, cfg, state: TrainState::default(), losses: Vec::new() }
    }

    /// Restores parameters, optimizer state and progress from a checkpoint.
    pub fn resume(&mut self, ck: &Checkpoint) -> Result<()> {
        load_into(self.exe, ck)?;
        let get = |k: &str| -> Result<usize> {
            ck.metadata.get(k).and_then(|v| v.parse().ok()).ok_or_else(|| {
                Error::Invalid(format!(
                    "checkpoint metadata has no '{k}': it was not written by a percept training run"
                ))
            })
        };
        self.state = TrainState { epoch: get("epoch")?, step: get("step")? };
        self.purge_metrics_after(self.state.step)?;
        // The optimizer's own counter must agree with the run's step count.
        if let Ok(t) = self.exe.read_value(STEP_STATE)
            && t.as_u32()?[0] as usize != self.state.step
        {
            return Err(Error::Invalid(format!(
                "checkpoint step {} disagrees with {STEP_STATE} = {}",
                self.state.step,
                t.as_u32()?[0]
            )));
        }
        Ok(())
    }

    /// Continues the run of the checkpoint at `resume` when given (its
    /// metadata must agree with this run's on every key of `same`), else
    /// starts from `init`. Returns the step resumed after (None: a fresh start).
    pub fn resume_or_init(
        &mut self,
        resume: Option<&std::path::Path>,
        same: &[&str],
        init: impl FnOnce() -> Result<Vec<(String, Tensor)>>,
    ) -> Result<Option<usize>> {
        let Some(path) = resume else {
            set_values(self.exe, &init()?)?;
            return Ok(None);
        };
        let ck = Checkpoint::load(path)?;
        if let Some(k) = same.iter().find(|k| ck.metadata.get(**k) != self.cfg.metadata.get(**k)) {
            return Err(Error::file(
                path,
                format!("cannot resume a different run: its '{k}' differs ({} must all agree)", same.join(", ")),
            ));
        }
        self.resume(&ck)?;
        Ok(Some(self.state.step))
    }

    /// Drops the metrics log's lines of steps after `step`: an interrupted
    /// run logged steps its last checkpoint does not hold, which the resumed
    /// run logs again (TensorBoard's purge_step). Lines without a step stay,
    /// except a last line without its newline: a write the interruption cut
    /// short, which the next line logged would otherwise run into.
    fn purge_metrics_after(&self, step: usize) -> Result<()> {
        let Some(path) = &self.cfg.metrics else { return Ok(()) };
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(Error::io(path, e)),
        };
        let torn = !text.is_empty() && !text.ends_with('\n');
        let whole = if torn { &text[..text.rfind('\n').map_or(0, |i| i + 1)] } else { &text[..] };
        let later = |line: &str| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|v| v["step"].as_u64())
                .is_some_and(|s| s as usize > step)
        };
        if !torn && !whole.lines().any(later) {
            return Ok(());
        }
        let kept: String = whole.lines().filter(|l| !later(l)).map(|l| format!("{l}\n")).collect();
        crate::fsutil::write_atomic(path, kept.as_bytes())
    }

    fn log(&self, line: serde_json::Value) -> Result<()> {
        let Some(path) = &self.cfg.metrics else { return Ok(()) };
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| Error::io(path, e))?;
        writeln!(f, "{line}").map_err(|e| Error::io(path, e))
    }

    fn bar(&self, data: &dyn DataSource) -> indicatif::ProgressBar {
        let total = (self.cfg.epochs - self.state.epoch.min(self.cfg.epochs)) * data.batches();
        crate::progress::bar_unless(!self.cfg.progress, total, "training")
    }

    /// Trains from the current state to `cfg.epochs`, calling `eval` after
    /// every epoch (its metrics go to the log and the report) and then
    /// `on_epoch` with the epoch's report.
    pub fn run(
        &mut self,
        data: &dyn DataSource,
        mut eval: impl FnMut(usize, &mut E) -> Result<Vec<(String, f64)>>,
        mut on_epoch: impl FnMut(&EpochReport),
    ) -> Result<Vec<EpochReport>> {
        if data.batches() == 0 {
            return Err(Error::Invalid(
                "the training data gives no batch: is --batch larger than the training set?".into(),
            ));
        }
        let bar = self.bar(data);
        let mut reports = Vec::new();
        while self.state.epoch < self.cfg.epochs {
            let epoch = self.state.epoch;
            let t0 = Instant::now();
            let mut sum = 0.0f64;
            bar.set_prefix(format!("epoch {}/{}", epoch + 1, self.cfg.epochs));
            for i in 0..data.batches() {
                let lr = self.cfg.schedule.at(epoch, self.state.step);
                let mut batch = data.batch(epoch, i)?;
                batch.push((LR_INPUT.to_string(), Tensor::from_f32([1], vec![lr])?));
                let feed: Vec<(&str, &Tensor)> = batch.iter().map(|(n, t)| (n.as_str(), t)).collect();
                let out = self.exe.run(&feed)?;
                let loss = out.get("loss")?.as_f32()?[0];
                let grad_norm = out.get(GRAD_NORM_OUTPUT).ok().and_then(|t| t.as_f32().ok().map(|v| v[0]));
                if !loss.is_finite() {
                    return Err(Error::Invalid(format!(
                        "the loss became {loss} at epoch {epoch}, step {}",
                        self.state.step
                    )));
                }
                self.state.step += 1;
                self.losses.push(loss);
                sum += loss as f64;
                let mut line = json!({"kind": "step", "epoch": epoch, "batch": i, "step": self.state.step, "lr": lr,
                    "loss": loss, "grad_norm": grad_norm});
                // The step graph's other small f32 outputs (FusionVAE's recon, kl, kl_groups) go along.
                for (name, t) in &out.0 {
                    if name != "loss"
                        && name != GRAD_NORM_OUTPUT
                        && t.numel() <= 16
                        && let Ok(v) = t.as_f32()
                    {
                        line[name] = if v.len() == 1 { json!(v[0]) } else { json!(v) };
                    }
                }
                self.log(line)?;
                let rate = ((i + 1) * data.batch_size()) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
                bar.set_message(format!("loss {loss:.4}, {rate:.0} samples/s"));
                bar.inc(1);
            }
            self.state.epoch += 1;
            let metrics = eval(epoch, self.exe)?;
            let report = EpochReport {
                epoch,
                mean_loss: sum / data.batches() as f64,
                metrics,
                seconds: t0.elapsed().as_secs_f64(),
            };
            // Samples seen so far: the x axis of a learning curve (`percept curves`).
            let samples = self.state.step * data.batch_size();
            let mut line = json!({"kind": "epoch", "epoch": epoch, "step": self.state.step, "samples": samples,
                "loss": report.mean_loss, "seconds": report.seconds});
            for (k, v) in &report.metrics {
                line[k] = json!(v);
            }
            self.log(line)?;
            if let Some(path) = &self.cfg.checkpoint {
                let mut meta = self.cfg.metadata.clone();
                meta.insert("epoch".into(), self.state.epoch.to_string());
                meta.insert("step".into(), self.state.step.to_string());
                checkpoint_of(self.exe, &meta)?.save(path)?;
            }
            bar.suspend(|| on_epoch(&report));
            reports.push(report);
        }
        bar.finish_and_clear();
        Ok(reports)
    }
}
