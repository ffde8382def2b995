//! Table 4.6 on a dataset's test split: SyMFM6D with and without the
//! symmetry-aware loss on one view and on several, next to MV6D, all with
//! MV6D's pose stage and metrics (`mv6d::eval`: ADD-S / ADD(-S) AUC up to
//! 10 cm and the shares below 2 cm; the same counted objects per scene).
//!
//! Columns, each a network and a view count:
//! - "FFB6D-like": the network trained without the symmetry loss
//!   (`--plain-weights`), first view only (FFB6D is SyMFM6D's single-view,
//!   symmetry-unaware ancestor);
//! - "SyMFM6D": the evaluated weights on the first view;
//! - "MV6D" (`--mv6d-weights`), on all views;
//! - "SyMFM6D, no sym. loss" (`--plain-weights`) and "SyMFM6D" on all views.
//!
//! Each network keeps its own keypoints: SyMFM6D's SIFT-FPS ones, MV6D's FPS ones.

use super::Config;
use super::graph::{self, Purpose};
use super::sample::{batch_inputs, build_sample};
use crate::graph::{AnyExecutor, Executor, Plan};
use crate::models::mv6d;
use crate::models::mv6d::eval::{MethodScores, names, scene_objects};
use crate::models::mv6d::pose::{PointVotes, PoseStage};
use crate::models::mv6d::sample::{LoadedScene, ObjectModel, check_object_ids, load_models};
use crate::tensor::Tensor;
use crate::train::Checkpoint;
use crate::train::trainer::load_for_inference;
use crate::{Device, Error, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The point draw of evaluation samples (fixed: evaluation is deterministic).
const EVAL_DRAW: u64 = 0xe7a1;

/// SyMFM6D for one view count with a checkpoint's weights.
pub struct Network {
    pub cfg: Config,
    pub views: usize,
    exe: AnyExecutor,
}

impl Network {
    pub fn load(ck: &Checkpoint, cfg: &Config, views: usize, device: Option<&Arc<Device>>) -> Result<Network> {
        let built = graph::build(cfg, 1, views, 1, Purpose::Infer)?;
        let mut exe = AnyExecutor::new(device, &Plan::new(&built.graph)?)?;
        load_for_inference(&mut exe, ck, false)?;
        Ok(Network { cfg: cfg.clone(), views, exe })
    }

    /// The per-point votes of `views` of a scene (in the shuffled point order of the sample).
    pub fn votes(
        &mut self,
        scene: &LoadedScene,
        views: &[usize],
        models: &BTreeMap<u32, ObjectModel>,
    ) -> Result<PointVotes> {
        let s = build_sample(&self.cfg, scene, views, models, EVAL_DRAW, false, 1, false)?;
        let feed_t = batch_inputs(&self.cfg, &[&s], false)?;
        let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(k, t)| (k.as_str(), t)).collect();
        let out = self.exe.run(&feed)?;
        Ok(PointVotes {
            xyz: s.base.xyz,
            kp_offsets: out.get("kp_offsets")?.as_f32()?.to_vec(),
            ctr_offsets: out.get("ctr_offsets")?.as_f32()?.to_vec(),
            class: out.get("class")?.as_u32()?.to_vec(),
        })
    }
}

/// Reads a SyMFM6D checkpoint and its config.
pub fn open_weights(path: &Path) -> Result<(Checkpoint, Config)> {
    let ck = Checkpoint::load(path)?;
    let cfg = Config::from_metadata(&ck.metadata, path)?;
    Ok((ck, cfg))
}

/// A network of either model, with the models carrying its keypoints.
enum AnyNet {
    Sym(Network),
    Mv6d(mv6d::eval::Network),
}

impl AnyNet {
    fn votes(
        &mut self,
        scene: &LoadedScene,
        views: &[usize],
        models: &BTreeMap<u32, ObjectModel>,
    ) -> Result<PointVotes> {
        match self {
            AnyNet::Sym(n) => n.votes(scene, views, models),
            AnyNet::Mv6d(n) => n.votes(scene, views, models),
        }
    }
}

/// One column of the table.
pub struct Column {
    pub method: String,
    pub views: usize,
    pub weights: String,
    pub scores: MethodScores,
}

pub struct Report {
    pub scenes: usize,
    pub objects: Vec<u32>,
    pub names: BTreeMap<u32, String>,
    /// For the symmetric flags (the evaluated network's models).
    pub models: BTreeMap<u32, ObjectModel>,
    pub columns: Vec<Column>,
}

/// What to compare: the evaluated weights, and optionally the same network
/// trained without the symmetry loss and MV6D.
pub struct Compare {
    pub weights: PathBuf,
    pub plain_weights: Option<PathBuf>,
    pub mv6d_weights: Option<PathBuf>,
    /// The multi-view count (Table 4.6: 3).
    pub views: usize,
}

fn checked_objects(path: &Path, theirs: &[u32], ours: &[u32]) -> Result<()> {
    if theirs != ours {
        return Err(Error::file(path, format!("is for objects {theirs:?}, the evaluated weights for {ours:?}")));
    }
    Ok(())
}

/// Evaluates the columns on `scenes` of `dataset`; `progress(done, total)` after every scene of every column.
pub fn evaluate(
    c: &Compare,
    dataset: &Path,
    scenes: &[LoadedScene],
    device: Option<Arc<Device>>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Report> {
    let (ck, cfg) = open_weights(&c.weights)?;
    if scenes.is_empty() {
        return Err(Error::file(dataset.join("test"), "holds no scenes to evaluate"));
    }
    let most = scenes.iter().map(|s| s.views.len()).min().unwrap_or(0);
    if c.views == 0 || c.views > most {
        return Err(Error::Invalid(format!("--views {}: the test scenes have {most} views (give 1..{most})", c.views)));
    }
    check_object_ids(dataset, scenes)?;
    let sym_models = super::job::models(dataset, &cfg)?;
    let fps_models = load_models(dataset, &cfg.objects)?;
    // (method, views, weights, network, its models)
    let mut plan: Vec<(String, usize, String, AnyNet, &BTreeMap<u32, ObjectModel>)> = Vec::new();
    let label = |p: &Path| p.display().to_string();
    let plain = match &c.plain_weights {
        Some(p) => {
            let (pck, pcfg) = open_weights(p)?;
            checked_objects(p, &pcfg.objects, &cfg.objects)?;
            if pck.metadata.get("symmetric_loss").map(String::as_str) == Some("true") {
                return Err(Error::file(p, "was trained with the symmetry loss; --plain-weights wants one without"));
            }
            Some((pck, pcfg, p))
        }
        None => None,
    };
    if let Some((pck, pcfg, p)) = &plain {
        let net = AnyNet::Sym(Network::load(pck, pcfg, 1, device.as_ref())?);
        plan.push(("FFB6D-like".into(), 1, label(p), net, &sym_models));
    }
    plan.push((
        "SyMFM6D".into(),
        1,
        label(&c.weights),
        AnyNet::Sym(Network::load(&ck, &cfg, 1, device.as_ref())?),
        &sym_models,
    ));
    if c.views > 1 {
        if let Some(p) = &c.mv6d_weights {
            let (mck, mcfg) = mv6d::eval::open_weights(p)?;
            checked_objects(p, &mcfg.objects, &cfg.objects)?;
            let net = AnyNet::Mv6d(mv6d::eval::Network::load(&mck, &mcfg, c.views, device.as_ref())?);
            plan.push(("MV6D".into(), c.views, label(p), net, &fps_models));
        }
        if let Some((pck, pcfg, p)) = &plain {
            let net = AnyNet::Sym(Network::load(pck, pcfg, c.views, device.as_ref())?);
            plan.push(("SyMFM6D, no sym. loss".into(), c.views, label(p), net, &sym_models));
        }
        let net = AnyNet::Sym(Network::load(&ck, &cfg, c.views, device.as_ref())?);
        plan.push(("SyMFM6D".into(), c.views, label(&c.weights), net, &sym_models));
    }
    let mut stage = PoseStage::new(device.clone());
    let total = plan.len() * scenes.len();
    let mut done = 0;
    let mut columns = Vec::new();
    for (method, views, weights, mut net, models) in plan {
        let mut scores = MethodScores { name: method.clone(), ..Default::default() };
        let chosen: Vec<usize> = (0..views).collect();
        for scene in scenes {
            let v = net.votes(scene, &chosen, models)?;
            let est = stage.run(&v, &cfg.objects, models)?;
            for (obj, pose) in scene_objects(scene, &cfg.sampling()) {
                scores.push(&models[&obj], obj, est.iter().find(|e| e.obj_id == obj), &pose)?;
            }
            done += 1;
            progress(done, total);
        }
        columns.push(Column { method, views, weights, scores });
    }
    Ok(Report {
        scenes: scenes.len(),
        objects: cfg.objects.clone(),
        names: names(dataset),
        models: sym_models,
        columns,
    })
}

const METRICS: [&str; 4] = ["ADD-S AUC", "ADD(-S) AUC", "ADD-S < 2 cm", "ADD(-S) < 2 cm"];

impl Report {
    fn symmetric(&self, obj: u32) -> bool {
        self.models.get(&obj).is_some_and(|m| m.symmetric)
    }

    fn header(&self, s: &mut String, first: &str) {
        *s += &format!("{first:<26}");
        for c in &self.columns {
            *s += &format!(" {:>22}", truncate(&c.method, 22));
        }
        *s += &format!("\n{:<26}", "views");
        for c in &self.columns {
            *s += &format!(" {:>22}", c.views);
        }
        *s += "\n";
    }

    /// Table 4.6's form, then the symmetric objects alone, then ADD(-S) AUC per object (Table 4.2's form).
    pub fn table(&self, adapter: &str) -> String {
        let mut s = format!(
            "SyMFM6D evaluation on {} test scenes ({adapter}); ADD(-S): ADD-S for symmetric objects (*)\n",
            self.scenes
        );
        for c in &self.columns {
            // The single-view baseline is SyMFM6D's network without the symmetry loss (sec. 4.8.4).
            let what = if c.method == "FFB6D-like" { ", SyMFM6D without the symmetry loss" } else { "" };
            let plural = if c.views == 1 { "" } else { "s" };
            s += &format!("  {} ({} view{plural}{what}): {}\n", c.method, c.views, c.weights);
        }
        s += "\n";
        self.header(&mut s, "all objects");
        let all: Vec<[f32; 4]> = self.columns.iter().map(|c| c.scores.table_metrics(&self.models, |_| true)).collect();
        let sym: Vec<[f32; 4]> =
            self.columns.iter().map(|c| c.scores.table_metrics(&self.models, |o| self.symmetric(o))).collect();
        for (i, name) in METRICS.iter().enumerate() {
            s += &format!("{name:<26}");
            for m in &all {
                s += &format!(" {:>22.1}", m[i]);
            }
            s += "\n";
        }
        s += "\nsymmetric objects only\n";
        for (i, name) in METRICS.iter().enumerate() {
            s += &format!("{name:<26}");
            for m in &sym {
                s += &format!(" {:>22.1}", m[i]);
            }
            s += "\n";
        }
        s += "\nADD(-S) AUC per object\n";
        self.header(&mut s, "object");
        for &obj in &self.objects {
            let mark = if self.symmetric(obj) { "*" } else { " " };
            let name = self.names.get(&obj).map(String::as_str).unwrap_or("");
            s += &format!("{:<26}", truncate(&format!("{obj:>2}{mark} {name}"), 26));
            for c in &self.columns {
                match c.scores.per_object.get(&obj) {
                    Some(_) => s += &format!(" {:>22.1}", c.scores.table_metrics(&self.models, |o| o == obj)[1]),
                    None => s += &format!(" {:>22}", "-"),
                }
            }
            s += "\n";
        }
        s
    }

    pub fn json(&self) -> serde_json::Value {
        let cols: Vec<serde_json::Value> = self
            .columns
            .iter()
            .map(|c| {
                let m = |keep: &dyn Fn(u32) -> bool| {
                    let v = c.scores.table_metrics(&self.models, keep);
                    json!({"adds_auc": v[0], "add_s_auc": v[1], "adds_below_2cm": v[2], "add_s_below_2cm": v[3]})
                };
                let per: serde_json::Map<String, serde_json::Value> =
                    self.objects.iter().map(|&o| (o.to_string(), m(&|x| x == o))).collect();
                json!({"method": c.method, "views": c.views, "weights": c.weights, "all": m(&|_| true),
                    "symmetric": m(&|o| self.symmetric(o)), "per_object": per})
            })
            .collect();
        json!({"scenes": self.scenes, "columns": cols})
    }
}

fn truncate(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

/// Fig. 4.10 for the first test scene whose first view shows a symmetric
/// object best (most pixels): the plain network's panel (with
/// `--plain-weights`) beside the evaluated one's, both on `c.views` views.
pub fn keypoint_picture(
    c: &Compare,
    dataset: &Path,
    scenes: &[LoadedScene],
    device: Option<Arc<Device>>,
) -> Result<(crate::data::bop::Rgb8, String)> {
    let (ck, cfg) = open_weights(&c.weights)?;
    let models = super::job::models(dataset, &cfg)?;
    // (pixels in view 0, scene index, object id)
    let mut best: Option<(usize, usize, u32)> = None;
    for (si, scene) in scenes.iter().enumerate() {
        let v0 = &scene.views[0];
        for (gi, (obj, _)) in v0.gt.iter().enumerate() {
            if !models.get(obj).is_some_and(|m| m.symmetric) {
                continue;
            }
            let px = v0.instance.iter().filter(|&&p| p as usize == gi + 1).count();
            if best.is_none_or(|(b, _, _)| px > b) {
                best = Some((px, si, *obj));
            }
        }
    }
    let (_, si, obj) = best.ok_or_else(|| Error::file(dataset.join("test"), "shows no symmetric object to draw"))?;
    let scene = &scenes[si];
    let truth = scene.views[0].gt.iter().find(|(o, _)| *o == obj).map(|(_, p)| *p).expect("found above");
    let class = cfg.class_of(obj).expect("a class of the model") as u32;
    let mut nets = Vec::new();
    if let Some(p) = &c.plain_weights {
        let (pck, pcfg) = open_weights(p)?;
        nets.push(Network::load(&pck, &pcfg, c.views, device.as_ref())?);
    }
    nets.push(Network::load(&ck, &cfg, c.views, device.as_ref())?);
    let mut stage = PoseStage::new(device.clone());
    let views: Vec<usize> = (0..c.views).collect();
    let mut panels = Vec::new();
    for net in &mut nets {
        let v = net.votes(scene, &views, &models)?;
        let est = stage.run(&v, &cfg.objects, &models)?;
        let e = est.iter().find(|e| e.obj_id == obj);
        panels.push(super::picture::panel(&scene.views[0], &v, class, e, &models[&obj], &truth));
    }
    let what = format!("scene {}, object {obj}, {} views", scene.id, c.views);
    Ok((super::picture::figure(&panels)?, what))
}
