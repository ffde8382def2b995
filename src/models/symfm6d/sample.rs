//! SyMFM6D's inputs: MV6D's sample of a scene (`mv6d::sample::build_sample`:
//! points of every view in the reference frame with RGB, normal, pixel and
//! targets) with three additions:
//! - the points in a random order (fixed per draw), because RandLA-Net's
//!   random sampling keeps a prefix of the cloud (`graph`);
//! - an XYZ map per view [3, H, W]: every pixel's point in the reference
//!   frame, NaN where the depth has none (the fusion's pixel coordinates);
//! - per object point its keypoint offsets under every symmetry S of its
//!   object (`ObjectModel::symmetries`, identity first): the target of the
//!   equivalent pose P S is P(S k) - q, and its instance, for eq. 4.5.

use super::graph::INSTANCES_PER_SCENE;
use super::{Config, KEYPOINTS};
use crate::models::mv6d::job::Batcher;
use crate::models::mv6d::sample::{self as mv6d_sample, LoadedScene, ObjectModel, Sample, unproject};
use crate::rng::RngStream;
use crate::tensor::Tensor;
use crate::{Error, Result};
use std::collections::BTreeMap;

const SHUFFLE_STREAM: u32 = 0x5f36;

/// A SyMFM6D sample.
#[derive(Clone, Debug)]
pub struct SymSample {
    /// MV6D's sample with its points shuffled.
    pub base: Sample,
    /// [V, 3, H, W] in the reference frame, NaN without depth.
    pub maps: Vec<f32>,
    /// [N, slots, KEYPOINTS, 3]: keypoint offsets under each symmetry slot (unused slots repeat slot 0).
    pub kp_sym: Vec<f32>,
    /// [N]: the point's instance (an index into `base.gt`), u32::MAX on background.
    pub instance: Vec<u32>,
    /// Valid symmetry slots of each instance of `base.gt` (1 when the loss ignores symmetries).
    pub symmetries: Vec<u32>,
    pub slots: usize,
}

/// The symmetry slots a training graph needs for these models: the largest symmetry set.
pub fn slots_for(models: &BTreeMap<u32, ObjectModel>, symmetric_loss: bool) -> usize {
    if !symmetric_loss {
        return 1;
    }
    models.values().map(|m| m.symmetries.len()).max().unwrap_or(1).max(1)
}

/// A permutation of 0..n fixed by the draw and the scene.
fn shuffle(n: usize, draw: u64, scene: u32) -> Vec<usize> {
    let rng = RngStream { seed: draw, stream: SHUFFLE_STREAM, offset: scene as u64 };
    let mut keyed: Vec<(u32, usize)> = (0..n).map(|i| (rng.word(i as u64), i)).collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

fn permute_rows<T: Copy>(v: &[T], order: &[usize], width: usize) -> Vec<T> {
    order.iter().flat_map(|&i| v[i * width..(i + 1) * width].iter().copied()).collect()
}

/// The XYZ maps of `views` in the first view's frame.
fn xyz_maps(scene: &LoadedScene, views: &[usize]) -> Vec<f32> {
    let ref_w2c = scene.views[views[0]].w2c;
    let mut out = Vec::new();
    for &vi in views {
        let v = &scene.views[vi];
        let to_ref = ref_w2c.after(&v.w2c.inverse());
        let hw = v.width * v.height;
        let mut map = vec![f32::NAN; 3 * hw];
        for p in 0..hw {
            if let Some(local) = unproject(v, p % v.width, p / v.width) {
                let q = to_ref.r * local + to_ref.t;
                for ch in 0..3 {
                    map[ch * hw + p] = q[ch];
                }
            }
        }
        out.extend(map);
    }
    out
}

/// The sample of `scene` seen by `views`; `slots` symmetry slots per point,
/// `symmetric_loss` false gives every instance the identity alone.
#[allow(clippy::too_many_arguments)]
pub fn build_sample(
    cfg: &Config,
    scene: &LoadedScene,
    views: &[usize],
    models: &BTreeMap<u32, ObjectModel>,
    draw: u64,
    augment: bool,
    slots: usize,
    symmetric_loss: bool,
) -> Result<SymSample> {
    let s = mv6d_sample::build_sample(&cfg.sampling(), scene, views, models, draw, augment)?;
    let n = s.pixel.len();
    let order = shuffle(n, draw, scene.id);
    let mut feats = vec![0.0; s.feats.len()];
    for ch in 0..6 {
        for (j, &i) in order.iter().enumerate() {
            feats[ch * n + j] = s.feats[ch * n + i];
        }
    }
    let base = Sample {
        views: s.views.clone(),
        xyz: permute_rows(&s.xyz, &order, 3),
        feats,
        pixel: permute_rows(&s.pixel, &order, 1),
        images: s.images,
        label: permute_rows(&s.label, &order, 1),
        kp_target: permute_rows(&s.kp_target, &order, KEYPOINTS * 3),
        ctr_target: permute_rows(&s.ctr_target, &order, 3),
        obj_weight: permute_rows(&s.obj_weight, &order, 1),
        gt: s.gt,
    };
    if base.gt.len() > INSTANCES_PER_SCENE {
        return Err(Error::Invalid(format!(
            "scene {}: {} objects, more than the {INSTANCES_PER_SCENE} instances a SyMFM6D step takes",
            scene.id,
            base.gt.len()
        )));
    }
    // Per instance: the symmetry count and each slot's keypoint shift P.r (S k - k).
    let mut symmetries = Vec::with_capacity(base.gt.len());
    let mut shifts: Vec<Vec<[f32; KEYPOINTS * 3]>> = Vec::with_capacity(base.gt.len());
    for (id, pose) in &base.gt {
        let model = models.get(id).ok_or_else(|| Error::Invalid(format!("no model for object {id}")))?;
        let set = if symmetric_loss { &model.symmetries[..] } else { &model.symmetries[..1] };
        if set.len() > slots {
            return Err(Error::Invalid(format!(
                "object {id} has {} symmetries, more than the graph's {slots} slots",
                set.len()
            )));
        }
        symmetries.push(set.len() as u32);
        let mut per_slot = Vec::with_capacity(slots);
        for slot in 0..slots {
            let sym = &set[if slot < set.len() { slot } else { 0 }];
            let mut shift = [0.0f32; KEYPOINTS * 3];
            for (j, kp) in model.keypoints.iter().enumerate() {
                let moved = pose.r * (sym.r * *kp + sym.t - *kp);
                shift[j * 3..j * 3 + 3].copy_from_slice(&moved.to_array());
            }
            per_slot.push(shift);
        }
        shifts.push(per_slot);
    }
    let mut instance = Vec::with_capacity(n);
    let mut kp_sym = Vec::with_capacity(n * slots * KEYPOINTS * 3);
    for i in 0..n {
        let target = &base.kp_target[i * KEYPOINTS * 3..(i + 1) * KEYPOINTS * 3];
        let label = base.label[i] as usize;
        let k = (label > 0).then(|| base.gt.iter().position(|(id, _)| cfg.objects[label - 1] == *id)).flatten();
        match k {
            Some(k) => {
                instance.push(k as u32);
                for shift in &shifts[k] {
                    kp_sym.extend(target.iter().zip(shift).map(|(t, d)| t + d));
                }
            }
            None => {
                instance.push(u32::MAX);
                for _ in 0..slots {
                    kp_sym.extend_from_slice(target);
                }
            }
        }
    }
    Ok(SymSample { base, maps: xyz_maps(scene, views), kp_sym, instance, symmetries, slots })
}

/// The inputs of a batch graph (`graph::build`): MV6D's, plus the XYZ maps
/// and, for training, the symmetric targets with each scene's instances in
/// slots `b INSTANCES_PER_SCENE ..` of the batch.
pub fn batch_inputs(cfg: &Config, samples: &[&SymSample], training: bool) -> Result<Vec<(String, Tensor)>> {
    let bases: Vec<&Sample> = samples.iter().map(|s| &s.base).collect();
    let mut out: Vec<(String, Tensor)> = mv6d_sample::batch_inputs(&cfg.sampling(), &bases, training)?
        .into_iter()
        .filter(|(name, _)| name != "kp_target")
        .collect();
    let b = samples.len();
    let v = samples[0].base.views.len();
    let maps = samples.iter().flat_map(|s| s.maps.iter().copied()).collect();
    out.push(("maps".into(), Tensor::from_f32([b * v, 3, cfg.height, cfg.width], maps)?));
    if training {
        let slots = samples[0].slots;
        let n: usize = samples.iter().map(|s| s.instance.len()).sum();
        let kp = samples.iter().flat_map(|s| s.kp_sym.iter().copied()).collect();
        out.push(("kp_sym".into(), Tensor::from_f32([n, slots, KEYPOINTS, 3], kp)?));
        let instance = samples
            .iter()
            .enumerate()
            .flat_map(|(si, s)| {
                s.instance.iter().map(move |&k| if k == u32::MAX { k } else { k + (si * INSTANCES_PER_SCENE) as u32 })
            })
            .collect();
        out.push(("instance".into(), Tensor::from_u32([n], instance)?));
        let mut counts = vec![0u32; b * INSTANCES_PER_SCENE];
        let mut present = vec![0.0f32; b * INSTANCES_PER_SCENE];
        for (si, s) in samples.iter().enumerate() {
            for (k, &c) in s.symmetries.iter().enumerate() {
                counts[si * INSTANCES_PER_SCENE + k] = c;
                present[si * INSTANCES_PER_SCENE + k] = 1.0;
            }
        }
        out.push(("symmetries".into(), Tensor::from_u32([b * INSTANCES_PER_SCENE], counts)?));
        out.push(("instance_weight".into(), Tensor::from_f32([b * INSTANCES_PER_SCENE], present)?));
    }
    Ok(out)
}

/// SyMFM6D's training inputs for `mv6d::job::SampleStream`.
pub struct SymBatcher {
    pub cfg: Config,
    pub slots: usize,
    pub symmetric_loss: bool,
}

impl Batcher for SymBatcher {
    fn batch(
        &self,
        picks: &[(&LoadedScene, &[usize], u64)],
        models: &BTreeMap<u32, ObjectModel>,
        augment: bool,
    ) -> Result<Vec<(String, Tensor)>> {
        let mut samples = Vec::with_capacity(picks.len());
        for &(scene, views, draw) in picks {
            samples.push(build_sample(
                &self.cfg,
                scene,
                views,
                models,
                draw,
                augment,
                self.slots,
                self.symmetric_loss,
            )?);
        }
        batch_inputs(&self.cfg, &samples.iter().collect::<Vec<_>>(), true)
    }
}
