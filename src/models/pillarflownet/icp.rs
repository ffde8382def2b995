//! The rigid ego-motion baseline: point-to-point ICP from the first sweep to
//! the second, built from the engine's `knn` (nearest neighbour in the second
//! sweep) and `kabsch` (weighted least-squares rigid fit) ops, one graph each.
//! Every point then gets the flow R p + t - p: right for the static world,
//! blind to anything that moves on its own.
//!
//! Ground returns are dropped first (within 0.3 m of the ground plane below
//! the sensor): their rings travel with the sensor and would pin the fit to
//! zero motion. Pairs farther apart than a radius that shrinks from 1.5 m to
//! 0.2 m over 20 iterations get weight 0.
//!
//! Known weakness, measured on the simulated streets: a facade parallel to
//! the motion is hit by each laser at the same point in the sensor's frame in
//! both sweeps, so at zero motion more points find a neighbour within 5 cm
//! than at the true motion (435 against 175 of 885 in the first test pair)
//! and point-to-point ICP stalls short of the forward motion. Point-to-plane
//! ICP would not see this; it is not what this baseline is.

use crate::data::lidar_sim::SENSOR_HEIGHT;
use crate::graph::{AnyExecutor, Executor, Graph, Plan};
use crate::rng::RngStream;
use crate::tensor::{DType, Tensor};
use crate::{Device, Result};
use std::sync::Arc;

pub const ITERATIONS: usize = 20;
/// Source and target points: fixed Philox subsets of the non-ground points.
pub const SOURCE_POINTS: usize = 1024;
pub const TARGET_POINTS: usize = 16384;
const GROUND_MARGIN: f32 = 0.3;
const RADIUS_START: f32 = 1.5;
const RADIUS_END: f32 = 0.2;

/// A rigid transform: R row-major and t.
pub type Pose = ([f64; 9], [f64; 3]);

pub struct Icp {
    knn: AnyExecutor,
    fit: AnyExecutor,
}

/// A fixed Philox subset of `n` of the points (with repeats when there are fewer).
fn subset(points: &[[f32; 3]], n: usize, stream: u32) -> Vec<[f32; 3]> {
    let rng = RngStream::new(0x1c9, stream);
    let mut keys: Vec<(u32, usize)> = (0..points.len()).map(|i| (rng.word(i as u64), i)).collect();
    keys.sort_unstable();
    (0..n).map(|k| points[keys[k % keys.len()].1]).collect()
}

fn not_ground(p: &[f32; 4]) -> bool {
    p[2] > -SENSOR_HEIGHT + GROUND_MARGIN
}

impl Icp {
    pub fn new(device: Option<&Arc<Device>>) -> Result<Icp> {
        let mut g = Graph::new();
        let src = g.input("src", DType::F32, [1, SOURCE_POINTS, 3])?;
        let dst = g.input("dst", DType::F32, [1, TARGET_POINTS, 3])?;
        let (idx, d2) = g.knn(src, dst, None, 1)?;
        g.output("idx", idx)?;
        g.output("d2", d2)?;
        let knn = AnyExecutor::new(device, &Plan::new(&g)?)?;
        let mut g = Graph::new();
        let a = g.input("src", DType::F32, [1, SOURCE_POINTS, 3])?;
        let b = g.input("dst", DType::F32, [1, SOURCE_POINTS, 3])?;
        let w = g.input("w", DType::F32, [1, SOURCE_POINTS])?;
        let (r, t, _) = g.kabsch(a, b, Some(w))?;
        g.output("r", r)?;
        g.output("t", t)?;
        let fit = AnyExecutor::new(device, &Plan::new(&g)?)?;
        Ok(Icp { knn, fit })
    }

    /// (R row-major, t) taking first-sweep coordinates to second-sweep ones.
    pub fn align(&mut self, sweep0: &[[f32; 4]], sweep1: &[[f32; 4]]) -> Result<Pose> {
        let src_all: Vec<[f32; 3]> = sweep0.iter().filter(|p| not_ground(p)).map(|p| [p[0], p[1], p[2]]).collect();
        let dst_all: Vec<[f32; 3]> = sweep1.iter().filter(|p| not_ground(p)).map(|p| [p[0], p[1], p[2]]).collect();
        let identity: Pose = ([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [0.0; 3]);
        if src_all.is_empty() || dst_all.is_empty() {
            return Ok(identity);
        }
        let src = subset(&src_all, SOURCE_POINTS, 0);
        let dst = subset(&dst_all, TARGET_POINTS, 1);
        let dst_t = Tensor::from_f32([1, TARGET_POINTS, 3], dst.iter().flatten().copied().collect())?;
        Ok(self.iterate(&src, &dst, &dst_t, identity, ITERATIONS, [RADIUS_START, RADIUS_END])?.0)
    }

    /// `iterations` ICP steps from `start`, the pair radius going linearly
    /// from radius[0] to radius[1]; returns the pose and the final pairs within the radius.
    fn iterate(
        &mut self,
        src: &[[f32; 3]],
        dst: &[[f32; 3]],
        dst_t: &Tensor,
        start: Pose,
        iterations: usize,
        radius: [f32; 2],
    ) -> Result<(Pose, usize)> {
        let (mut rot, mut tr) = start;
        let mut inliers = 0;
        for it in 0..iterations {
            let r = radius[0] + (radius[1] - radius[0]) * it as f32 / (iterations.max(2) - 1) as f32;
            let moved: Vec<[f32; 3]> = src.iter().map(|p| apply(&rot, &tr, p)).collect();
            let src_t = Tensor::from_f32([1, SOURCE_POINTS, 3], moved.iter().flatten().copied().collect())?;
            let out = self.knn.run(&[("src", &src_t), ("dst", dst_t)])?;
            let (idx, d2) = (out.get("idx")?.as_u32()?.to_vec(), out.get("d2")?.as_f32()?.to_vec());
            let matched: Vec<f32> = idx.iter().flat_map(|&i| dst[(i as usize).min(TARGET_POINTS - 1)]).collect();
            let w: Vec<f32> = d2.iter().map(|&d| if d < r * r { 1.0 } else { 0.0 }).collect();
            inliers = w.iter().filter(|v| **v > 0.0).count();
            if inliers < 3 {
                break;
            }
            // Fit the increment from the moved source, then compose it onto the estimate.
            let out = self.fit.run(&[
                ("src", &src_t),
                ("dst", &Tensor::from_f32([1, SOURCE_POINTS, 3], matched)?),
                ("w", &Tensor::from_f32([1, SOURCE_POINTS], w)?),
            ])?;
            let (dr, dt) = (out.get("r")?.as_f32()?, out.get("t")?.as_f32()?);
            let dr: [f64; 9] = std::array::from_fn(|k| dr[k] as f64);
            let mut nr = [0.0; 9];
            for i in 0..3 {
                for j in 0..3 {
                    nr[3 * i + j] = (0..3).map(|k| dr[3 * i + k] * rot[3 * k + j]).sum();
                }
            }
            tr = std::array::from_fn(|i| (0..3).map(|k| dr[3 * i + k] * tr[k]).sum::<f64>() + dt[i] as f64);
            rot = nr;
        }
        Ok(((rot, tr), inliers))
    }

    /// The rigid flow of every first-sweep point.
    pub fn flow(&mut self, sweep0: &[[f32; 4]], sweep1: &[[f32; 4]]) -> Result<Vec<[f32; 3]>> {
        let (r, t) = self.align(sweep0, sweep1)?;
        Ok(sweep0
            .iter()
            .map(|p| {
                let q = apply(&r, &t, &[p[0], p[1], p[2]]);
                [q[0] - p[0], q[1] - p[1], q[2] - p[2]]
            })
            .collect())
    }
}

fn apply(r: &[f64; 9], t: &[f64; 3], p: &[f32; 3]) -> [f32; 3] {
    std::array::from_fn(|i| ((0..3).map(|k| r[3 * i + k] * p[k] as f64).sum::<f64>() + t[i]) as f32)
}
