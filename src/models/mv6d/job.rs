//! Training MV6D (sec. 4.6.3): one scene per step, seen by one of its
//! camera lists (`sample::view_lists`: for three views of three, every
//! camera leads once; an epoch shows every scene once, its list turning
//! from epoch to epoch, so three epochs show all of them), shuffled per epoch, new point draws and RGB
//! augmentation every epoch, Adam with gradients clipped to norm 10, the
//! learning rate decayed by 0.9 every 10 epochs. The scenes are read into
//! memory once (a tiny fixcam set of 300 scenes is about 70 MB).
//!
//! Variable view counts (`--views 1,2,3,4`, sec. 4.6.3's batch sampler):
//! every step has one view count, the counts take turns, and each count
//! gets the same number of steps per epoch. A step of fewer views holds
//! more scenes, `scenes_per_step`: round(most views / its views), so that
//! every batch has about the same number of points (1, 2, 3, 4 views: 4, 2,
//! 1, 1 scenes). The epoch's shuffled scenes are dealt out in that order, so
//! every scene is seen once per epoch (the few left over by the rounding
//! wait for the next shuffle) and meets every count over the epochs. A
//! static plan holds one shape, so there is one training plan per count,
//! gathered in a `PlanFamily` that moves the weights, BN statistics and Adam
//! moments to whichever plan runs.

use super::Config;
use super::graph::{self, Purpose};
use super::sample::{LoadedScene, ObjectModel, batch_inputs, build_sample, load_models, load_scene, view_lists};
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
pub fn load_split(
    dataset: &Path,
    split: &str,
    limit: Option<usize>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<LoadedScene>> {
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
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| Error::file(&info, format!("is not valid JSON: {e}")))?;
        let ids = v
            .get("objects")
            .and_then(|o| o.as_array())
            .ok_or_else(|| Error::file(&info, "field 'objects' is missing"))?;
        return ids
            .iter()
            .map(|x| {
                x.as_u64().map(|x| x as u32).ok_or_else(|| Error::file(&info, "field 'objects' must list object ids"))
            })
            .collect();
    }
    Ok(crate::data::bop::read_models_info(&dataset.join("models/models_info.json"))?.keys().copied().collect())
}

/// How a step's scenes become the graph's inputs: MV6D's `build_sample` +
/// `batch_inputs`; SyMFM6D adds its XYZ maps and symmetric targets.
pub trait Batcher: Send + Sync {
    /// The inputs of one step: (scene, its views, its point draw) per scene.
    fn batch(
        &self,
        picks: &[(&LoadedScene, &[usize], u64)],
        models: &BTreeMap<u32, ObjectModel>,
        augment: bool,
    ) -> Result<Vec<(String, Tensor)>>;
}

/// MV6D's inputs.
pub struct Mv6dBatcher(pub Config);

impl Batcher for Mv6dBatcher {
    fn batch(
        &self,
        picks: &[(&LoadedScene, &[usize], u64)],
        models: &BTreeMap<u32, ObjectModel>,
        augment: bool,
    ) -> Result<Vec<(String, Tensor)>> {
        let mut samples = Vec::with_capacity(picks.len());
        for &(scene, views, draw) in picks {
            samples.push(build_sample(&self.0, scene, views, models, draw, augment)?);
        }
        batch_inputs(&self.0, &samples.iter().collect::<Vec<_>>(), true)
    }
}

pub struct SampleStream {
    pub cfg: Config,
    pub batcher: Box<dyn Batcher>,
    pub scenes: Vec<LoadedScene>,
    pub models: BTreeMap<u32, ObjectModel>,
    /// The view counts that take turns, ascending, and the scenes a step of each holds.
    pub counts: Vec<usize>,
    pub scenes_per_step: Vec<usize>,
    /// Per scene and view count (as `counts`), its camera lists.
    pub items: Vec<Vec<Vec<Vec<usize>>>>,
    pub augment: bool,
}

/// Scenes per step for each view count: about the same number of points in every step.
pub fn scenes_per_step(counts: &[usize]) -> Vec<usize> {
    let most = counts.iter().copied().max().unwrap_or(1);
    counts.iter().map(|&c| ((most as f64 / c as f64).round() as usize).max(1)).collect()
}

/// `--views`' counts checked: positive, distinct, sorted.
pub fn view_counts(counts: &[usize]) -> Result<Vec<usize>> {
    let mut c = counts.to_vec();
    c.sort_unstable();
    c.dedup();
    if c.is_empty() || c[0] == 0 || c.len() != counts.len() {
        return Err(Error::Invalid(format!(
            "--views must list distinct positive view counts, e.g. 3 or 1,2,3; got {counts:?}"
        )));
    }
    Ok(c)
}

impl SampleStream {
    pub fn new(
        cfg: &Config,
        scenes: Vec<LoadedScene>,
        models: BTreeMap<u32, ObjectModel>,
        counts: &[usize],
        augment: bool,
    ) -> Result<SampleStream> {
        let counts = view_counts(counts)?;
        let most = *counts.last().expect("view_counts is never empty");
        let mut items = Vec::new();
        for s in &scenes {
            if s.views.len() < most {
                return Err(Error::Invalid(format!(
                    "scene {} has {} views, fewer than --views {most}",
                    s.id,
                    s.views.len()
                )));
            }
            items.push(counts.iter().map(|&c| view_lists(s.views.len(), c)).collect());
        }
        let scenes_per_step = scenes_per_step(&counts);
        if scenes.len() < scenes_per_step.iter().sum() {
            return Err(Error::Invalid(format!(
                "--views {counts:?} deals {} scenes per round of steps, but the split has {}",
                scenes_per_step.iter().sum::<usize>(),
                scenes.len()
            )));
        }
        let batcher = Box::new(Mv6dBatcher(cfg.clone()));
        Ok(SampleStream { cfg: cfg.clone(), batcher, scenes, models, counts, scenes_per_step, items, augment })
    }

    /// Steps per view count in an epoch.
    fn rounds(&self) -> usize {
        self.scenes.len() / self.scenes_per_step.iter().sum::<usize>()
    }

    /// Step `index` of `epoch`: its view count (index into `counts`) and
    /// (position in the epoch's order, scene, views) of each of its scenes.
    pub fn pick(&self, epoch: usize, index: usize) -> (usize, Vec<(usize, usize, &[usize])>) {
        let k = self.counts.len();
        // One count: the list turns with the epoch (as the shipped fixcam run had it).
        let count_of = |i: usize| if k == 1 { 0 } else { (i + epoch) % k };
        let round = index / k;
        let first = round * self.scenes_per_step.iter().sum::<usize>()
            + (round * k..index).map(|i| self.scenes_per_step[count_of(i)]).sum::<usize>();
        let count = count_of(index);
        let order = self.order(epoch);
        let picks = (first..first + self.scenes_per_step[count])
            .map(|pos| {
                let si = order[pos];
                let lists = &self.items[si][count];
                (pos, si, lists[(epoch / k + si) % lists.len()].as_slice())
            })
            .collect();
        (count, picks)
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
        self.rounds() * self.counts.len()
    }
    fn batch_size(&self) -> usize {
        (self.scenes_per_step.iter().sum::<usize>() as f64 / self.counts.len() as f64).round().max(1.0) as usize
    }
    fn batch(&self, epoch: usize, index: usize) -> Result<Vec<(String, Tensor)>> {
        let (_, picks) = self.pick(epoch, index);
        let picks: Vec<(&LoadedScene, &[usize], u64)> = picks
            .into_iter()
            .map(|(pos, si, views)| {
                // Each scene's draws follow from its place in the epoch (for one scene per step: the step).
                let draw = self.cfg.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ ((epoch as u64) << 32) ^ pos as u64;
                (&self.scenes[si], views, draw)
            })
            .collect();
        self.batcher.batch(&picks, &self.models, self.augment)
    }
}

pub struct TrainJob {
    pub cfg: Config,
    pub data: PathBuf,
    /// View counts; several take turns (one plan each).
    pub views: Vec<usize>,
    pub epochs: usize,
    pub lr: f32,
    pub max_scenes: Option<usize>,
    pub out: PathBuf,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    /// Starts from this checkpoint's weights and BN statistics with a fresh
    /// optimizer and step count (fine-tuning, e.g. a fixcam model on movingcam).
    pub init: Option<PathBuf>,
    pub progress: bool,
}

/// The fresh initial values `fresh` (every parameter and BN statistic of the
/// model) replaced by those of the checkpoint at `path`, which must be of the
/// same model, size, objects and image size; optimizer state is left behind.
pub fn init_from(path: &Path, cfg: &Config, fresh: Vec<(String, Tensor)>) -> Result<Vec<(String, Tensor)>> {
    let ck = crate::train::Checkpoint::load(path)?;
    let theirs = Config::from_metadata(&ck.metadata, path)?;
    if theirs.size != cfg.size
        || theirs.objects != cfg.objects
        || (theirs.width, theirs.height) != (cfg.width, cfg.height)
    {
        return Err(Error::file(
            path,
            format!(
                "--init needs a checkpoint of the same network: it is {} for objects {:?} at {}x{}, this run is {} for \
                    {:?} at {}x{}",
                theirs.size, theirs.objects, theirs.width, theirs.height, cfg.size, cfg.objects, cfg.width, cfg.height
            ),
        ));
    }
    fresh
        .into_iter()
        .map(|(name, t)| match ck.tensors.get(&name) {
            Some(c) if c.info() == t.info() => Ok((name, c.clone())),
            Some(c) => Err(Error::file(path, format!("'{name}' is {} there, the model needs {}", c.info(), t.info()))),
            None => Err(Error::file(path, format!("has no '{name}'"))),
        })
        .collect()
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
        SampleStream::new(&self.cfg, scenes, models, &self.views, true)
    }

    pub fn run<T: Executor>(
        &self,
        exe: &mut T,
        stream: &SampleStream,
        mut say: impl FnMut(&str),
    ) -> Result<TrainOutcome> {
        let t0 = std::time::Instant::now();
        let mut meta: BTreeMap<String, String> = self.cfg.metadata().into_iter().collect();
        meta.insert("views".into(), self.views.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(","));
        meta.insert("epochs".into(), self.epochs.to_string());
        meta.insert("data".into(), self.data.display().to_string());
        if let Some(init) = &self.init {
            meta.insert("init".into(), init.display().to_string());
        } else if let Some(resumed) = &self.resume {
            // A resumed fine-tuning run keeps the record of where it started.
            let ck = crate::train::Checkpoint::load(resumed)?;
            if let Some(init) = ck.metadata.get("init") {
                meta.insert("init".into(), init.clone());
            }
        }
        let tcfg = TrainConfig {
            epochs: self.epochs,
            schedule: LrSchedule::ExpDecay { lr: self.lr, factor: 0.9, every_epochs: 10 },
            metrics: self.metrics.clone(),
            checkpoint: Some(self.out.clone()),
            progress: self.progress,
            metadata: meta.clone(),
        };
        let mut trainer = Trainer::new(exe, tcfg);
        if let Some(step) = trainer.resume_or_init(
            self.resume.as_deref(),
            &["model", "config", "objects", "width", "height", "seed", "views"],
            || {
                let fresh = graph::build(&self.cfg, self.views[0], Purpose::Train)?.init;
                match &self.init {
                    Some(path) => init_from(path, &self.cfg, fresh),
                    None => Ok(fresh),
                }
            },
        )? {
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
        Ok(TrainOutcome {
            reports,
            losses: trainer.losses.clone(),
            seconds: t0.elapsed().as_secs_f64(),
            samples: stream.rounds() * stream.scenes_per_step.iter().sum::<usize>(),
        })
    }
}
