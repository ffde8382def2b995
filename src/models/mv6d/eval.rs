//! Evaluation of sec. 4.7.1 (Tables 4.4-4.6, B.5-B.6): ADD (eq. 4.6) for
//! non-symmetric and ADD-S (eq. 4.7) for symmetric objects (ADD(-S)), ADD-S
//! for all, each as the area under the accuracy-threshold curve up to 10 cm
//! (the YCB-Video protocol) and as the share below 2 cm; per object and for
//! all; per view count. An object counts in a scene when it covers at least
//! `MIN_VISIBLE_SHARE` of the pixels of any of the scene's views (60 pixels
//! at 160x120), for every method and view count alike, so a method that
//! cannot see it scores it a miss. One instance per class, as in MV-YCB.
//!
//! Methods, same data and code paths (sec. 4.8):
//! - single view: the network on the first view alone (= PVN3D, sec. 4.8.1);
//! - late fusion with known cameras (CosyPose-like): the single-view network
//!   on each view, the poses moved into the first camera's frame with the
//!   known poses; per object the hypothesis closest to the others (mean
//!   keypoint distance), refined by one fit to the voted keypoints of every
//!   view whose hypothesis agrees with it within `AGREE`;
//! - MV6D: the network on all views at once.

use super::graph::{self, Purpose};
use super::pose::{Estimate, PointVotes, PoseStage, fit_all};
use super::sample::{LoadedScene, ObjectModel, build_sample, inputs, load_models};
use super::{Config, KEYPOINTS};
use crate::data::rgbd_scene::Rigid;
use crate::graph::{AnyExecutor, Executor, Plan};
use crate::ops::Op;
use crate::ops::geometry::{PoseDistance, add_auc};
use crate::tensor::Tensor;
use crate::train::Checkpoint;
use crate::train::trainer::load_for_inference;
use crate::{Device, Error, Result};
use glam::Vec3;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

pub const MIN_VISIBLE_SHARE: f64 = 60.0 / 19_200.0;
/// Late fusion keeps the views whose hypothesis lies within this mean keypoint distance (m) of the chosen one.
pub const AGREE: f32 = 0.02;
/// Thresholds of the metrics (m).
pub const AUC_MAX: f32 = 0.1;
pub const CLOSE: f32 = 0.02;
/// The point draw of evaluation samples (fixed: evaluation is deterministic).
const EVAL_DRAW: u64 = 0xe7a1;

/// The network for one view count with the checkpoint's weights.
pub struct Network {
    pub cfg: Config,
    pub views: usize,
    exe: AnyExecutor,
}

impl Network {
    pub fn load(ck: &Checkpoint, cfg: &Config, views: usize, device: Option<&Arc<Device>>) -> Result<Network> {
        let built = graph::build(cfg, views, Purpose::Infer)?;
        let mut exe = AnyExecutor::new(device, &Plan::new(&built.graph)?)?;
        load_for_inference(&mut exe, ck, false)?;
        Ok(Network { cfg: cfg.clone(), views, exe })
    }

    /// The per-point votes of `views` of a scene (their count must be `self.views`).
    pub fn votes(
        &mut self,
        scene: &LoadedScene,
        views: &[usize],
        models: &BTreeMap<u32, ObjectModel>,
    ) -> Result<PointVotes> {
        let s = build_sample(&self.cfg, scene, views, models, EVAL_DRAW, false)?;
        let feed_t = inputs(&self.cfg, &s, false)?;
        let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(k, t)| (k.as_str(), t)).collect();
        let out = self.exe.run(&feed)?;
        Ok(PointVotes {
            xyz: s.xyz,
            kp_offsets: out.get("kp_offsets")?.as_f32()?.to_vec(),
            ctr_offsets: out.get("ctr_offsets")?.as_f32()?.to_vec(),
            class: out.get("class")?.as_u32()?.to_vec(),
        })
    }
}

/// Reads a checkpoint and the model config it was trained with.
pub fn open_weights(path: &Path) -> Result<(Checkpoint, Config)> {
    let ck = Checkpoint::load(path)?;
    let cfg = Config::from_metadata(&ck.metadata, path)?;
    Ok((ck, cfg))
}

/// The objects that count in a scene (see the module notes).
pub fn scene_objects(scene: &LoadedScene, cfg: &Config) -> Vec<(u32, Rigid)> {
    let reference = &scene.views[0];
    reference
        .gt
        .iter()
        .filter(|(id, _)| cfg.class_of(*id).is_some())
        .filter(|(id, _)| {
            scene.views.iter().any(|v| {
                let Some(gi) = v.gt.iter().position(|(g, _)| g == id) else { return false };
                v.instance.iter().filter(|&&p| p as usize == gi + 1).count() as f64
                    >= MIN_VISIBLE_SHARE * v.instance.len() as f64
            })
        })
        .copied()
        .collect()
}

/// (ADD, ADD-S) of an estimate against the truth, by the reference ops.
pub fn distances(model: &ObjectModel, pred: &Rigid, truth: &Rigid) -> Result<(f32, f32)> {
    let pts: Vec<f32> = model.points.iter().flat_map(|p| p.to_array()).collect();
    let rows = |r: &Rigid| r.r_rows().map(|x| x as f32).to_vec();
    let t = |r: &Rigid| r.t.to_array().to_vec();
    let ins = [
        Tensor::from_f32([model.points.len(), 3], pts)?,
        Tensor::from_f32([1, 3, 3], rows(pred))?,
        Tensor::from_f32([1, 3], t(pred))?,
        Tensor::from_f32([1, 3, 3], rows(truth))?,
        Tensor::from_f32([1, 3], t(truth))?,
    ];
    let refs: Vec<&Tensor> = ins.iter().collect();
    let add = PoseDistance { symmetric: false }.cpu(&refs)?[0].as_f32()?[0];
    let adds = PoseDistance { symmetric: true }.cpu(&refs)?[0].as_f32()?[0];
    Ok((add, adds))
}

/// Late fusion of per-view estimates (each in its own camera) into the reference camera 0.
pub fn late_fusion(
    scene: &LoadedScene,
    per_view: &[(usize, Vec<Estimate>)],
    models: &BTreeMap<u32, ObjectModel>,
) -> Vec<Estimate> {
    let ref_w2c = scene.views[per_view[0].0].w2c;
    let mut by_obj: BTreeMap<u32, Vec<Estimate>> = BTreeMap::new();
    for (v, ests) in per_view {
        let to_ref = ref_w2c.after(&scene.views[*v].w2c.inverse());
        for e in ests {
            let moved = Estimate {
                pose: to_ref.after(&e.pose),
                voted: e.voted.iter().map(|p| to_ref.r * *p + to_ref.t).collect(),
                ..e.clone()
            };
            by_obj.entry(e.obj_id).or_default().push(moved);
        }
    }
    let mut out = Vec::new();
    for (obj, hyps) in by_obj {
        let Some(model) = models.get(&obj) else { continue };
        let kp = |r: &Rigid| -> Vec<Vec3> {
            model.keypoints.iter().chain(std::iter::once(&model.centre)).map(|p| r.r * *p + r.t).collect()
        };
        let gap = |a: &Rigid, b: &Rigid| -> f32 {
            kp(a).iter().zip(kp(b)).map(|(x, y)| x.distance(y)).sum::<f32>() / (KEYPOINTS + 1) as f32
        };
        let best = (0..hyps.len())
            .min_by(|&i, &j| {
                let cost = |k: usize| {
                    hyps.iter()
                        .enumerate()
                        .filter(|(m, _)| *m != k)
                        .map(|(_, h)| gap(&hyps[k].pose, &h.pose))
                        .sum::<f32>()
                };
                cost(i).total_cmp(&cost(j)).then(i.cmp(&j))
            })
            .unwrap_or(0);
        let agreeing: Vec<Vec<Vec3>> =
            hyps.iter().filter(|h| gap(&h.pose, &hyps[best].pose) < AGREE).map(|h| h.voted.clone()).collect();
        let pose = if agreeing.len() > 1 { fit_all(model, &agreeing) } else { hyps[best].pose };
        out.push(Estimate { pose, ..hyps[best].clone() });
    }
    out
}

/// Distances of every counted object of every scene, per method.
#[derive(Clone, Debug, Default)]
pub struct MethodScores {
    pub name: String,
    /// obj_id -> [(ADD, ADD-S)] over the scenes.
    pub per_object: BTreeMap<u32, Vec<(f32, f32)>>,
}

impl MethodScores {
    pub fn push(&mut self, model: &ObjectModel, obj: u32, est: Option<&Estimate>, truth: &Rigid) -> Result<()> {
        let d = match est {
            Some(e) => distances(model, &e.pose, truth)?,
            None => (f32::INFINITY, f32::INFINITY),
        };
        self.per_object.entry(obj).or_default().push(d);
        Ok(())
    }

    /// (ADD-S AUC, ADD(-S) AUC, ADD(-S) < 2 cm) in percent for `objects` (None: all).
    pub fn metrics(&self, models: &BTreeMap<u32, ObjectModel>, only: Option<u32>) -> [f32; 3] {
        let [a, b, _, d] = self.table_metrics(models, |o| only.is_none_or(|x| x == o));
        [a, b, d]
    }

    /// Table 4.6's rows in percent: ADD-S AUC, ADD(-S) AUC, ADD-S < 2 cm,
    /// ADD(-S) < 2 cm over the objects `keep` accepts.
    pub fn table_metrics(&self, models: &BTreeMap<u32, ObjectModel>, keep: impl Fn(u32) -> bool) -> [f32; 4] {
        let (mut adds, mut adds_or) = (Vec::new(), Vec::new());
        for (obj, ds) in &self.per_object {
            if !keep(*obj) {
                continue;
            }
            let sym = models.get(obj).is_some_and(|m| m.symmetric);
            for &(a, s) in ds {
                adds.push(s);
                adds_or.push(if sym { s } else { a });
            }
        }
        let close = |v: &[f32]| {
            if v.is_empty() { 0.0 } else { v.iter().filter(|&&d| d < CLOSE).count() as f32 / v.len() as f32 * 100.0 }
        };
        [add_auc(&adds, AUC_MAX) * 100.0, add_auc(&adds_or, AUC_MAX) * 100.0, close(&adds), close(&adds_or)]
    }
}

pub struct Report {
    pub scenes: usize,
    pub objects: Vec<u32>,
    pub names: BTreeMap<u32, String>,
    pub models: BTreeMap<u32, ObjectModel>,
    /// (view count, methods).
    pub rows: Vec<(usize, Vec<MethodScores>)>,
    pub weights: String,
    /// The baselines' own single-view weights (None: the evaluated weights on single views).
    pub baseline_weights: Option<String>,
}

/// Object names from models/keypoints.json (empty where it has none).
pub fn names(dataset: &Path) -> BTreeMap<u32, String> {
    let p = dataset.join("models/keypoints.json");
    let v: serde_json::Value =
        std::fs::read_to_string(p).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
    v.as_object()
        .map(|m| m.iter().filter_map(|(k, e)| Some((k.parse().ok()?, e.get("name")?.as_str()?.to_string()))).collect())
        .unwrap_or_default()
}

/// Which networks the baselines run: none, the evaluated one on single
/// views, or a separately trained single-view network (PVN3D trained as such).
#[derive(Clone, Copy, Debug)]
pub enum Baselines<'a> {
    None,
    SameWeights,
    Weights(&'a Path),
}

/// Evaluates `weights` on `scenes` for each view count; `progress(done)` after every scene and view count.
pub fn evaluate(
    weights: &Path,
    dataset: &Path,
    scenes: &[LoadedScene],
    view_counts: &[usize],
    baselines: Baselines,
    device: Option<Arc<Device>>,
    mut progress: impl FnMut(usize),
) -> Result<Report> {
    let (ck, cfg) = open_weights(weights)?;
    if scenes.is_empty() {
        return Err(Error::file(dataset.join("test"), "holds no scenes to evaluate"));
    }
    let most = scenes.iter().map(|s| s.views.len()).min().unwrap_or(0);
    if let Some(&k) = view_counts.iter().find(|&&k| k == 0 || k > most) {
        return Err(Error::Invalid(format!("--views {k}: the test scenes have {most} views (give 1..{most})")));
    }
    super::sample::check_object_ids(dataset, scenes)?;
    let models = load_models(dataset, &cfg.objects)?;
    let mut stage = PoseStage::new(device.clone());
    let mut single = Network::load(&ck, &cfg, 1, device.as_ref())?;
    // The baselines' single-view network: these weights, or others of the same classes and image size.
    let (mut baseline_net, baseline_weights) = match baselines {
        Baselines::Weights(path) => {
            let (bck, bcfg) = open_weights(path)?;
            if bcfg.objects != cfg.objects || (bcfg.width, bcfg.height) != (cfg.width, cfg.height) {
                return Err(Error::file(
                    path,
                    format!(
                        "the baseline weights are for objects {:?} at {}x{}, the evaluated ones for {:?} at {}x{}",
                        bcfg.objects, bcfg.width, bcfg.height, cfg.objects, cfg.width, cfg.height
                    ),
                ));
            }
            (Some(Network::load(&bck, &bcfg, 1, device.as_ref())?), Some(path.display().to_string()))
        }
        _ => (None, None),
    };
    let baselines = !matches!(baselines, Baselines::None);
    let mut nets: BTreeMap<usize, Network> = BTreeMap::new();
    let mut rows = Vec::new();
    let mut done = 0;
    // Single-view estimates per (scene, view): the same for every view count, so computed once.
    let mut single_view: BTreeMap<(usize, usize), Vec<Estimate>> = BTreeMap::new();
    for &k in view_counts {
        if k > 1 && !nets.contains_key(&k) {
            nets.insert(k, Network::load(&ck, &cfg, k, device.as_ref())?);
        }
        let mut mv = MethodScores { name: "MV6D".into(), ..Default::default() };
        let mut sv = MethodScores { name: "single view (PVN3D)".into(), ..Default::default() };
        let mut lf = MethodScores { name: "late fusion, known cameras (CosyPose-like)".into(), ..Default::default() };
        for (si, scene) in scenes.iter().enumerate() {
            let views: Vec<usize> = (0..k).collect();
            let truth = scene_objects(scene, &cfg);
            let net = if k == 1 { &mut single } else { nets.get_mut(&k).expect("built above") };
            let v = net.votes(scene, &views, &models)?;
            let mv_est = stage.run(&v, &cfg.objects, &models)?;
            let (mut sv_est, mut lf_est) = (Vec::new(), Vec::new());
            if baselines && k > 1 {
                let mut per_view = Vec::new();
                for &view in &views {
                    let est = match single_view.entry((si, view)) {
                        std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                        std::collections::btree_map::Entry::Vacant(e) => {
                            let v1 = baseline_net.as_mut().unwrap_or(&mut single).votes(scene, &[view], &models)?;
                            e.insert(stage.run(&v1, &cfg.objects, &models)?)
                        }
                    };
                    per_view.push((view, est.clone()));
                }
                sv_est = per_view[0].1.clone();
                lf_est = late_fusion(scene, &per_view, &models);
            }
            for (obj, pose) in &truth {
                let model = &models[obj];
                mv.push(model, *obj, mv_est.iter().find(|e| e.obj_id == *obj), pose)?;
                if baselines && k > 1 {
                    sv.push(model, *obj, sv_est.iter().find(|e| e.obj_id == *obj), pose)?;
                    lf.push(model, *obj, lf_est.iter().find(|e| e.obj_id == *obj), pose)?;
                }
            }
            done += 1;
            progress(done);
        }
        let methods = if baselines && k > 1 { vec![sv, lf, mv] } else { vec![mv] };
        rows.push((k, methods));
    }
    Ok(Report {
        scenes: scenes.len(),
        objects: cfg.objects.clone(),
        names: names(dataset),
        models,
        rows,
        weights: weights.display().to_string(),
        baseline_weights,
    })
}

impl Report {
    pub fn table(&self, adapter: &str) -> String {
        let mut s = format!(
            "MV6D evaluation of {} on {} test scenes ({adapter}); ADD(-S): ADD-S for symmetric objects\n",
            self.weights, self.scenes
        );
        if let Some(b) = &self.baseline_weights {
            s += &format!("single view and late fusion run the single-view network {b}\n");
        }
        s += &format!(
            "{:<46} {:>6} {:>12} {:>13} {:>14}\n",
            "method", "views", "ADD-S AUC", "ADD(-S) AUC", "ADD(-S) <2cm"
        );
        for (k, methods) in &self.rows {
            for m in methods {
                let [a, b, c] = m.metrics(&self.models, None);
                // The single-view baseline sees the first of the k views only.
                let used = if m.name.starts_with("single") { format!("1 of {k}") } else { k.to_string() };
                s += &format!("{:<46} {:>6} {:>12.1} {:>13.1} {:>14.1}\n", m.name, used, a, b, c);
            }
        }
        if let Some((k, methods)) = self.rows.last() {
            s += &format!("\nADD(-S) AUC per object, {k} views\n{:<22}", "object");
            for m in methods {
                s += &format!(" {:>12}", m.name.split([' ', ',']).next().unwrap_or(""));
            }
            s += "\n";
            for obj in &self.objects {
                s += &format!("{:<22}", format!("{obj:>2} {}", self.names.get(obj).map(String::as_str).unwrap_or("")));
                for m in methods {
                    s += &format!(" {:>12.1}", m.metrics(&self.models, Some(*obj))[1]);
                }
                s += "\n";
            }
        }
        s
    }

    pub fn json(&self) -> serde_json::Value {
        let rows: Vec<serde_json::Value> = self
            .rows
            .iter()
            .flat_map(|(k, methods)| {
                methods.iter().map(move |m| {
                    let [a, b, c] = m.metrics(&self.models, None);
                    let per: serde_json::Map<String, serde_json::Value> = self
                        .objects
                        .iter()
                        .map(|o| {
                            let [x, y, z] = m.metrics(&self.models, Some(*o));
                            (
                                o.to_string(),
                                json!({"adds_auc": x, "add_s_auc": y, "add_s_below_2cm": z,
                                "instances": m.per_object.get(o).map_or(0, Vec::len)}),
                            )
                        })
                        .collect();
                    json!({"views": k, "method": m.name, "adds_auc": a, "add_s_auc": b, "add_s_below_2cm": c,
                        "per_object": per})
                })
            })
            .collect();
        json!({"weights": self.weights, "baseline_weights": self.baseline_weights, "scenes": self.scenes, "rows": rows})
    }
}
