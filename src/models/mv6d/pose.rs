//! The pose stage of sec. 4.4.2 as one graph, batched over the objects of a
//! scene and their keypoints:
//!
//! 1. per class present, mean shift of the centre votes (point + predicted
//!    centre offset) of the points segmented as that class;
//! 2. the segmentation refined by the distance to that centre: the votes
//!    within the bandwidth of the winning mode (mean shift's inliers) stay;
//! 3. mean shift of each keypoint's votes over the kept points;
//! 4. `kabsch` (eq. 4.2) of the model's 8 keypoints and centre against the
//!    9 voted points: R, t per object.
//!
//! The graph is built per object count (`PoseStage` keeps one plan each).

use super::KEYPOINTS;
use super::sample::ObjectModel;
use crate::data::rgbd_scene::Rigid;
use crate::graph::{AnyExecutor, Executor, Graph, Plan};
use crate::ops::geometry::MeanShift;
use crate::tensor::{DType, Tensor};
use crate::{Device, Result};
use glam::{Mat3, Vec3};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Mean-shift bandwidth (m) of the centre and keypoint votes.
pub const BANDWIDTH: f32 = 0.04;
pub const MAX_ITER: usize = 100;
/// A class needs this many points to get a pose.
pub const MIN_POINTS: usize = 8;
/// Pose-stage plans kept at once.
const MAX_PLANS: usize = 32;

/// One object's estimate in the reference camera's frame.
#[derive(Clone, Debug)]
pub struct Estimate {
    pub obj_id: u32,
    pub pose: Rigid,
    /// The 8 voted keypoints and the centre (reference frame), for late fusion.
    pub voted: Vec<Vec3>,
    /// The share of the class's points that stayed after the refinement.
    pub score: f32,
    pub points: usize,
}

/// The network's per-point outputs, read back.
pub struct PointVotes {
    /// [N, 3].
    pub xyz: Vec<f32>,
    /// [N, KEYPOINTS, 3] and [N, 3].
    pub kp_offsets: Vec<f32>,
    pub ctr_offsets: Vec<f32>,
    /// [N] class per point.
    pub class: Vec<u32>,
}

pub struct PoseStage {
    device: Option<Arc<Device>>,
    plans: BTreeMap<(usize, usize), AnyExecutor>,
}

fn pose_graph(objects: usize, n: usize) -> Result<Graph> {
    let mut g = Graph::new();
    let ctr = g.input("ctr_votes", DType::F32, [objects, n, 3])?;
    let mask = g.input("mask", DType::U32, [objects, n])?;
    let kps = g.input("kp_votes", DType::F32, [objects * KEYPOINTS, n, 3])?;
    let model = g.input("model_keypoints", DType::F32, [objects, KEYPOINTS + 1, 3])?;
    let ms = MeanShift { bandwidth: BANDWIDTH, max_iter: MAX_ITER, blurring: false };
    let (centre, inliers) = g.mean_shift(ctr, Some(mask), ms)?;
    let kept = g.reshape(inliers, &[objects as i64, 1, n as i64])?;
    let kept = g.expand(kept, &crate::tensor::Shape::new(vec![objects, KEYPOINTS, n]))?;
    let kept = g.reshape(kept, &[(objects * KEYPOINTS) as i64, n as i64])?;
    let (kp, _) = g.mean_shift(kps, Some(kept), ms)?;
    let kp = g.reshape(kp, &[objects as i64, KEYPOINTS as i64, 3])?;
    let c = g.reshape(centre, &[objects as i64, 1, 3])?;
    let voted = g.concat(&[kp, c], 1)?;
    let (r, t, _) = g.kabsch(model, voted, None)?;
    g.output("rotation", r)?;
    g.output("translation", t)?;
    g.output("voted", voted)?;
    g.output("inliers", inliers)?;
    Ok(g)
}

impl PoseStage {
    pub fn new(device: Option<Arc<Device>>) -> PoseStage {
        PoseStage { device, plans: BTreeMap::new() }
    }

    /// Poses of every class (object id `objects[class - 1]`) with enough points.
    pub fn run(
        &mut self,
        votes: &PointVotes,
        objects: &[u32],
        models: &BTreeMap<u32, ObjectModel>,
    ) -> Result<Vec<Estimate>> {
        let n = votes.class.len();
        let mut present: Vec<(usize, u32, usize)> = Vec::new();
        for (ci, &obj) in objects.iter().enumerate() {
            let count = votes.class.iter().filter(|&&c| c as usize == ci + 1).count();
            if count >= MIN_POINTS && models.contains_key(&obj) {
                present.push((ci + 1, obj, count));
            }
        }
        if present.is_empty() {
            return Ok(Vec::new());
        }
        // Each class's points gathered into its own row (padded, masked): mean
        // shift costs rows x width^2 per iteration, so rows of all N points
        // would cost (N / class size)^2 times more for the same answer.
        let m = present.len();
        let members: Vec<Vec<usize>> = present
            .iter()
            .map(|&(class, _, _)| (0..n).filter(|&i| votes.class[i] as usize == class).collect())
            .collect();
        let width = members.iter().map(Vec::len).max().unwrap_or(1).next_multiple_of(64);
        let (mut ctr, mut mask, mut kps, mut model) = (
            Vec::with_capacity(m * width * 3),
            Vec::with_capacity(m * width),
            Vec::with_capacity(m * KEYPOINTS * width * 3),
            Vec::new(),
        );
        let p = |i: usize| Vec3::new(votes.xyz[i * 3], votes.xyz[i * 3 + 1], votes.xyz[i * 3 + 2]);
        for (j, &(_, obj, _)) in present.iter().enumerate() {
            let idx = &members[j];
            for s in 0..width {
                match idx.get(s) {
                    Some(&i) => ctr.extend((p(i) + Vec3::from_slice(&votes.ctr_offsets[i * 3..i * 3 + 3])).to_array()),
                    None => ctr.extend([0.0; 3]),
                }
                mask.push((s < idx.len()) as u32);
            }
            for k in 0..KEYPOINTS {
                for s in 0..width {
                    match idx.get(s) {
                        Some(&i) => {
                            let o = (i * KEYPOINTS + k) * 3;
                            kps.extend((p(i) + Vec3::from_slice(&votes.kp_offsets[o..o + 3])).to_array());
                        }
                        None => kps.extend([0.0; 3]),
                    }
                }
            }
            let mdl = &models[&obj];
            for kp in mdl.keypoints.iter().chain(std::iter::once(&mdl.centre)) {
                model.extend(kp.to_array());
            }
        }
        let n = width;
        // Plans are kept per (objects, row width); a long evaluation meets many, so the cache is bounded.
        if self.plans.len() >= MAX_PLANS && !self.plans.contains_key(&(m, n)) {
            self.plans.clear();
        }
        let exe = match self.plans.entry((m, n)) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                let plan = Plan::new(&pose_graph(m, n)?)?;
                e.insert(AnyExecutor::new(self.device.as_ref(), &plan)?)
            }
        };
        let inputs = [
            ("ctr_votes", Tensor::from_f32([m, n, 3], ctr)?),
            ("mask", Tensor::from_u32([m, n], mask)?),
            ("kp_votes", Tensor::from_f32([m * KEYPOINTS, n, 3], kps)?),
            ("model_keypoints", Tensor::from_f32([m, KEYPOINTS + 1, 3], model)?),
        ];
        let feed: Vec<(&str, &Tensor)> = inputs.iter().map(|(k, t)| (*k, t)).collect();
        let out = exe.run(&feed)?;
        let (r, t, voted, inl) = (
            out.get("rotation")?.as_f32()?.to_vec(),
            out.get("translation")?.as_f32()?.to_vec(),
            out.get("voted")?.as_f32()?.to_vec(),
            out.get("inliers")?.as_u32()?.to_vec(),
        );
        Ok(present
            .iter()
            .enumerate()
            .map(|(j, &(_, obj, count))| {
                let rows = &r[j * 9..j * 9 + 9];
                let rot = Mat3::from_cols_array(&[
                    rows[0], rows[3], rows[6], rows[1], rows[4], rows[7], rows[2], rows[5], rows[8],
                ]);
                let kept = inl[j * n..(j + 1) * n].iter().filter(|&&x| x != 0).count();
                Estimate {
                    obj_id: obj,
                    pose: Rigid { r: rot, t: Vec3::from_slice(&t[j * 3..j * 3 + 3]) },
                    voted: (0..KEYPOINTS + 1)
                        .map(|k| Vec3::from_slice(&voted[(j * (KEYPOINTS + 1) + k) * 3..][..3]))
                        .collect(),
                    score: kept as f32 / count as f32,
                    points: count,
                }
            })
            .collect())
    }
}

/// Horn's fit of model keypoints to several views' voted keypoints at once (late fusion's refinement).
pub fn fit_all(model: &ObjectModel, voted: &[Vec<Vec3>]) -> Rigid {
    let src: Vec<[f64; 3]> = voted
        .iter()
        .flat_map(|_| {
            model.keypoints.iter().chain(std::iter::once(&model.centre)).map(|p| p.to_array().map(|x| x as f64))
        })
        .collect();
    let dst: Vec<[f64; 3]> = voted.iter().flat_map(|v| v.iter().map(|p| p.to_array().map(|x| x as f64))).collect();
    let (r, t, _) = crate::ops::geometry::horn_fit(&src, &dst, None);
    Rigid {
        r: Mat3::from_cols_array(&[r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]].map(|x| x as f32)),
        t: Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32),
    }
}
