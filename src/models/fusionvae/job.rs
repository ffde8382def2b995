//! Training FusionVAE (sec. 5.4.4-5.4.5): an endless stream of fusion tasks,
//! K drawn uniformly from 0..=3 per batch, AdaMax with a cosine learning
//! rate from 1e-2 to 1e-4, KL warm-up (beta 0 -> 1 over `warmup` steps) with
//! KL balancing during the warm-up. A step is one graph, one submit.

use super::Config;
use super::curve::{CurveEvaluator, HeldOut, row_metrics};
use super::graph::{self, BALANCE, BETA, Mode, OFFSET, PRESENT, TARGET, VIEWS};
use crate::data::fusion::{FusionSource, MAX_VIEWS, Task, views_of_batch};
use crate::data::mnist::{PIXELS, SIDE, Split};
use crate::graph::Executor;
use crate::tensor::Tensor;
pub use crate::train::trainer::load_for_inference;
use crate::train::trainer::{DataSource, EpochReport, checkpoint_of, inference_checkpoint, set_values};
use crate::train::{Checkpoint, LrSchedule, TrainConfig, Trainer};
use crate::{Error, Result};

/// Steps between checkpoints and epoch lines (the stream itself has no epochs).
pub const STEPS_PER_EPOCH: usize = 50;

/// The graph inputs for a list of tasks with the first `k` views present;
/// `offset` selects the latent noise.
///
/// No view slot is left blank. The context encoder's batch normalisation
/// takes its statistics over every slot, so blank slots would make them
/// depend on K (a batch at K = 1 is two-thirds blank images, one at K = 0
/// all blank), and the running statistics that evaluation uses would be a
/// mix of those, matching no K. So an absent slot repeats the task's
/// present views (slot v holds view v mod K), and at K = 0 holds the views
/// of the next task in the list. The present mask keeps every absent slot
/// out of every aggregation, whatever it holds, so the slots change only
/// the statistics, never what a model sees of its task.
pub fn task_inputs(tasks: &[Task], k: usize, offset: u64, with_target: bool) -> Result<Vec<(String, Tensor)>> {
    let b = tasks.len();
    let k = k.min(MAX_VIEWS);
    let mut views = vec![0.0f32; b * MAX_VIEWS * PIXELS];
    let mut present = vec![0.0f32; b * MAX_VIEWS];
    for (i, t) in tasks.iter().enumerate() {
        for v in 0..MAX_VIEWS {
            let shown = if k == 0 { &tasks[(i + 1) % b].views[v] } else { &t.views[v % k] };
            views[(i * MAX_VIEWS + v) * PIXELS..][..PIXELS].copy_from_slice(shown);
            present[i * MAX_VIEWS + v] = if v < k { 1.0 } else { 0.0 };
        }
    }
    let mut out = vec![
        (VIEWS.to_string(), Tensor::from_f32([b * MAX_VIEWS, 1, SIDE, SIDE], views)?),
        (PRESENT.to_string(), Tensor::from_f32([b, MAX_VIEWS, 1, 1, 1], present)?),
        (OFFSET.to_string(), Tensor::from_u32([2], vec![offset as u32, (offset >> 32) as u32])?),
    ];
    if with_target {
        let target: Vec<f32> = tasks.iter().flat_map(|t| t.target).collect();
        out.push((TARGET.to_string(), Tensor::from_f32([b, 1, SIDE, SIDE], target)?));
    }
    Ok(out)
}

/// Runs `exe` on `tasks` (at most `batch`; the graph's static batch is filled
/// with copies of the first task, whose results the caller ignores).
pub fn run_tasks<E: Executor>(
    exe: &mut E,
    batch: usize,
    tasks: &[Task],
    k: usize,
    offset: u64,
    with_target: bool,
) -> Result<crate::graph::Outputs> {
    let mut padded = tasks.to_vec();
    padded.resize(batch, tasks[0].clone());
    let inputs = task_inputs(&padded, k, offset, with_target)?;
    let feed: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    exe.run(&feed)
}

/// The live training stream: batch (epoch, index) is global step s =
/// epoch * STEPS_PER_EPOCH + index, tasks s*B .. s*B+B-1 of the seed's stream.
pub struct TaskStream {
    pub source: FusionSource,
    pub cfg: Config,
}

impl TaskStream {
    pub fn steps_per_epoch(cfg: &Config) -> usize {
        if cfg.steps.is_multiple_of(STEPS_PER_EPOCH) { STEPS_PER_EPOCH } else { cfg.steps }
    }
    /// KL weight beta and the KL balancing switch at a step.
    pub fn warmup(cfg: &Config, step: usize) -> (f32, f32) {
        let beta = ((step + 1) as f32 / cfg.warmup.max(1) as f32).min(1.0);
        (beta, if step < cfg.warmup { 1.0 } else { 0.0 })
    }
}

impl DataSource for TaskStream {
    fn batches(&self) -> usize {
        TaskStream::steps_per_epoch(&self.cfg)
    }
    fn batch_size(&self) -> usize {
        self.cfg.batch
    }
    fn batch(&self, epoch: usize, index: usize) -> Result<Vec<(String, Tensor)>> {
        let step = epoch * self.batches() + index;
        let b = self.cfg.batch as u64;
        let tasks: Vec<Task> = (0..b).map(|i| self.source.task(self.cfg.seed, step as u64 * b + i, None)).collect();
        let k = views_of_batch(self.cfg.seed, step as u64);
        let mut inputs = task_inputs(&tasks, k, step as u64, true)?;
        if self.cfg.arch.latent() {
            let (beta, balance) = TaskStream::warmup(&self.cfg, step);
            inputs.push((BETA.to_string(), Tensor::from_f32(crate::Shape::scalar(), vec![beta])?));
            inputs.push((BALANCE.to_string(), Tensor::from_f32(crate::Shape::scalar(), vec![balance])?));
        }
        Ok(inputs)
    }
}

/// Steps of the learning-rate ramp: 5% of the run.
pub fn lr_warmup(steps: usize) -> usize {
    (steps / 20).max(1)
}

pub struct TrainJob {
    pub cfg: Config,
    pub out: std::path::PathBuf,
    pub metrics: Option<std::path::PathBuf>,
    pub resume: Option<std::path::PathBuf>,
    pub progress: bool,
    /// Held-out evaluation every N steps (the learning curve), into the metrics log.
    pub held_out: Option<HeldOut>,
}

pub struct TrainOutcome {
    pub reports: Vec<EpochReport>,
    pub losses: Vec<f32>,
    pub seconds: f64,
}

impl TrainJob {
    /// Trains on `exe` (a plan of `graph::build(cfg, Mode::Train, cfg.batch)`),
    /// checkpointing after every epoch; the final file at `out` holds the
    /// parameters and BN statistics only.
    pub fn run<T: Executor>(&self, exe: &mut T, mut say: impl FnMut(&str)) -> Result<TrainOutcome> {
        let t0 = std::time::Instant::now();
        let source = FusionSource::load(self.cfg.dataset, Split::Train)?;
        let stream = TaskStream { source, cfg: self.cfg.clone() };
        let spe = TaskStream::steps_per_epoch(&self.cfg);
        let mut meta = self.cfg.metadata();
        meta.insert("parameters".into(), graph::parameter_count(&self.cfg)?.to_string());
        let resumed = self.resume.as_ref().map(|p| Checkpoint::load(p).map(|ck| (p, ck))).transpose()?;
        let filled_from = match &resumed {
            Some((path, ck)) => {
                check_same_run(&self.cfg, &ck.metadata)?;
                let from = views_filled_from(ck)?;
                if !ck.metadata.contains_key(VIEWS_FILLED_FROM) {
                    say(&format!(
                        "{} was trained with blank absent-view slots; from step {from} on they hold real views \
                         (task_inputs)",
                        path.display()
                    ));
                }
                from
            }
            None => 0,
        };
        meta.insert(VIEWS_FILLED_FROM.into(), filled_from.to_string());
        let tcfg = TrainConfig {
            epochs: self.cfg.steps / spe,
            schedule: LrSchedule::WarmupCosine {
                warmup_steps: lr_warmup(self.cfg.steps),
                from: self.cfg.lr_max,
                to: self.cfg.lr_min,
                total_steps: self.cfg.steps,
            },
            metrics: self.metrics.clone(),
            checkpoint: Some(self.out.clone()),
            progress: self.progress,
            metadata: meta.clone(),
        };
        let mut trainer = Trainer::new(exe, tcfg);
        match &resumed {
            Some((path, ck)) => {
                trainer.resume(ck)?;
                say(&format!("resumed from {} after step {}", path.display(), trainer.state.step));
            }
            None => {
                // The scoring graph declares every parameter (both encoders) and BN statistic.
                set_values(trainer.exe, &graph::build(&self.cfg, Mode::Score, 1)?.init)?;
            }
        }
        let steps = self.cfg.steps;
        let mut curve = self.held_out.as_ref().map(|h| CurveEvaluator::new(&self.cfg, h)).transpose()?;
        let reports = trainer.run(
            &stream,
            |epoch, exe| {
                let step = (epoch + 1) * spe;
                let (beta, _) = TaskStream::warmup(&stream.cfg, step - 1);
                let mut metrics = vec![("beta".to_string(), beta as f64)];
                if let Some(c) = curve.as_mut().filter(|c| c.due(step)) {
                    metrics.extend(row_metrics(&c.evaluate(exe)?));
                }
                Ok(metrics)
            },
            |r| {
                let held: String = r
                    .metrics
                    .iter()
                    .filter(|(k, _)| k == "eval_mse_min" || k == "eval_nll")
                    .map(|(k, v)| format!("  held-out {} {:.2}e-2", &k[5..], v * 100.0))
                    .collect();
                say(&format!(
                    "step {:>6}/{steps}  loss {:.4} nats/dim  beta {:.2}  {:.1} s{held}",
                    (r.epoch + 1) * spe,
                    r.mean_loss,
                    r.metrics[0].1,
                    r.seconds
                ))
            },
        )?;
        let mut final_meta = meta;
        final_meta.insert("epoch".into(), trainer.state.epoch.to_string());
        final_meta.insert("step".into(), trainer.state.step.to_string());
        final_meta.insert("train_seconds".into(), format!("{:.0}", t0.elapsed().as_secs_f64()));
        inference_checkpoint(&checkpoint_of(trainer.exe, &final_meta)?).save(&self.out)?;
        Ok(TrainOutcome { reports, losses: trainer.losses.clone(), seconds: t0.elapsed().as_secs_f64() })
    }
}

/// Metadata key: the first step whose batches had no blank view slot
/// (task_inputs). Runs begun before that fix record the step they resumed at.
pub const VIEWS_FILLED_FROM: &str = "views_filled_from_step";

/// The step from which a checkpoint's run filled its absent view slots: as
/// recorded, else (a run begun before the fix) the checkpoint's own step.
fn views_filled_from(ck: &Checkpoint) -> Result<usize> {
    let key = if ck.metadata.contains_key(VIEWS_FILLED_FROM) { VIEWS_FILLED_FROM } else { "step" };
    ck.metadata
        .get(key)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| Error::Invalid(format!("checkpoint metadata has no numeric '{key}'")))
}

fn check_same_run(cfg: &Config, meta: &std::collections::BTreeMap<String, String>) -> Result<()> {
    let want = cfg.metadata();
    let diff: Vec<String> =
        ["arch", "agg", "posterior", "likelihood", "config", "width", "batch", "steps", "seed", "dataset"]
            .iter()
            .filter(|k| meta.get(**k) != want.get(**k))
            .map(|k| format!("{k}: checkpoint {:?}, now {:?}", meta.get(*k), want.get(*k)))
            .collect();
    if diff.is_empty() {
        Ok(())
    } else {
        Err(Error::Invalid(format!("cannot resume a different run: {}", diff.join("; "))))
    }
}
