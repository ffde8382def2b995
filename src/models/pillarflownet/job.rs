//! Training PillarFlowNet (sec. 3.4): batch 1, one frame pair per step, pairs
//! shuffled per epoch, augmented (sec. 3.5.2) unless switched off, Adam at
//! 1e-3 decayed by 0.85 every 10 epochs, gradients clipped to norm 10.

use super::Config;
use super::augment::{self, Cutout};
use super::curve::{CurveEvaluator, HeldOut};
use super::frames::{PairSet, training_inputs};
use super::graph::{self, Purpose};
use crate::Result;
use crate::graph::Executor;
use crate::rng::RngStream;
use crate::tensor::Tensor;
use crate::train::trainer::{DataSource, EpochReport, checkpoint_of};
use crate::train::{Checkpoint, LrSchedule, TrainConfig, Trainer};
use std::path::PathBuf;

/// Every this many training pairs one is scanned for moving objects to paste.
const DATABASE_STRIDE: usize = 4;
const DATABASE_MAX: usize = 400;
/// The checkpoint metadata key of `--ego-augment` (absent: 0, off).
pub const EGO_AUGMENT_KEY: &str = "ego_augment";

/// Frame pairs in a per-epoch order, augmented, as graph inputs.
pub struct PairStream {
    pub set: PairSet,
    pub cfg: Config,
    pub db: Vec<Cutout>,
    pub augment: bool,
    /// The ego-motion shift's range in metres (`augment::shift_ego`; 0: off).
    pub ego_shift: f32,
    /// Use only the first this many pairs of each epoch's order (quick runs, tests).
    pub limit: Option<usize>,
}

impl PairStream {
    /// Pair indices of an epoch: sorted by Philox keys of (seed, epoch).
    pub fn order(&self, epoch: usize) -> Vec<usize> {
        let rng = RngStream::new(self.cfg.seed ^ 0x0de2, epoch as u32);
        let mut keys: Vec<(u32, usize)> = (0..self.set.pairs.len()).map(|i| (rng.word(i as u64), i)).collect();
        keys.sort_unstable();
        keys.into_iter().map(|(_, i)| i).collect()
    }
}

impl DataSource for PairStream {
    fn batches(&self) -> usize {
        self.limit.unwrap_or(usize::MAX).min(self.set.pairs.len())
    }
    fn batch_size(&self) -> usize {
        1
    }
    fn batch(&self, epoch: usize, index: usize) -> Result<Vec<(String, Tensor)>> {
        let i = self.order(epoch)[index];
        let mut pair = self.set.load(i)?;
        if self.augment {
            augment::augment(&mut pair, &self.db, self.cfg.seed, epoch, i, self.ego_shift);
        }
        pair.crop();
        pair.limit(self.cfg.max_points);
        training_inputs(&self.cfg, &pair)
    }
}

pub struct TrainJob {
    pub cfg: Config,
    pub data: PathBuf,
    pub epochs: usize,
    pub lr: f32,
    pub augment: bool,
    /// See `PairStream::ego_shift`; only with `augment`.
    pub ego_shift: f32,
    pub limit: Option<usize>,
    pub out: PathBuf,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    pub progress: bool,
    /// Held-out evaluation every N epochs (the learning curve), into the metrics log.
    pub held_out: Option<HeldOut>,
}

pub struct TrainOutcome {
    pub reports: Vec<EpochReport>,
    pub losses: Vec<f32>,
    pub seconds: f64,
    pub pairs: usize,
}

impl TrainJob {
    pub fn stream(&self) -> Result<PairStream> {
        let set = PairSet::open(&self.data)?;
        let db = if self.augment { augment::database(&set, DATABASE_STRIDE, DATABASE_MAX)? } else { Vec::new() };
        let ego_shift = if self.augment { self.ego_shift } else { 0.0 };
        Ok(PairStream { set, cfg: self.cfg.clone(), db, augment: self.augment, ego_shift, limit: self.limit })
    }

    /// Trains on `exe` (a plan of `graph::build(cfg, Purpose::Train)`),
    /// checkpointing to `out` after every epoch (optimizer state included, so
    /// that `--resume` continues bit-identically).
    pub fn run<T: Executor>(&self, exe: &mut T, mut say: impl FnMut(&str)) -> Result<TrainOutcome> {
        let t0 = std::time::Instant::now();
        let stream = self.stream()?;
        say(&format!(
            "{} training pairs from {} sequences in {}; {} moving objects to paste",
            stream.batches(),
            stream.set.sequences.len(),
            self.data.display(),
            stream.db.len()
        ));
        let mut meta: std::collections::BTreeMap<String, String> = self.cfg.metadata().into_iter().collect();
        meta.insert("epochs".into(), self.epochs.to_string());
        meta.insert("augment".into(), self.augment.to_string());
        // The shift in effect (the stream applies none without augmentation), so that
        // the metadata never claims a shift the run did not train with.
        if stream.ego_shift > 0.0 {
            meta.insert(EGO_AUGMENT_KEY.into(), stream.ego_shift.to_string());
        }
        meta.insert("data".into(), self.data.display().to_string());
        let tcfg = TrainConfig {
            epochs: self.epochs,
            schedule: LrSchedule::ExpDecay { lr: self.lr, factor: 0.85, every_epochs: 10 },
            metrics: self.metrics.clone(),
            checkpoint: Some(self.out.clone()),
            progress: self.progress,
            metadata: meta.clone(),
        };
        if let Some(path) = &self.resume {
            let meta = Checkpoint::load(path)?.metadata;
            // The branch changes the parameter set: say so rather than list the missing tensors.
            let theirs = Config::from_metadata(&meta, path)?;
            if theirs.global_context != self.cfg.global_context {
                return Err(crate::Error::file(
                    path,
                    format!(
                        "cannot resume a different run: it was trained {} the global-context branch",
                        if theirs.global_context { "with" } else { "without" }
                    ),
                ));
            }
            let theirs = meta.get(EGO_AUGMENT_KEY).map(String::as_str).unwrap_or("0");
            if theirs.parse::<f32>().ok() != Some(stream.ego_shift) {
                return Err(crate::Error::file(
                    path,
                    format!(
                        "cannot resume a different run: it was trained with --ego-augment {theirs}, not {}",
                        stream.ego_shift
                    ),
                ));
            }
        }
        let mut curve = self.held_out.as_ref().map(|h| CurveEvaluator::new(&self.cfg, h, self.epochs)).transpose()?;
        let mut trainer = Trainer::new(exe, tcfg);
        if let Some(step) =
            trainer.resume_or_init(self.resume.as_deref(), &["model", "config", "mode", "seed"], || {
                Ok(graph::build(&self.cfg, Purpose::Train)?.init)
            })?
        {
            say(&format!(
                "resumed from {} after step {step}",
                self.resume.as_ref().map(|p| p.display().to_string()).unwrap_or_default()
            ));
        }
        let epochs = self.epochs;
        let reports = trainer.run(
            &stream,
            |epoch, exe| match curve.as_mut().filter(|c| c.due(epoch)) {
                Some(c) => c.evaluate(exe),
                None => Ok(Vec::new()),
            },
            |r| {
                let held: String = r
                    .metrics
                    .iter()
                    .filter(|(k, _)| {
                        ["eval_aee_static", "eval_aee_dynamic", "eval_icp_aee_static"].contains(&k.as_str())
                    })
                    .map(|(k, v)| format!("  {} {:.1} cm", &k[5..], v * 100.0))
                    .collect();
                say(&format!("epoch {:>3}/{epochs}  loss {:.4}  {:.1} s{held}", r.epoch + 1, r.mean_loss, r.seconds))
            },
        )?;
        let mut final_meta = meta;
        final_meta.insert("epoch".into(), trainer.state.epoch.to_string());
        final_meta.insert("step".into(), trainer.state.step.to_string());
        final_meta.insert("train_seconds".into(), format!("{:.0}", t0.elapsed().as_secs_f64()));
        checkpoint_of(trainer.exe, &final_meta)?.save(&self.out)?;
        Ok(TrainOutcome {
            reports,
            losses: trainer.losses.clone(),
            seconds: t0.elapsed().as_secs_f64(),
            pairs: stream.batches(),
        })
    }
}
