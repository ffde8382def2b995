//! SyMFM6D as bench cases: a training step and forward passes of the tiny
//! config on a symmovcam scene rendered in memory, and the paper config's
//! forward pass on one view (`percept bench --filter symfm6d --profile` for
//! every dispatch's time).

use super::{Case, model_case};
use crate::Result;
use crate::data::rgbd_scene::Preset;
use crate::data::ycb_objects::ALL_OBJECTS;
use crate::models::mv6d::sample::synthetic_scene;
use crate::models::symfm6d::Config;
use crate::models::symfm6d::graph::{self, Purpose};
use crate::models::symfm6d::sample::{batch_inputs, build_sample, slots_for};
use crate::tensor::Tensor;

pub fn cases() -> Result<Vec<Case>> {
    let mut v = Vec::new();
    for (size, views, train) in [("tiny", 3, true), ("tiny", 1, false), ("tiny", 3, false), ("paper", 1, false)] {
        let cfg = Config::new(size, ALL_OBJECTS.collect())?;
        let (scene, models) = synthetic_scene(Preset::SymMovCam, 7, 0, cfg.width, cfg.height)?;
        let list: Vec<usize> = (0..views).collect();
        let slots = if train { slots_for(&models, true) } else { 1 };
        let s = build_sample(&cfg, &scene, &list, &models, 1, false, slots, train)?;
        let purpose = if train { Purpose::Train } else { Purpose::Infer };
        let mut built = graph::build(&cfg, 1, views, slots, purpose)?;
        let mut feed = batch_inputs(&cfg, &[&s], train)?;
        if train {
            feed.push((crate::train::optimizer::LR_INPUT.to_string(), Tensor::from_f32([1], vec![0.0])?));
        }
        let what = if train { "training step" } else { "forward" };
        let params = std::mem::take(&mut built.init);
        v.push(model_case(
            &format!("symfm6d {size}: {what}, {views} views x {} points", cfg.points_per_view),
            built.graph,
            feed,
            params,
        )?);
    }
    Ok(v)
}

/// Tables 4.7 / 4.8's shape: the forward pass of SyMFM6D tiny next to MV6D
/// tiny's on one symmovcam scene rendered in memory (the same views, random
/// weights: the cost does not depend on them), wall clock per run, and how
/// much of SyMFM6D's GPU time its neighbour searches take.
pub struct ViewTimes {
    pub views: usize,
    pub points: usize,
    pub mv6d_seconds: f64,
    pub symfm6d_seconds: f64,
    /// knn and pixel_knn dispatches over all of SyMFM6D's (timestamp queries).
    pub symfm6d_search_share: f64,
}

pub fn view_times(device: &std::sync::Arc<crate::Device>, max_views: usize) -> Result<Vec<ViewTimes>> {
    use crate::graph::{GpuExecutor, Plan};
    use crate::models::mv6d;
    let cfg = Config::new("tiny", ALL_OBJECTS.collect())?;
    let mv_cfg = mv6d::Config::new("tiny", cfg.objects.clone())?;
    let (scene, models) = synthetic_scene(Preset::SymMovCam, 7, 0, cfg.width, cfg.height)?;
    // Wall clock per run over 3 runs after a warm-up run.
    let timed = |graph: &crate::graph::Graph, init: &[(String, Tensor)], feed: &[(String, Tensor)]| -> Result<_> {
        let plan = Plan::new(graph)?;
        let mut exe = GpuExecutor::new(device.clone(), &plan)?;
        crate::train::trainer::set_values(&mut exe, init)?;
        let feed: Vec<(&str, &Tensor)> = feed.iter().map(|(k, t)| (k.as_str(), t)).collect();
        exe.run(&feed)?;
        let runs = 3;
        let t0 = std::time::Instant::now();
        for _ in 0..runs {
            exe.run(&feed)?;
        }
        Ok((t0.elapsed().as_secs_f64() / runs as f64, exe.profile()?))
    };
    let mut out = Vec::new();
    for views in 1..=max_views.min(scene.views.len()) {
        let list: Vec<usize> = (0..views).collect();
        let s = build_sample(&cfg, &scene, &list, &models, 1, false, 1, false)?;
        let built = graph::build(&cfg, 1, views, 1, Purpose::Infer)?;
        let (symfm6d_seconds, profile) = timed(&built.graph, &built.init, &batch_inputs(&cfg, &[&s], false)?)?;
        let all: f64 = profile.iter().map(|t| t.seconds).sum();
        let search: f64 = profile.iter().filter(|t| matches!(t.op, "knn" | "pixel_knn")).map(|t| t.seconds).sum();
        let mv_built = mv6d::graph::build(&mv_cfg, views, mv6d::graph::Purpose::Infer)?;
        let mv_s = mv6d::sample::build_sample(&mv_cfg, &scene, &list, &models, 1, false)?;
        let (mv6d_seconds, _) = timed(&mv_built.graph, &mv_built.init, &mv6d::sample::inputs(&mv_cfg, &mv_s, false)?)?;
        out.push(ViewTimes {
            views,
            points: cfg.points_per_view * views,
            mv6d_seconds,
            symfm6d_seconds,
            symfm6d_search_share: search / all.max(1e-12),
        });
    }
    Ok(out)
}
