//! `digits-mlp`: the training core's proof on real data. A two-layer
//! perceptron (64 -> hidden -> 10, ReLU) classifies the UCI 8x8 handwritten
//! digits (src/data/digits.rs), trained with Adam on softmax cross-entropy.
//! A training step is one graph (forward, backward, Adam updates), one submit.

use crate::data::digits::{self, CLASSES, Digits, PIXELS};
use crate::graph::{Executor, Graph, ValueId};
use crate::nn::Linear;
use crate::tensor::{DType, Tensor};
use crate::train::trainer::{DataSource, checkpoint_of};
use crate::train::{Checkpoint, LrSchedule, Optimizer};
use crate::{Error, Result};
use std::collections::BTreeMap;

pub mod commands;

pub const NAME: &str = "digits-mlp";

#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub hidden: usize,
    pub batch: usize,
    pub epochs: usize,
    pub lr: f32,
    pub seed: u64,
}

impl Default for Config {
    fn default() -> Config {
        Config { hidden: 128, batch: 32, epochs: 30, lr: 2e-3, seed: 0 }
    }
}

impl Config {
    /// What a checkpoint records about the run.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        [
            ("model", NAME.to_string()),
            ("hidden", self.hidden.to_string()),
            ("batch", self.batch.to_string()),
            ("epochs", self.epochs.to_string()),
            ("lr", self.lr.to_string()),
            ("seed", self.seed.to_string()),
            ("percept", env!("CARGO_PKG_VERSION").to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// The model part of a checkpoint's metadata (hidden size).
    pub fn from_metadata(meta: &BTreeMap<String, String>) -> Result<Config> {
        if meta.get("model").map(String::as_str) != Some(NAME) {
            return Err(Error::Invalid(format!(
                "the checkpoint is not a {NAME} checkpoint (its model is {})",
                meta.get("model").map_or("not recorded".to_string(), |m| format!("'{m}'"))
            )));
        }
        let hidden = meta
            .get("hidden")
            .and_then(|h| h.parse().ok())
            .ok_or_else(|| Error::Invalid("checkpoint metadata has no hidden size".into()))?;
        Ok(Config { hidden, ..Config::default() })
    }
}

struct Layers {
    fc1: Linear,
    fc2: Linear,
}

fn forward(g: &mut Graph, x: ValueId, hidden: usize) -> Result<(Layers, ValueId)> {
    let fc1 = Linear::new(g, "fc1", PIXELS, hidden, true)?;
    let fc2 = Linear::new(g, "fc2", hidden, CLASSES, true)?;
    let h = fc1.forward(g, x)?;
    let h = g.relu(h)?;
    let logits = fc2.forward(g, h)?;
    Ok((Layers { fc1, fc2 }, logits))
}

/// The training step: inputs `x` [batch, 64], `y` u32 [batch] and the
/// learning rate; outputs `loss` and `grad_norm`; Adam updates in place.
pub fn train_graph(cfg: &Config) -> Result<Graph> {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [cfg.batch, PIXELS])?;
    let y = g.input("y", DType::U32, [cfg.batch])?;
    let (layers, logits) = forward(&mut g, x, cfg.hidden)?;
    let loss = g.softmax_cross_entropy(logits, y)?;
    g.output("loss", loss)?;
    let params: Vec<ValueId> = layers.fc1.parameters().into_iter().chain(layers.fc2.parameters()).collect();
    Optimizer::adam().minimize(&mut g, loss, &params)?;
    Ok(g)
}

/// Inference on `n` images: input `x` [n, 64]; outputs `logits` and `class` (u32 [n]).
pub fn eval_graph(hidden: usize, n: usize) -> Result<Graph> {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [n, PIXELS])?;
    let (_, logits) = forward(&mut g, x, hidden)?;
    let class = g.argmax(logits, -1, false)?;
    g.output("logits", logits)?;
    g.output("class", class)?;
    Ok(g)
}

/// PyTorch-style initial weights from the seed.
pub fn init_params(cfg: &Config) -> Result<Vec<(String, Tensor)>> {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [1, PIXELS])?;
    let (layers, _) = forward(&mut g, x, cfg.hidden)?;
    let mut v = layers.fc1.init(cfg.seed, 0)?;
    v.extend(layers.fc2.init(cfg.seed, 1)?);
    Ok(v)
}

/// Shuffled training batches: epoch e uses Philox permutation (seed, e);
/// the last partial batch is dropped (the graph's batch size is static).
pub struct Batches {
    pub data: Digits,
    pub train: Vec<usize>,
    pub batch: usize,
    pub seed: u64,
}

impl DataSource for Batches {
    fn batches(&self) -> usize {
        self.train.len() / self.batch
    }
    fn batch_size(&self) -> usize {
        self.batch
    }
    fn batch(&self, epoch: usize, index: usize) -> Result<Vec<(String, Tensor)>> {
        let order = digits::permutation(self.train.len(), self.seed, 1 + epoch as u32);
        let idx: Vec<usize> =
            order[index * self.batch..(index + 1) * self.batch].iter().map(|&k| self.train[k]).collect();
        let (x, y) = self.data.rows(&idx)?;
        Ok(vec![("x".into(), x), ("y".into(), y)])
    }
}

/// Fraction of `images` an evaluation executor classifies correctly (and the confusion matrix).
pub fn accuracy<E: Executor>(eval: &mut E, data: &Digits, images: &[usize]) -> Result<(f64, Vec<[u32; CLASSES]>)> {
    let (x, y) = data.rows(images)?;
    let out = eval.run(&[("x", &x)])?;
    let pred = out.get("class")?.as_u32()?;
    let truth = y.as_u32()?;
    let mut confusion = vec![[0u32; CLASSES]; CLASSES];
    let mut right = 0;
    for (&p, &t) in pred.iter().zip(truth) {
        confusion[t as usize][p as usize] += 1;
        right += (p == t) as usize;
    }
    Ok((right as f64 / images.len().max(1) as f64, confusion))
}

/// Copies the parameters of a training executor into an evaluation executor.
pub fn copy_parameters<A: Executor, B: Executor>(from: &A, to: &mut B) -> Result<()> {
    for (name, _, kind) in to.persistent_values() {
        if kind == crate::graph::ValueKind::Parameter {
            to.set_parameter(&name, &from.read_value(&name)?)?;
        }
    }
    Ok(())
}

/// The parameters of a finished run, with its metadata (what `percept eval` reads).
pub fn final_checkpoint<E: Executor>(exe: &E, meta: &BTreeMap<String, String>) -> Result<Checkpoint> {
    checkpoint_of(exe, meta)
}

/// The schedule digits-mlp trains with: constant.
pub fn schedule(cfg: &Config) -> LrSchedule {
    LrSchedule::Constant(cfg.lr)
}

/// What `percept train digits-mlp` does: train (or resume), evaluate on the
/// test split after every epoch, checkpoint to `out` after every epoch.
pub struct TrainJob {
    pub cfg: Config,
    pub out: std::path::PathBuf,
    pub metrics: Option<std::path::PathBuf>,
    pub resume: Option<std::path::PathBuf>,
    pub progress: bool,
}

/// The outcome of a training job.
pub struct TrainOutcome {
    pub reports: Vec<crate::train::trainer::EpochReport>,
    pub losses: Vec<f32>,
    pub test_accuracy: f64,
}

impl TrainJob {
    /// Runs the job on the given executors (training plan and evaluation plan),
    /// printing one line per epoch through `say`.
    pub fn run<T: Executor, V: Executor>(
        &self,
        exe: &mut T,
        eval: &mut V,
        mut say: impl FnMut(&str),
    ) -> Result<TrainOutcome> {
        let data = digits::load()?;
        let (train, test) = digits::split();
        let batches = Batches { data: data.clone(), train, batch: self.cfg.batch, seed: self.cfg.seed };
        let tcfg = crate::train::TrainConfig {
            epochs: self.cfg.epochs,
            schedule: schedule(&self.cfg),
            metrics: self.metrics.clone(),
            checkpoint: Some(self.out.clone()),
            progress: self.progress,
            metadata: self.cfg.metadata(),
        };
        let mut trainer = crate::train::Trainer::new(exe, tcfg);
        match &self.resume {
            Some(path) => {
                let ck = Checkpoint::load(path)?;
                check_same_run(&self.cfg, &ck.metadata)?;
                trainer.resume(&ck)?;
                say(&format!(
                    "resumed from {} after epoch {} (step {})",
                    path.display(),
                    trainer.state.epoch,
                    trainer.state.step
                ));
            }
            None => {
                for (name, t) in init_params(&self.cfg)? {
                    trainer.exe.set_parameter(&name, &t)?;
                }
            }
        }
        let epochs = self.cfg.epochs;
        if trainer.state.epoch >= epochs {
            // Nothing left to train: report the checkpoint's real accuracy,
            // and give --out a copy when it names another file.
            copy_parameters(trainer.exe, eval)?;
            let (acc, _) = accuracy(eval, &data, &test)?;
            say(&format!("the run is already complete: epoch {} of {epochs}; nothing to train", trainer.state.epoch));
            if let Some(path) = &self.resume
                && path != &self.out
            {
                let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
                crate::fsutil::write_atomic(&self.out, &bytes)?;
            }
            return Ok(TrainOutcome { reports: Vec::new(), losses: Vec::new(), test_accuracy: acc });
        }
        let mut last = 0.0;
        let reports = trainer.run(
            &batches,
            |_, exe| {
                copy_parameters(exe, eval)?;
                let (acc, _) = accuracy(eval, &data, &test)?;
                last = acc;
                Ok(vec![("test_accuracy".to_string(), acc)])
            },
            |r| {
                say(&format!(
                    "epoch {:>3}/{epochs}  loss {:.4}  test accuracy {:.2}%  {:.2} s",
                    r.epoch + 1,
                    r.mean_loss,
                    r.metrics[0].1 * 100.0,
                    r.seconds
                ))
            },
        )?;
        Ok(TrainOutcome { reports, losses: trainer.losses.clone(), test_accuracy: last })
    }
}

/// A resumed run must continue the same run: model size, batch and seed.
fn check_same_run(cfg: &Config, meta: &BTreeMap<String, String>) -> Result<()> {
    let want = cfg.metadata();
    let mut diff = Vec::new();
    for key in ["model", "hidden", "batch", "seed", "lr"] {
        if meta.get(key) != want.get(key) {
            diff.push(format!("{key}: checkpoint {:?}, now {:?}", meta.get(key), want.get(key)));
        }
    }
    if diff.is_empty() {
        Ok(())
    } else {
        Err(Error::Invalid(format!("cannot resume a different run: {}", diff.join("; "))))
    }
}
