//! The learning curve of a FusionVAE run: every N steps the weights being
//! trained are copied into scoring and generation executors and evaluated
//! on fixed test tasks (the same tasks, noise and metrics as `percept eval
//! fusionvae`), and the numbers go to the metrics log, where `percept
//! curves` draws them against the samples seen.

use super::Config;
use super::commands::EVAL_BATCH;
use super::eval::{self, EvalOptions, Row};
use super::graph::{self, Mode};
use crate::data::fusion::{FusionSource, Task};
use crate::data::mnist::Split;
use crate::graph::{AnyExecutor, Executor, Plan};
use crate::train::trainer::{checkpoint_of, load_for_inference};
use crate::{Device, Error, Result};
use std::sync::Arc;

/// What the held-out evaluation during training does.
#[derive(Clone)]
pub struct HeldOut {
    /// Evaluate after every this many steps (a multiple of the 50-step checkpoint interval) and after the last.
    pub every_steps: usize,
    /// Test targets (spread evenly over the test split).
    pub images: usize,
    /// Samples per task for the NLL and MSE_min.
    pub samples: usize,
    /// The adapter of the evaluation graphs (None: the CPU reference, as the training's).
    pub device: Option<Arc<Device>>,
}

pub struct CurveEvaluator {
    cfg: Config,
    tasks: Vec<Task>,
    opts: EvalOptions,
    score: AnyExecutor,
    generate: AnyExecutor,
    pub every_steps: usize,
}

impl CurveEvaluator {
    pub fn new(cfg: &Config, held: &HeldOut) -> Result<CurveEvaluator> {
        let spe = super::job::STEPS_PER_EPOCH;
        if held.every_steps == 0 || !held.every_steps.is_multiple_of(spe) {
            return Err(Error::Invalid(format!(
                "--eval-every must be a positive multiple of {spe} steps (the checkpoint interval), got {}",
                held.every_steps
            )));
        }
        if held.images == 0 || held.samples == 0 {
            return Err(Error::Invalid("--eval-images and --eval-samples must be positive".into()));
        }
        let source = FusionSource::load(cfg.dataset, Split::Test)?;
        let tasks = eval::eval_tasks(&source, held.images);
        let batch = EVAL_BATCH.min(tasks.len());
        let executor = |mode| -> Result<AnyExecutor> {
            let plan = Plan::new(&graph::build(cfg, mode, batch)?.graph)?;
            AnyExecutor::new(held.device.as_ref(), &plan)
        };
        Ok(CurveEvaluator {
            cfg: cfg.clone(),
            opts: EvalOptions { images: tasks.len(), samples: held.samples, batch },
            tasks,
            score: executor(Mode::Score)?,
            generate: executor(Mode::Generate)?,
            every_steps: held.every_steps,
        })
    }

    /// Is step `step` (counted from 1) one to evaluate after?
    pub fn due(&self, step: usize) -> bool {
        step.is_multiple_of(self.every_steps) || step == self.cfg.steps
    }

    /// Evaluates the training executor's current weights.
    pub fn evaluate<E: Executor>(&mut self, train: &E) -> Result<Row> {
        let ck = checkpoint_of(train, &Default::default())?;
        load_for_inference(&mut self.score, &ck, false)?;
        load_for_inference(&mut self.generate, &ck, true)?;
        eval::evaluate(&self.cfg, &mut self.score, &mut self.generate, &self.tasks, self.opts, || {})
    }
}

/// A row as metrics-log entries: `eval_mse_min` (the average over K),
/// `eval_mse_min_k0`..`k3`, and the same for `eval_nll` (bits/dim),
/// `eval_recon_nats` and `eval_kl_nats` (the negative ELBO's terms) where the model has them.
pub fn row_metrics(row: &Row) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    let mut push = |name: &str, v: &[f64; 5]| {
        out.push((format!("eval_{name}"), v[4]));
        for (k, x) in v[..4].iter().enumerate() {
            out.push((format!("eval_{name}_k{k}"), *x));
        }
    };
    push("mse_min", &row.mse_min);
    if let Some(nll) = &row.nll_bpd {
        push("nll", nll);
    }
    if let Some(e) = &row.elbo {
        push("recon_nats", &e.recon);
        push("kl_nats", &e.kl);
    }
    out
}
