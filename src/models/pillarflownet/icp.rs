//! The rigid ego-motion baseline: point-to-point ICP from the first sweep to
//! the second, built from the engine's `knn` (nearest neighbour in the second
//! sweep) and `kabsch` (weighted least-squares rigid fit) ops, one graph each.
//! Every point then gets the flow R p + t - p: right for the static world,
//! blind to anything that moves on its own.
//!
//! Ground returns are dropped first (within 0.3 m of the ground plane below
//! the sensor): their rings travel with the sensor and would pin the fit to
//! zero motion. Pairs farther apart than a radius that shrinks from 2 m to
//! 0.3 m over the iterations get weight 0.

use crate::data::lidar_sim::SENSOR_HEIGHT;
use crate::graph::{AnyExecutor, Executor, Graph, Plan};
use crate::rng::RngStream;
use crate::tensor::{DType, Tensor};
use crate::{Device, Result};
use std::sync::Arc;

pub const ITERATIONS: usize = 20;
/// Source points (a fixed Philox subset of the non-ground points).
pub const SOURCE_POINTS: usize = 8192;
const GROUND_MARGIN: f32 = 0.3;
const RADIUS_START: f32 = 2.0;
const RADIUS_END: f32 = 0.3;

pub struct Icp {
    knn: AnyExecutor,
    fit: AnyExecutor,
    /// Target points the knn graph takes (padded with a count).
    capacity: usize,
}

fn not_ground(p: &[f32; 4]) -> bool {
    p[2] > -SENSOR_HEIGHT + GROUND_MARGIN
}

impl Icp {
    pub fn new(capacity: usize, device: Option<&Arc<Device>>) -> Result<Icp> {
        let mut g = Graph::new();
        let src = g.input("src", DType::F32, [1, SOURCE_POINTS, 3])?;
        let dst = g.input("dst", DType::F32, [1, capacity, 3])?;
        let count = g.input("count", DType::U32, [1])?;
        let (idx, d2) = g.knn(src, dst, Some(count), 1)?;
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
        Ok(Icp { knn, fit, capacity })
    }

    /// (R row-major, t) taking first-sweep coordinates to second-sweep ones.
    pub fn align(&mut self, sweep0: &[[f32; 4]], sweep1: &[[f32; 4]]) -> Result<([f64; 9], [f64; 3])> {
        let src_all: Vec<[f32; 3]> = sweep0.iter().filter(|p| not_ground(p)).map(|p| [p[0], p[1], p[2]]).collect();
        let mut dst: Vec<[f32; 3]> = sweep1.iter().filter(|p| not_ground(p)).map(|p| [p[0], p[1], p[2]]).collect();
        let mut rot = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let mut tr = [0.0; 3];
        if src_all.is_empty() || dst.is_empty() {
            return Ok((rot, tr));
        }
        // A fixed subset of the source (with repeats when there are fewer points).
        let rng = RngStream::new(0x1c9, 0);
        let mut keys: Vec<(u32, usize)> = (0..src_all.len()).map(|i| (rng.word(i as u64), i)).collect();
        keys.sort_unstable();
        let src: Vec<[f32; 3]> = (0..SOURCE_POINTS).map(|k| src_all[keys[k % keys.len()].1]).collect();
        dst.truncate(self.capacity);
        let count = dst.len();
        let mut dst_rows: Vec<f32> = dst.iter().flatten().copied().collect();
        dst_rows.resize(self.capacity * 3, 0.0);
        let dst_t = Tensor::from_f32([1, self.capacity, 3], dst_rows)?;
        let count_t = Tensor::from_u32([1], vec![count as u32])?;
        for it in 0..ITERATIONS {
            let radius = RADIUS_START + (RADIUS_END - RADIUS_START) * it as f32 / (ITERATIONS - 1) as f32;
            let moved: Vec<[f32; 3]> = src.iter().map(|p| apply(&rot, &tr, p)).collect();
            let src_t = Tensor::from_f32([1, SOURCE_POINTS, 3], moved.iter().flatten().copied().collect())?;
            let out = self.knn.run(&[("src", &src_t), ("dst", &dst_t), ("count", &count_t)])?;
            let (idx, d2) = (out.get("idx")?.as_u32()?.to_vec(), out.get("d2")?.as_f32()?.to_vec());
            let matched: Vec<f32> = idx.iter().flat_map(|&i| dst[(i as usize).min(count - 1)]).collect();
            let w: Vec<f32> = d2.iter().map(|&d| if d < radius * radius { 1.0 } else { 0.0 }).collect();
            if w.iter().sum::<f32>() < 3.0 {
                break;
            }
            // Fit the increment from the moved source, then compose it onto the estimate.
            let out = self.fit.run(&[
                ("src", &src_t),
                ("dst", &Tensor::from_f32([1, SOURCE_POINTS, 3], matched)?),
                ("w", &Tensor::from_f32([1, SOURCE_POINTS], w)?),
            ])?;
            let (r, t) = (out.get("r")?.as_f32()?, out.get("t")?.as_f32()?);
            let r: [f64; 9] = std::array::from_fn(|k| r[k] as f64);
            let mut nr = [0.0; 9];
            for i in 0..3 {
                for j in 0..3 {
                    nr[3 * i + j] = (0..3).map(|k| r[3 * i + k] * rot[3 * k + j]).sum();
                }
            }
            let nt: [f64; 3] = std::array::from_fn(|i| (0..3).map(|k| r[3 * i + k] * tr[k]).sum::<f64>() + t[i] as f64);
            rot = nr;
            tr = nt;
        }
        Ok((rot, tr))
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
