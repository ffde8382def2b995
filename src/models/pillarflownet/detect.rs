//! Running a trained PillarFlowNet on a frame pair: the inference graph on an
//! executor, with the detections read back (NMS survivors above a score
//! threshold) and the per-point flow, plus stage timings for `percept bench`
//! style reports.

use super::Config;
use super::frames::{FramePair, network_inputs};
use super::graph::{self, Built, Purpose};
use crate::data::kitti::Box7;
use crate::graph::{AnyExecutor, Executor, Plan};
use crate::tensor::Tensor;
use crate::train::Checkpoint;
use crate::train::trainer::load_for_inference;
use crate::{Device, Result};
use std::path::Path;
use std::sync::Arc;

/// Detections below this score are dropped (OpenPCDet's default for AP).
pub const SCORE_THRESHOLD: f32 = 0.1;

#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub bbox: Box7,
    pub score: f32,
}

/// What the network says about a pair.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Prediction {
    pub detections: Vec<Detection>,
    /// One vector per point of the first sweep (empty in detection-only mode).
    pub flow: Vec<[f32; 3]>,
}

pub struct Detector {
    pub cfg: Config,
    pub exe: AnyExecutor,
}

impl Detector {
    pub fn new(cfg: &Config, device: Option<&Arc<Device>>) -> Result<Detector> {
        let Built { graph, .. } = graph::build(cfg, Purpose::Infer)?;
        let plan = Plan::new(&graph)?;
        let exe = AnyExecutor::new(device, &plan)?;
        Ok(Detector { cfg: cfg.clone(), exe })
    }

    /// A detector with a checkpoint's weights (config and mode from its metadata);
    /// training-only tensors (the loss's sigmas, optimizer state) are ignored.
    pub fn load(path: &Path, device: Option<&Arc<Device>>) -> Result<Detector> {
        let ck = Checkpoint::load(path)?;
        let cfg = Config::from_metadata(&ck.metadata, path)?;
        let mut d = Detector::new(&cfg, device)?;
        load_for_inference(&mut d.exe, &ck, true).map_err(|e| crate::Error::file(path, e.to_string()))?;
        Ok(d)
    }

    /// Runs a cropped, limited pair.
    pub fn predict(&mut self, pair: &FramePair) -> Result<Prediction> {
        let inputs = network_inputs(&self.cfg, pair)?;
        let feed: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let out = self.exe.run(&feed)?;
        let mut p = Prediction::default();
        if self.cfg.mode.flows() {
            let f = out.get("flow")?.as_f32()?;
            p.flow = (0..pair.points0.len()).map(|i| [f[3 * i], f[3 * i + 1], f[3 * i + 2]]).collect();
        }
        if self.cfg.mode.detects() {
            let boxes = out.get("top_boxes")?.as_f32()?;
            let scores = out.get("top_scores")?.as_f32()?;
            let keep = out.get("keep")?.as_u32()?;
            let count = out.get("count")?.as_u32()?[0] as usize;
            for &k in &keep[..count.min(keep.len())] {
                let (k, score) = (k as usize, scores[k as usize]);
                if score >= SCORE_THRESHOLD {
                    let b: Box7 = std::array::from_fn(|j| boxes[7 * k + j]);
                    p.detections.push(Detection { bbox: b, score });
                }
            }
        }
        Ok(p)
    }
}
