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
