//! Training SyMFM6D: MV6D's procedure (sec. 4.6.3, `mv6d::job`: camera
//! lists, variable view counts with one plan per count in a `PlanFamily`,
//! RGB augmentation, Adam with clipping, x0.9 every 10 epochs) with
//! SyMFM6D's samples (`sample::SymBatcher`) and objective. The keypoints
//! are SIFT-FPS ones (`models/keypoints_sift.json`); `symmetric_loss` off
//! trains the same network with the identity alone in eq. 4.5 (the
//! plain keypoint loss: the "without symmetry loss" rows of Table 4.6).

use super::Config;
use super::graph::{self, Purpose};
use super::sample::{SymBatcher, slots_for};
use crate::graph::Executor;
use crate::models::mv6d::job::{SampleStream, load_split};
use crate::models::mv6d::sample::{KEYPOINTS_SIFT_FPS, check_object_ids, load_models_with};
use crate::train::trainer::{EpochReport, checkpoint_of};
use crate::train::{LrSchedule, TrainConfig, Trainer};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub struct TrainJob {
    pub cfg: Config,
    pub data: PathBuf,
    pub views: Vec<usize>,
    pub epochs: usize,
    pub lr: f32,
    pub max_scenes: Option<usize>,
    pub symmetric_loss: bool,
    pub out: PathBuf,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    pub progress: bool,
}

pub struct TrainOutcome {
    pub reports: Vec<EpochReport>,
    pub losses: Vec<f32>,
    pub seconds: f64,
}

/// The models with SyMFM6D's keypoints.
pub fn models(data: &Path, cfg: &Config) -> Result<BTreeMap<u32, crate::models::mv6d::sample::ObjectModel>> {
    load_models_with(data, &cfg.objects, KEYPOINTS_SIFT_FPS)
}

impl TrainJob {
    /// The training split with SyMFM6D's inputs, and the symmetry slots its graphs need.
    pub fn stream(&self, progress: impl FnMut(usize, usize)) -> Result<(SampleStream, usize)> {
        let scenes = load_split(&self.data, "train", self.max_scenes, progress)?;
        check_object_ids(&self.data, &scenes)?;
        let models = models(&self.data, &self.cfg)?;
        let slots = slots_for(&models, self.symmetric_loss);
        let mut stream = SampleStream::new(&self.cfg.sampling(), scenes, models, &self.views, true)?;
        stream.batcher = Box::new(SymBatcher { cfg: self.cfg.clone(), slots, symmetric_loss: self.symmetric_loss });
        Ok((stream, slots))
    }

    pub fn metadata(&self, slots: usize) -> BTreeMap<String, String> {
        let mut meta: BTreeMap<String, String> = self.cfg.metadata().into_iter().collect();
        meta.insert("views".into(), self.views.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(","));
        meta.insert("epochs".into(), self.epochs.to_string());
        meta.insert("data".into(), self.data.display().to_string());
        meta.insert("symmetric_loss".into(), self.symmetric_loss.to_string());
        meta.insert("symmetry_slots".into(), slots.to_string());
        meta.insert("keypoints".into(), KEYPOINTS_SIFT_FPS.into());
        meta
    }

    pub fn run<T: Executor>(
        &self,
        exe: &mut T,
        stream: &SampleStream,
        slots: usize,
        mut say: impl FnMut(&str),
    ) -> Result<TrainOutcome> {
        if self.epochs == 0 {
            return Err(Error::Invalid("--epochs must be positive".into()));
        }
        let t0 = std::time::Instant::now();
        let meta = self.metadata(slots);
        let tcfg = TrainConfig {
            epochs: self.epochs,
            schedule: LrSchedule::ExpDecay { lr: self.lr, factor: 0.9, every_epochs: 10 },
            metrics: self.metrics.clone(),
            checkpoint: Some(self.out.clone()),
            progress: self.progress,
            metadata: meta.clone(),
        };
        let mut trainer = Trainer::new(exe, tcfg);
        let same = ["model", "config", "objects", "width", "height", "seed", "views", "symmetric_loss"];
        if let Some(step) = trainer.resume_or_init(self.resume.as_deref(), &same, || {
            Ok(graph::build(&self.cfg, 1, self.views[0], slots, Purpose::Train)?.init)
        })? {
            say(&format!(
                "resumed from {} after step {step}",
                self.resume.as_ref().map(|p| p.display().to_string()).unwrap_or_default()
            ));
        }
        let epochs = self.epochs;
        let reports = trainer.run(
            stream,
            |_, _| Ok(Vec::new()),
            |r| say(&format!("epoch {:>3}/{epochs}  loss {:.4}  {:.1} s", r.epoch + 1, r.mean_loss, r.seconds)),
        )?;
        let mut final_meta = meta;
        final_meta.insert("epoch".into(), trainer.state.epoch.to_string());
        final_meta.insert("step".into(), trainer.state.step.to_string());
        final_meta.insert("train_seconds".into(), format!("{:.0}", t0.elapsed().as_secs_f64()));
        checkpoint_of(trainer.exe, &final_meta)?.save(&self.out)?;
        Ok(TrainOutcome { reports, losses: trainer.losses.clone(), seconds: t0.elapsed().as_secs_f64() })
    }
}
