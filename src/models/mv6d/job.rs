//! Training MV6D (sec. 4.6.3): one scene per step, seen by one of its
//! camera lists (`sample::view_lists`: for three views of three, every
//! camera leads once; an epoch shows every scene once, its list turning
//! from epoch to epoch, so three epochs show all of them), shuffled per epoch, new point draws and RGB
//! augmentation every epoch, Adam with gradients clipped to norm 10, the
//! learning rate decayed by 0.9 every 10 epochs. The scenes are read into
//! memory once (a tiny fixcam set of 300 scenes is about 70 MB).

use super::Config;
use super::graph::{self, Purpose};
use super::sample::{LoadedScene, ObjectModel, build_sample, inputs, load_models, load_scene, view_lists};
use crate::data::bop::scene_dirs;
use crate::graph::Executor;
use crate::rng::RngStream;
use crate::tensor::Tensor;
use crate::train::trainer::{DataSource, EpochReport, checkpoint_of};
use crate::train::{LrSchedule, TrainConfig, Trainer};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Reads the scenes of `dataset/split` (progress after each).
pub fn load_split(dataset: &Path, split: &str, limit: Option<usize>, mut progress: impl FnMut(usize, usize)) -> Result<Vec<LoadedScene>> {
    let dirs = scene_dirs(&dataset.join(split))?;
    let n = limit.unwrap_or(usize::MAX).min(dirs.len());
    let mut out = Vec::with_capacity(n);
    for (i, d) in dirs.iter().take(n).enumerate() {
        out.push(load_scene(d)?);
        progress(i + 1, n);
    }
    Ok(out)
}

/// The object ids a dataset's generator used (dataset_info.json), else every id of models_info.json.
pub fn dataset_objects(dataset: &Path) -> Result<Vec<u32>> {
    let info = dataset.join("dataset_info.json");
    if info.exists() {
        let text = std::fs::read_to_string(&info).map_err(|e| Error::io(&info, e))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::file(&info, format!("is not valid JSON: {e}")))?;
        let ids = v.get("objects").and_then(|o| o.as_array()).ok_or_else(|| Error::file(&info, "field 'objects' is missing"))?;
        return ids.iter().map(|x| x.as_u64().map(|x| x as u32).ok_or_else(|| Error::file(&info, "field 'objects' must list object ids"))).collect();
    }
    Ok(crate::data::bop::read_models_info(&dataset.join("models/models_info.json"))?.keys().copied().collect())
}

pub struct SampleStream {
    pub cfg: Config,
    pub scenes: Vec<LoadedScene>,
    pub models: BTreeMap<u32, ObjectModel>,
    /// Per scene, its camera lists.
    pub items: Vec<Vec<Vec<usize>>>,
    pub augment: bool,
}

impl SampleStream {
    pub fn new(cfg: &Config, scenes: Vec<LoadedScene>, models: BTreeMap<u32, ObjectModel>, views: usize, augment: bool) -> Result<SampleStream> {
        let mut items = Vec::new();
        for s in &scenes {
            if s.views.len() < views {
                return Err(Error::Invalid(format!("scene {} has {} views, fewer than --views {views}", s.id, s.views.len())));
            }
            items.push(view_lists(s.views.len(), views));
        }
        Ok(SampleStream { cfg: cfg.clone(), scenes, models, items, augment })
    }

    fn order(&self, epoch: usize) -> Vec<usize> {
        let rng = RngStream::new(self.cfg.seed ^ 0x6d36, epoch as u32);
        let mut keys: Vec<(u32, usize)> = (0..self.items.len()).map(|i| (rng.word(i as u64), i)).collect();
        keys.sort_unstable();
        keys.into_iter().map(|(_, i)| i).collect()
    }
}

impl DataSource for SampleStream {
    fn batches(&self) -> usize {
        self.items.len()
    }
    fn batch_size(&self) -> usize {
        1
    }
    fn batch(&self, epoch: usize, index: usize) -> Result<Vec<(String, Tensor)>> {
        let si = self.order(epoch)[index];
        let lists = &self.items[si];
        let views = &lists[(epoch + si) % lists.len()];
        let draw = self.cfg.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ ((epoch as u64) << 32) ^ index as u64;
        let s = build_sample(&self.cfg, &self.scenes[si], views, &self.models, draw, self.augment)?;
        inputs(&self.cfg, &s, true)
    }
}

pub struct TrainJob {
    pub cfg: Config,
    pub data: PathBuf,
    pub views: usize,
    pub epochs: usize,
    pub lr: f32,
    pub max_scenes: Option<usize>,
    pub out: PathBuf,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    pub progress: bool,
}

pub struct TrainOutcome {
    pub reports: Vec<EpochReport>,
    pub losses: Vec<f32>,
    pub seconds: f64,
    pub samples: usize,
}

impl TrainJob {
    pub fn stream(&self, mut progress: impl FnMut(usize, usize)) -> Result<SampleStream> {
        let scenes = load_split(&self.data, "train", self.max_scenes, &mut progress)?;
        super::sample::check_object_ids(&self.data, &scenes)?;
        let models = load_models(&self.data, &self.cfg.objects)?;
        SampleStream::new(&self.cfg, scenes, models, self.views, true)
    }

    pub fn run<T: Executor>(&self, exe: &mut T, stream: &SampleStream, mut say: impl FnMut(&str)) -> Result<TrainOutcome> {
        let t0 = std::time::Instant::now();
        let mut meta: BTreeMap<String, String> = self.cfg.metadata().into_iter().collect();
        meta.insert("views".into(), self.views.to_string());
        meta.insert("epochs".into(), self.epochs.to_string());
        meta.insert("data".into(), self.data.display().to_string());
        let tcfg = TrainConfig {
            epochs: self.epochs,
            schedule: LrSchedule::ExpDecay { lr: self.lr, factor: 0.9, every_epochs: 10 },
            metrics: self.metrics.clone(),
            checkpoint: Some(self.out.clone()),
            progress: self.progress,
            metadata: meta.clone(),
        };
        let mut trainer = Trainer::new(exe, tcfg);
        if let Some(step) =
            trainer.resume_or_init(self.resume.as_deref(), &["model", "config", "objects", "width", "height", "seed", "views"], || Ok(graph::build(&self.cfg, self.views, Purpose::Train)?.init))?
        {
            say(&format!("resumed from {} after step {step}", self.resume.as_ref().map(|p| p.display().to_string()).unwrap_or_default()));
        }
        let epochs = self.epochs;
        let reports = trainer.run(stream, |_, _| Ok(Vec::new()), |r| say(&format!("epoch {:>3}/{epochs}  loss {:.4}  {:.1} s", r.epoch + 1, r.mean_loss, r.seconds)))?;
        let mut final_meta = meta;
        final_meta.insert("epoch".into(), trainer.state.epoch.to_string());
        final_meta.insert("step".into(), trainer.state.step.to_string());
        final_meta.insert("train_seconds".into(), format!("{:.0}", t0.elapsed().as_secs_f64()));
        checkpoint_of(trainer.exe, &final_meta)?.save(&self.out)?;
        Ok(TrainOutcome { reports, losses: trainer.losses.clone(), seconds: t0.elapsed().as_secs_f64(), samples: stream.batches() })
    }
}
