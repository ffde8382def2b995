//! What `percept train symfm6d`, `percept eval symfm6d` and `percept pose`
//! with SyMFM6D weights do, behind the command line's parsing.

use super::graph::{self, Purpose};
use super::{Config, eval};
use crate::graph::{AnyExecutor, Plan, PlanFamily};
use crate::models::cli_support::{adapter_label, bar};
use crate::models::mv6d::commands::{PoseArgs, PoseNet, pose_with, trained_line};
use crate::models::mv6d::job::{dataset_objects, load_split, scenes_per_step, view_counts};
use crate::models::mv6d::pose::PointVotes;
use crate::models::mv6d::sample::{LoadedScene, ObjectModel};
use crate::train::trainer::DataSource;
use crate::{Device, Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub struct TrainArgs {
    pub data: PathBuf,
    pub config: String,
    pub views: Vec<usize>,
    pub epochs: usize,
    pub lr: f32,
    pub seed: u64,
    pub max_scenes: Option<usize>,
    /// Eq. 4.5 over the objects' symmetries (false: the identity alone).
    pub symmetric_loss: bool,
    pub out: Option<PathBuf>,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
}

/// The config for a dataset: its objects and image size (as MV6D's `config_for`).
pub fn config_for(size: &str, data: &Path, seed: u64) -> Result<Config> {
    let m = crate::models::mv6d::commands::config_for("tiny", data, seed)?;
    let mut cfg = Config::new(size, dataset_objects(data)?)?;
    (cfg.width, cfg.height, cfg.seed) = (m.width, m.height, seed);
    Ok(cfg)
}

pub fn train(args: &TrainArgs, device: Option<Arc<Device>>) -> Result<()> {
    if args.epochs == 0 {
        return Err(Error::Invalid("--epochs must be positive".into()));
    }
    let counts = view_counts(&args.views)?;
    let cfg = config_for(&args.config, &args.data, args.seed)?;
    for &c in &counts {
        cfg.check(c)?;
    }
    let out =
        args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("symfm6d-{}.safetensors", cfg.size)));
    crate::fsutil::check_writable_file(&out, "the checkpoint (--out)")?;
    let job = super::job::TrainJob {
        cfg: cfg.clone(),
        data: args.data.clone(),
        views: counts.clone(),
        epochs: args.epochs,
        lr: args.lr,
        max_scenes: args.max_scenes,
        symmetric_loss: args.symmetric_loss,
        out: out.clone(),
        metrics: args.metrics.clone(),
        resume: args.resume.clone(),
        progress: true,
    };
    let b = bar(0, "loading scenes");
    let (stream, slots) = job.stream(|d, n| {
        b.set_length(n as u64);
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    let per_step = scenes_per_step(&counts);
    let mut members = Vec::new();
    let mut parameters = 0;
    for (&c, &b) in counts.iter().zip(&per_step) {
        let built = graph::build(&cfg, b, c, slots, Purpose::Train)?;
        parameters = built.parameters;
        members.push(AnyExecutor::new(device.as_ref(), &Plan::new(&built.graph)?)?);
    }
    let steps: Vec<String> = counts.iter().zip(&per_step).map(|(c, b)| format!("{b} x {c}")).collect();
    println!(
        "training SyMFM6D {} ({parameters} parameters; {} classes, {}x{} images, {} points per view, {} view{}) on {} \
            scenes of {}, {} steps per epoch of {} scenes x views, with {}: {} epochs, Adam {} x0.9 every 10 epochs, \
            seed {}; keypoint loss {}",
        cfg.size,
        cfg.classes(),
        cfg.width,
        cfg.height,
        cfg.points_per_view,
        counts.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(" or "),
        if counts == [1] { "" } else { "s" },
        stream.scenes.len(),
        args.data.display(),
        stream.batches(),
        steps.join(" or "),
        adapter_label(device.as_ref()),
        args.epochs,
        args.lr,
        cfg.seed,
        if args.symmetric_loss {
            format!("symmetry-aware (eq. 4.5, up to {slots} symmetries per object)")
        } else {
            "plain (the identity alone)".into()
        }
    );
    let mut exe = PlanFamily::new(members)?;
    let outcome = job.run(&mut exe, &stream, slots, |s| println!("{s}"))?;
    println!("{}", trained_line(&outcome.losses, outcome.seconds, &out));
    Ok(())
}

pub struct EvalArgs {
    pub weights: PathBuf,
    pub data: PathBuf,
    pub views: usize,
    pub max_scenes: Option<usize>,
    pub json: bool,
    pub plain_weights: Option<PathBuf>,
    pub mv6d_weights: Option<PathBuf>,
    /// Fig. 4.10's keypoint picture (PNG).
    pub picture: Option<PathBuf>,
}

pub fn evaluate(args: &EvalArgs, device: Option<Arc<Device>>) -> Result<()> {
    let b = bar(0, "loading scenes");
    let scenes = load_split(&args.data, "test", args.max_scenes, |d, n| {
        b.set_length(n as u64);
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    let compare = eval::Compare {
        weights: args.weights.clone(),
        plain_weights: args.plain_weights.clone(),
        mv6d_weights: args.mv6d_weights.clone(),
        views: args.views,
    };
    let b = bar(0, "scenes");
    let report = eval::evaluate(&compare, &args.data, &scenes, device.clone(), |d, n| {
        b.set_length(n as u64);
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.json()).unwrap_or_default());
    } else {
        println!("{}", report.table(&adapter_label(device.as_ref())));
    }
    if let Some(path) = &args.picture {
        let (img, what) = eval::keypoint_picture(&compare, &args.data, &scenes, device.clone())?;
        crate::data::bop::write_rgb(path, &img)?;
        let panels = if args.plain_weights.is_some() { "without (left) and with (right)" } else { "with" };
        eprintln!("wrote {} (keypoint votes {panels} the symmetry loss; {what})", path.display());
    }
    Ok(())
}

/// SyMFM6D as `percept pose` runs it.
struct SymPoseNet {
    ck: crate::train::Checkpoint,
    cfg: Config,
    net: Option<eval::Network>,
}

impl PoseNet for SymPoseNet {
    fn objects(&self) -> &[u32] {
        &self.cfg.objects
    }
    fn models(&self, dataset: &Path) -> Result<BTreeMap<u32, ObjectModel>> {
        super::job::models(dataset, &self.cfg)
    }
    fn prepare(&mut self, views: usize, device: Option<&Arc<Device>>) -> Result<()> {
        self.net = Some(eval::Network::load(&self.ck, &self.cfg, views, device)?);
        Ok(())
    }
    fn votes(
        &mut self,
        scene: &LoadedScene,
        views: &[usize],
        models: &BTreeMap<u32, ObjectModel>,
    ) -> Result<PointVotes> {
        self.net
            .as_mut()
            .ok_or_else(|| Error::Invalid("symfm6d: pose before prepare".into()))?
            .votes(scene, views, models)
    }
}

/// `percept pose --model symfm6d`.
pub fn pose(args: &PoseArgs, device: Option<Arc<Device>>) -> Result<()> {
    let (ck, cfg) = eval::open_weights(&args.weights)?;
    pose_with(args, device, &mut SymPoseNet { ck, cfg, net: None })
}
