//! Frame pairs for PillarFlowNet: two consecutive sweeps of a KITTI tracking
//! sequence with the first sweep's ground-truth flow (sec. 3.5.1), which of
//! its points are dynamic, and the vehicles to detect; cropped to the range
//! of sec. 3.5.2 and turned into graph inputs.

use super::graph::{CELLS0, FLOW_TARGET, FLOW_WEIGHT, GT_BOXES, POINTS0, POINTS1};
use super::{Config, DELTA_DYNAMIC, DELTA_STATIC, MAX_BOXES, MIN_BOX_POINTS, RANGE};
use crate::data::kitti::{Box7, KittiDir, Sequence, inside_box, scene_flow};
use crate::rng::RngStream;
use crate::tensor::Tensor;
use crate::{Error, Result};
use std::path::Path;

/// A labelled object of the first frame: its box there and in the second frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    pub track: i64,
    pub kind: String,
    pub box0: Box7,
    /// None when the track ends at the first frame.
    pub box1: Option<Box7>,
}

impl Object {
    pub fn is_vehicle(&self) -> bool {
        self.kind == "Car" || self.kind == "Van"
    }
}

/// Two sweeps (x, y, z, reflectance) with the first one's flow and dynamic flags.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePair {
    pub name: String,
    pub points0: Vec<[f32; 4]>,
    pub points1: Vec<[f32; 4]>,
    pub flow: Vec<[f32; 3]>,
    pub dynamic: Vec<bool>,
    pub objects: Vec<Object>,
}

impl FramePair {
    /// Keeps the points inside the crop (both sweeps).
    pub fn crop(&mut self) {
        let inside = |p: &[f32; 4]| (0..3).all(|a| p[a] >= RANGE[a] && p[a] < RANGE[a + 3]);
        let keep: Vec<bool> = self.points0.iter().map(inside).collect();
        self.retain0(&keep);
        self.points1.retain(inside);
    }

    /// Subsamples sweeps over `max` points to `max` (a fixed Philox subset, order kept).
    pub fn limit(&mut self, max: usize) {
        fn keep_mask(n: usize, max: usize, stream: u32) -> Option<Vec<bool>> {
            if n <= max {
                return None;
            }
            let rng = RngStream::new(0x11d4, stream);
            let mut keys: Vec<(u32, usize)> = (0..n).map(|i| (rng.word(i as u64), i)).collect();
            keys.sort_unstable();
            let mut mask = vec![false; n];
            for &(_, i) in &keys[..max] {
                mask[i] = true;
            }
            Some(mask)
        }
        if let Some(m) = keep_mask(self.points0.len(), max, 0) {
            self.retain0(&m);
        }
        if let Some(m) = keep_mask(self.points1.len(), max, 1) {
            retain_mask(&mut self.points1, &m);
        }
    }

    /// Keeps the first sweep's points (with their flow and flags) where `keep` is true.
    pub fn retain0(&mut self, keep: &[bool]) {
        retain_mask(&mut self.points0, keep);
        retain_mask(&mut self.flow, keep);
        retain_mask(&mut self.dynamic, keep);
    }

    /// Points of the first sweep inside a box.
    pub fn points_in(&self, b: &Box7) -> usize {
        self.points0.iter().filter(|p| inside_box(b, [p[0], p[1], p[2]])).count()
    }

    /// The vehicles to detect: in the crop, with at least MIN_BOX_POINTS points.
    /// The others (`hard`) neither count as misses nor make detections false.
    pub fn vehicles(&self) -> (Vec<Box7>, Vec<Box7>) {
        let (mut targets, mut hard) = (Vec::new(), Vec::new());
        for o in self.objects.iter().filter(|o| o.is_vehicle() && super::in_range(&o.box0)) {
            if self.points_in(&o.box0) >= MIN_BOX_POINTS { targets.push(o.box0) } else { hard.push(o.box0) }
        }
        (targets, hard)
    }
}

/// The first frame's objects with their boxes in the second frame (same track id).
fn objects_of(b0: &[(i64, String, Box7)], b1: &[(i64, String, Box7)]) -> Vec<Object> {
    b0.iter()
        .map(|(id, kind, b)| Object {
            track: *id,
            kind: kind.clone(),
            box0: *b,
            box1: b1.iter().find(|(j, _, _)| j == id).map(|(_, _, x)| *x),
        })
        .collect()
}

/// Keeps v[i] where keep[i] (rows past the mask are dropped).
pub fn retain_mask<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut k = keep.iter();
    v.retain(|_| *k.next().unwrap_or(&false));
}

/// The pairs of a KITTI tracking directory: (sequence, first frame) for every frame with a successor.
pub struct PairSet {
    pub dir: KittiDir,
    pub sequences: Vec<Sequence>,
    pub pairs: Vec<(usize, usize)>,
}

impl PairSet {
    pub fn open(path: &Path) -> Result<PairSet> {
        let dir = KittiDir::open(path)?;
        let sequences: Vec<Sequence> = dir.sequences()?.iter().map(|s| dir.load(s)).collect::<Result<_>>()?;
        let pairs: Vec<(usize, usize)> = sequences
            .iter()
            .enumerate()
            .flat_map(|(s, q)| (0..q.frames.saturating_sub(1)).map(move |f| (s, f)))
            .collect();
        if pairs.is_empty() {
            return Err(Error::file(path, "has no sequence with two or more sweeps"));
        }
        Ok(PairSet { dir, sequences, pairs })
    }

    /// Pair `i`, uncropped, with ground-truth flow.
    pub fn load(&self, i: usize) -> Result<FramePair> {
        let (s, f) = self.pairs[i];
        let seq = &self.sequences[s];
        let points0 = seq.sweep(f)?;
        let points1 = seq.sweep(f + 1)?;
        let (b0, b1) = (seq.boxes(f), seq.boxes(f + 1));
        let (flow, dynamic) = scene_flow(&points0, &b0, &b1, &seq.poses[f], &seq.poses[f + 1]);
        Ok(FramePair {
            name: format!("{}/{:06}", seq.name, f),
            points0,
            points1,
            flow,
            dynamic,
            objects: objects_of(&b0, &b1),
        })
    }
}

impl FramePair {
    /// A pair straight from the simulator, without the disk (benches, tests):
    /// frames f and f + 1 of simulated sequence `sequence` under `seed`.
    pub fn simulated(seed: u64, sequence: usize, f: usize) -> FramePair {
        use crate::data::lidar_sim;
        let scene = lidar_sim::scene(seed, sequence, f + 2);
        let labelled = |frame: usize| -> Vec<(i64, String, Box7)> {
            lidar_sim::boxes_at(&scene, frame)
                .into_iter()
                .zip(&scene.actors)
                .filter_map(|(b, a)| a.kind.label().map(|k| (a.track, k.to_string(), b)))
                .collect()
        };
        let (b0, b1) = (labelled(f), labelled(f + 1));
        let points0 = lidar_sim::sweep(&scene, f, seed, sequence);
        let points1 = lidar_sim::sweep(&scene, f + 1, seed, sequence);
        let (flow, dynamic) = scene_flow(&points0, &b0, &b1, &scene.ego_pose(f), &scene.ego_pose(f + 1));
        FramePair {
            name: format!("simulated {sequence}/{f}"),
            points0,
            points1,
            flow,
            dynamic,
            objects: objects_of(&b0, &b1),
        }
    }
}

/// Pads a sweep to `n` rows with NaN (out of every range: no pillar).
fn sweep_tensor(points: &[[f32; 4]], n: usize) -> Result<Tensor> {
    let mut v: Vec<f32> = points.iter().flatten().copied().collect();
    v.resize(n * 4, f32::NAN);
    Tensor::from_f32([n, 4], v)
}

/// The inputs the network needs for a cropped, limited pair.
pub fn network_inputs(cfg: &Config, pair: &FramePair) -> Result<Vec<(String, Tensor)>> {
    let n = cfg.max_points;
    let grid = cfg.grid();
    let mut cells: Vec<u32> = pair.points0.iter().map(|p| grid.cell(&p[..3]).unwrap_or(u32::MAX)).collect();
    cells.resize(n, u32::MAX);
    Ok(vec![
        (POINTS0.to_string(), sweep_tensor(&pair.points0, n)?),
        (POINTS1.to_string(), sweep_tensor(&pair.points1, n)?),
        (CELLS0.to_string(), Tensor::from_u32([n], cells)?),
    ])
}

/// Network inputs plus the training targets.
pub fn training_inputs(cfg: &Config, pair: &FramePair) -> Result<Vec<(String, Tensor)>> {
    let n = cfg.max_points;
    let mut v = network_inputs(cfg, pair)?;
    if cfg.mode.detects() {
        let (mut targets, _) = pair.vehicles();
        // Nearest first when a frame has more than the graph takes.
        targets.sort_by(|a, b| (a[0] * a[0] + a[1] * a[1]).total_cmp(&(b[0] * b[0] + b[1] * b[1])));
        targets.truncate(MAX_BOXES);
        let mut rows: Vec<f32> = targets.iter().flatten().copied().collect();
        rows.resize(MAX_BOXES * 7, 0.0);
        v.push((GT_BOXES.to_string(), Tensor::from_f32([MAX_BOXES, 7], rows)?));
    }
    if cfg.mode.flows() {
        let k = pair.points0.len().max(1) as f32;
        let mut flow: Vec<f32> = pair.flow.iter().flatten().copied().collect();
        flow.resize(n * 3, 0.0);
        let mut w: Vec<f32> = pair.dynamic.iter().map(|&d| if d { DELTA_DYNAMIC } else { DELTA_STATIC } / k).collect();
        w.resize(n, 0.0);
        v.push((FLOW_TARGET.to_string(), Tensor::from_f32([n, 3], flow)?));
        v.push((FLOW_WEIGHT.to_string(), Tensor::from_f32([n], w)?));
    }
    Ok(v)
}
