//! What `percept train mv6d`, `percept eval mv6d` and `percept pose` do,
//! behind the command line's parsing.

use super::graph::{self, Purpose};
use super::job::{TrainJob, dataset_objects, load_split};
use super::pose::PointVotes;
use super::sample::{LoadedScene, ObjectModel};
use super::{Config, eval};
use crate::graph::{AnyExecutor, Plan, PlanFamily};
use crate::models::cli_support::{adapter_label, bar};
use crate::train::trainer::DataSource;
use crate::{Device, Error, Result};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

pub struct TrainArgs {
    pub data: PathBuf,
    pub config: String,
    /// View counts; several take turns (`job`'s variable view counts).
    pub views: Vec<usize>,
    pub epochs: usize,
    pub lr: f32,
    pub seed: u64,
    pub max_scenes: Option<usize>,
    pub out: Option<PathBuf>,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    pub init: Option<PathBuf>,
}

/// The model config for a dataset: its objects, its image size.
pub fn config_for(size: &str, data: &std::path::Path, seed: u64) -> Result<Config> {
    let mut cfg = Config::new(size, dataset_objects(data)?)?;
    let cam = data.join("camera.json");
    if cam.exists() {
        let text = std::fs::read_to_string(&cam).map_err(|e| Error::io(&cam, e))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| Error::file(&cam, format!("is not valid JSON: {e}")))?;
        let dim = |k: &str| {
            v.get(k)
                .and_then(|x| x.as_u64())
                .map(|x| x as usize)
                .ok_or_else(|| Error::file(&cam, format!("field '{k}' is missing")))
        };
        cfg.width = dim("width")?;
        cfg.height = dim("height")?;
    }
    cfg.seed = seed;
    Ok(cfg)
}

pub fn train(args: &TrainArgs, device: Option<Arc<Device>>) -> Result<()> {
    if args.epochs == 0 {
        return Err(Error::Invalid("--epochs must be positive".into()));
    }
    let counts = super::job::view_counts(&args.views)?;
    let cfg = config_for(&args.config, &args.data, args.seed)?;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("mv6d-{}.safetensors", cfg.size)));
    crate::fsutil::check_writable_file(&out, "the checkpoint (--out)")?;
    let job = TrainJob {
        cfg: cfg.clone(),
        data: args.data.clone(),
        views: counts.clone(),
        epochs: args.epochs,
        lr: args.lr,
        max_scenes: args.max_scenes,
        out: out.clone(),
        metrics: args.metrics.clone(),
        resume: args.resume.clone(),
        init: args.init.clone(),
        progress: true,
    };
    let b = bar(0, "loading scenes");
    let stream = job.stream(|d, n| {
        b.set_length(n as u64);
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    let built = graph::build(&cfg, counts[0], Purpose::Train)?;
    let per_step = super::job::scenes_per_step(&counts);
    let steps: Vec<String> = counts.iter().zip(&per_step).map(|(c, b)| format!("{b} x {c}")).collect();
    println!(
        "training MV6D {} ({} parameters; {} classes, {}x{} images, {} points per view, {} {}) on {} scenes of {}, {} \
            steps per epoch of {} scenes x views, with {}: {} epochs, Adam {} x0.9 every 10 epochs, seed {}",
        cfg.size,
        built.parameters,
        cfg.classes(),
        cfg.width,
        cfg.height,
        cfg.points_per_view,
        counts.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(" or "),
        if counts == [1] { "view" } else { "views" },
        stream.scenes.len(),
        args.data.display(),
        stream.batches(),
        steps.join(" or "),
        adapter_label(device.as_ref()),
        args.epochs,
        args.lr,
        cfg.seed
    );
    let mut members = Vec::new();
    for (&c, &b) in counts.iter().zip(&per_step) {
        members.push(AnyExecutor::new(
            device.as_ref(),
            &Plan::new(&graph::build_batched(&cfg, b, c, Purpose::Train)?.graph)?,
        )?);
    }
    let mut exe = PlanFamily::new(members)?;
    let outcome = job.run(&mut exe, &stream, |s| println!("{s}"))?;
    println!("{}", trained_line(&outcome.losses, outcome.seconds, &out));
    Ok(())
}

/// The closing line of a pose model's training: steps, time, the loss over
/// the first and last 50 steps (or halves of a shorter run, so that they never
/// share a step), the checkpoint.
pub fn trained_line(losses: &[f32], seconds: f64, out: &std::path::Path) -> String {
    let window = (losses.len() / 2).clamp(1, 50);
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    let first = mean(&losses[..window.min(losses.len())]);
    let last = mean(&losses[losses.len().saturating_sub(window)..]);
    format!(
        "trained {} steps in {seconds:.0} s ({:.2} s per step); loss over the first and last {window} step{} \
            {first:.4} -> {last:.4}; wrote {}",
        losses.len(),
        seconds / losses.len().max(1) as f64,
        if window == 1 { "" } else { "s" },
        out.display()
    )
}

pub struct EvalArgs {
    pub weights: PathBuf,
    pub data: PathBuf,
    pub views: Vec<usize>,
    pub max_scenes: Option<usize>,
    pub json: bool,
    pub no_baselines: bool,
    /// A separately trained single-view network for the baselines.
    pub baseline_weights: Option<PathBuf>,
}

pub fn evaluate(args: &EvalArgs, device: Option<Arc<Device>>) -> Result<()> {
    let b = bar(0, "loading scenes");
    let scenes = load_split(&args.data, "test", args.max_scenes, |d, n| {
        b.set_length(n as u64);
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    let b = bar(scenes.len() * args.views.len(), "scenes");
    let baselines = match (&args.baseline_weights, args.no_baselines) {
        (_, true) => eval::Baselines::None,
        (Some(p), false) => eval::Baselines::Weights(p),
        (None, false) => eval::Baselines::SameWeights,
    };
    let report = eval::evaluate(&args.weights, &args.data, &scenes, &args.views, baselines, device.clone(), |d| {
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.json()).unwrap_or_default());
    } else {
        println!("{}", report.table(&adapter_label(device.as_ref())));
    }
    Ok(())
}

pub struct PoseArgs {
    pub weights: PathBuf,
    pub scene: PathBuf,
    pub views: Vec<usize>,
    pub out: PathBuf,
}

/// `percept pose`: every object's pose in one scene from the chosen views;
/// writes OUT/results.csv (the BOP results format: scene_id, im_id, obj_id,
/// score, R row-major, t in mm, time in s; poses in the first chosen view's
/// camera), OUT/overlay_IM.png per view and OUT/overlays.png (all views
/// side by side), all or nothing.
/// What `pose` needs of a network: MV6D's or SyMFM6D's.
pub trait PoseNet {
    /// Its classes' object ids.
    fn objects(&self) -> &[u32];
    /// The dataset's models with this network's keypoints.
    fn models(&self, dataset: &std::path::Path) -> Result<BTreeMap<u32, ObjectModel>>;
    /// Builds the network for `views` views.
    fn prepare(&mut self, views: usize, device: Option<&Arc<Device>>) -> Result<()>;
    fn votes(
        &mut self,
        scene: &LoadedScene,
        views: &[usize],
        models: &BTreeMap<u32, ObjectModel>,
    ) -> Result<PointVotes>;
}

/// MV6D as `pose` runs it.
struct Mv6dPoseNet {
    ck: crate::train::Checkpoint,
    cfg: Config,
    net: Option<eval::Network>,
}

impl PoseNet for Mv6dPoseNet {
    fn objects(&self) -> &[u32] {
        &self.cfg.objects
    }
    fn models(&self, dataset: &std::path::Path) -> Result<BTreeMap<u32, ObjectModel>> {
        super::sample::load_models(dataset, &self.cfg.objects)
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
        self.net.as_mut().ok_or_else(|| Error::Invalid("mv6d: pose before prepare".into()))?.votes(scene, views, models)
    }
}

/// `percept pose` with MV6D weights.
pub fn pose(args: &PoseArgs, device: Option<Arc<Device>>) -> Result<()> {
    let (ck, cfg) = eval::open_weights(&args.weights)?;
    pose_with(args, device, &mut Mv6dPoseNet { ck, cfg, net: None })
}

pub fn pose_with(args: &PoseArgs, device: Option<Arc<Device>>, net: &mut dyn PoseNet) -> Result<()> {
    use super::pose::PoseStage;
    use super::sample::load_scene;
    use crate::data::raster::Pinhole;
    let scene = load_scene(&args.scene)?;
    if args.views.is_empty() {
        return Err(Error::Invalid("--views needs at least one view index, e.g. 0,1,2".into()));
    }
    if let Some(&v) = args.views.iter().find(|&&v| v >= scene.views.len()) {
        return Err(Error::Invalid(format!(
            "--views: scene {} has views 0..{}, not {v}",
            args.scene.display(),
            scene.views.len() - 1
        )));
    }
    let mut unique = args.views.clone();
    unique.sort_unstable();
    unique.dedup();
    if unique.len() != args.views.len() {
        return Err(Error::Invalid("--views names a view twice".into()));
    }
    let dataset = args
        .scene
        .parent()
        .and_then(|p| p.parent())
        .ok_or_else(|| Error::file(&args.scene, "is not inside a BOP dataset (DATASET/SPLIT/SCENE)"))?;
    super::sample::check_object_ids(dataset, std::slice::from_ref(&scene))?;
    let objects = net.objects().to_vec();
    let models = net.models(dataset)?;
    let meshes = super::picture::load_meshes(dataset, &objects)?;
    let set = crate::fsutil::OutputSet::create(&args.out)?;
    let t0 = std::time::Instant::now();
    net.prepare(args.views.len(), device.as_ref())?;
    let mut stage = PoseStage::new(device.clone());
    // One untimed run builds the pipelines; the reported time is a second run.
    let warm = net.votes(&scene, &args.views, &models)?;
    stage.run(&warm, &objects, &models)?;
    let t1 = std::time::Instant::now();
    let votes = net.votes(&scene, &args.views, &models)?;
    let estimates = stage.run(&votes, &objects, &models)?;
    let seconds = t1.elapsed().as_secs_f64();
    let reference = &scene.views[args.views[0]];
    let mut csv = String::from("scene_id,im_id,obj_id,score,R,t,time\n");
    for e in &estimates {
        let r = e.pose.r_rows().map(|x| format!("{x:.6}")).join(" ");
        let t = e.pose.t.to_array().map(|x| format!("{:.3}", x * 1000.0)).join(" ");
        csv += &format!("{},{},{},{:.4},{r},{t},{seconds:.4}\n", scene.id, args.views[0], e.obj_id, e.score);
    }
    crate::fsutil::write_atomic(&set.path("results.csv")?, csv.as_bytes())?;
    let mut overlays = Vec::new();
    for &v in &args.views {
        let view = &scene.views[v];
        let to_view = view.w2c.after(&reference.w2c.inverse());
        let cam = Pinhole {
            fx: view.k[0],
            fy: view.k[1],
            cx: view.k[2],
            cy: view.k[3],
            width: view.width,
            height: view.height,
        };
        let est: Vec<(u32, crate::data::rgbd_scene::Rigid)> =
            estimates.iter().map(|e| (e.obj_id, to_view.after(&e.pose))).collect();
        let rgb = crate::data::bop::Rgb8 { width: view.width, height: view.height, data: view.rgb.clone() };
        let img = super::picture::overlay(&rgb, &cam, &meshes, &view.gt, &est);
        crate::data::bop::write_rgb(&set.path(format!("overlay_{v:06}.png"))?, &img)?;
        overlays.push(img);
    }
    crate::data::bop::write_rgb(&set.path("overlays.png")?, &super::picture::side_by_side(&overlays)?)?;
    set.commit()?;
    println!(
        "{} objects in scene {} from views {:?} in {:.0} ms ({}, after {:.1} s of set-up); wrote {}/results.csv, {} \
            overlays and overlays.png (green: ground truth)",
        estimates.len(),
        scene.id,
        args.views,
        seconds * 1000.0,
        adapter_label(device.as_ref()),
        (t1 - t0).as_secs_f64(),
        args.out.display(),
        args.views.len()
    );
    Ok(())
}
