//! MV6D as bench cases: a training step and forward passes of the tiny
//! config on a fixcam scene rendered in memory, and the paper config's
//! forward pass (run `percept bench --filter mv6d --profile` for every
//! dispatch's time).

use super::{Case, model_case};
use crate::Result;
use crate::data::rgbd_scene::Preset;
use crate::data::ycb_objects::FIXCAM_OBJECTS;
use crate::models::mv6d::Config;
use crate::models::mv6d::graph::{self, Purpose};
use crate::models::mv6d::sample::{build_sample, inputs, synthetic_scene};
use crate::tensor::Tensor;

pub fn cases() -> Result<Vec<Case>> {
    let mut v = vec![super::single(
        "depth_normals 3 x 480 x 640",
        |g| {
            use crate::tensor::DType;
            let d = g.input("d", DType::F32, [3, 480, 640])?;
            let k = g.input("k", DType::F32, [3, 3, 3])?;
            let depth = crate::ops::testdata::uniform([3, 480, 640], 0.5, 1.5, 1860);
            let ks = Tensor::from_f32([3, 3, 3], [1066.8f32, 0.0, 313.0, 0.0, 1067.5, 241.3, 0.0, 0.0, 1.0].repeat(3))?;
            Ok((vec![("d".into(), depth), ("k".into(), ks)], g.depth_normals(d, k)?))
        },
        false,
    )?];
    // PSPNet's pyramid pooling on the paper config's deepest map (3 views of 512 x 30 x 40): the finest bin, and its
    // backward.
    v.push(super::single(
        "adaptive_avg_pool2d 3x512x30x40 -> 6x6",
        |g| {
            use crate::tensor::DType;
            let x = g.input("x", DType::F32, [3, 512, 30, 40])?;
            Ok((
                vec![("x".into(), crate::ops::testdata::normal([3, 512, 30, 40], 1870))],
                g.adaptive_avg_pool2d(x, 6, 6)?,
            ))
        },
        false,
    )?);
    v.push(super::single(
        "adaptive_avg_pool2d_backward 6x6 -> 3x512x30x40",
        |g| {
            use crate::ops::adaptive_pool::{AdaptiveAvgPool2d, AdaptiveAvgPoolBackward};
            use crate::tensor::DType;
            let x = g.input("x", DType::F32, [3, 512, 30, 40])?;
            let dy = g.input("dy", DType::F32, [3, 512, 6, 6])?;
            let feed = vec![
                ("x".into(), crate::ops::testdata::normal([3, 512, 30, 40], 1871)),
                ("dy".into(), crate::ops::testdata::normal([3, 512, 6, 6], 1872)),
            ];
            Ok((
                feed,
                g.apply1(
                    std::sync::Arc::new(AdaptiveAvgPoolBackward { pool: AdaptiveAvgPool2d { out: [6, 6] } }),
                    &[x, dy],
                )?,
            ))
        },
        false,
    )?);
    // The paper config on one view: with three, its 1792-channel fused features (38,400 points) exceed lavapipe's 128
    // MiB binding.
    for (size, views, train) in [("tiny", 3, true), ("tiny", 1, false), ("tiny", 3, false), ("paper", 1, false)] {
        let cfg = Config::new(size, FIXCAM_OBJECTS.to_vec())?;
        let (scene, models) = synthetic_scene(Preset::FixCam, 7, 0, cfg.width, cfg.height)?;
        let list: Vec<usize> = (0..views).collect();
        let s = build_sample(&cfg, &scene, &list, &models, 1, false)?;
        let purpose = if train { Purpose::Train } else { Purpose::Infer };
        let mut built = graph::build(&cfg, views, purpose)?;
        let mut feed = inputs(&cfg, &s, train)?;
        if train {
            feed.push((crate::train::optimizer::LR_INPUT.to_string(), Tensor::from_f32([1], vec![0.0])?));
        }
        let what = if train { "training step" } else { "forward" };
        let params = std::mem::take(&mut built.init);
        v.push(model_case(
            &format!("mv6d {size}: {what}, {views} views x {} points", cfg.points_per_view),
            built.graph,
            feed,
            params,
        )?);
    }
    Ok(v)
}

/// Table 4.7's shape: MV6D's network forward pass and pose stage per view
/// count (tiny config, a fixcam scene rendered in memory, random weights:
/// the cost does not depend on them; the pose stage runs on the ground-truth
/// votes so that every object gets a pose), wall-clock per run.
pub struct StageReport {
    pub views: usize,
    pub points: usize,
    /// GPU time of the network's stages (timestamp queries).
    pub stages: Vec<(&'static str, f64)>,
    pub network_seconds: f64,
    pub pose_seconds: f64,
    pub objects: usize,
    pub parameters: usize,
}

pub fn stage_reports(device: &std::sync::Arc<crate::Device>) -> Result<Vec<StageReport>> {
    use crate::graph::{GpuExecutor, Plan};
    use crate::models::mv6d::pose::{PointVotes, PoseStage};
    let cfg = Config::new("tiny", FIXCAM_OBJECTS.to_vec())?;
    let (scene, models) = synthetic_scene(Preset::FixCam, 7, 0, cfg.width, cfg.height)?;
    let mut out = Vec::new();
    for views in 1..=3 {
        let built = graph::build(&cfg, views, Purpose::Infer)?;
        let plan = Plan::new(&built.graph)?;
        let mut exe = GpuExecutor::new(device.clone(), &plan)?;
        crate::train::trainer::set_values(&mut exe, &built.init)?;
        let list: Vec<usize> = (0..views).collect();
        let s = build_sample(&cfg, &scene, &list, &models, 1, false)?;
        let feed_t = inputs(&cfg, &s, false)?;
        let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(k, t)| (k.as_str(), t)).collect();
        exe.run(&feed)?;
        let runs = 3;
        let t0 = std::time::Instant::now();
        for _ in 0..runs {
            exe.run(&feed)?;
        }
        let network_seconds = t0.elapsed().as_secs_f64() / runs as f64;
        let mut stages: Vec<(&'static str, f64)> = built.stages.iter().map(|(_, s)| (*s, 0.0)).collect();
        for t in exe.profile()? {
            let node = plan.origin(plan.gpu_schedule()[t.step]).0;
            let stage = built
                .stages
                .iter()
                .rev()
                .find(|(start, _)| *start <= node)
                .map(|(_, s)| *s)
                .unwrap_or("geometric branch");
            if let Some(e) = stages.iter_mut().find(|(s, _)| *s == stage) {
                e.1 += t.seconds;
            }
        }
        let votes = PointVotes {
            xyz: s.xyz.clone(),
            kp_offsets: s.kp_target.clone(),
            ctr_offsets: s.ctr_target.clone(),
            class: s.label.clone(),
        };
        let mut stage = PoseStage::new(Some(device.clone()));
        let objects = stage.run(&votes, &cfg.objects, &models)?.len();
        let t1 = std::time::Instant::now();
        for _ in 0..runs {
            stage.run(&votes, &cfg.objects, &models)?;
        }
        let pose_seconds = t1.elapsed().as_secs_f64() / runs as f64;
        out.push(StageReport {
            views,
            points: s.pixel.len(),
            stages,
            network_seconds,
            pose_seconds,
            objects,
            parameters: built.parameters,
        });
    }
    Ok(out)
}
