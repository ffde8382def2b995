//! PillarFlowNet (dissertation ch. 3): from two consecutive LiDAR sweeps,
//! oriented 3D boxes of cars and vans and a scene-flow vector for every point
//! of the first sweep.
//!
//! - `graph`: the network (two pillar encoders, the 2D backbone, flow and
//!   anchor heads), its losses (eq. 3.2-3.6) and the inference tail
//!   (decoding, top-k, rotated NMS), as one static graph per purpose;
//! - `frames`: frame pairs from a KITTI tracking directory (crop, ground-truth
//!   flow, detection targets) and the graph inputs made of them;
//! - `augment`: mirror, rotation and object pasting (sec. 3.5.2);
//! - `job`: training; `detect`: running a pair and reading detections back;
//! - `eval`: Tables 3.2-3.4 with the zero-flow and ICP baselines (`icp`);
//! - `picture`: the bird's-eye view of Fig. 3.1; `commands`: the CLI.

pub mod augment;
pub mod commands;
pub mod curve;
pub mod detect;
pub mod eval;
pub mod frames;
pub mod graph;
pub mod icp;
pub mod job;
pub mod picture;

use crate::data::kitti::Box7;
use crate::ops::pillars::PillarGrid;
use crate::{Error, Result};

pub const NAME: &str = "pillarflownet";

/// The crop of sec. 3.5.2: [0, 70.4] x [-40, 40] x [-3, 1] m.
pub const RANGE: [f32; 6] = [0.0, -40.0, -3.0, 70.4, 40.0, 1.0];
/// Anchors of sec. 3.4.1: 3.9 x 1.6 x 1.56 m centred at z = -1 m, yaw 0 and 90°.
pub const ANCHOR_SIZE: [f32; 3] = [3.9, 1.6, 1.56];
pub const ANCHOR_Z: f32 = -1.0;
pub const ANCHOR_ROTATIONS: [f32; 2] = [0.0, std::f32::consts::FRAC_PI_2];
/// IoU thresholds of the anchor assignment (sec. 3.4.2).
pub const POS_IOU: f32 = 0.6;
pub const NEG_IOU: f32 = 0.45;
/// Focal loss (eq. 3.4) and loss weights (eq. 3.3).
pub const FOCAL_ALPHA: f32 = 0.25;
pub const FOCAL_GAMMA: f32 = 2.0;
pub const LAMBDA_CLS: f32 = 1.0;
pub const LAMBDA_REG: f32 = 2.0;
/// Scene-flow loss weights δ (sec. 3.5.1).
pub const DELTA_STATIC: f32 = 1.0;
pub const DELTA_DYNAMIC: f32 = 10.0;
/// SECOND's smooth-L1 transition (sigma 3).
pub const SMOOTH_L1_BETA: f32 = 1.0 / 9.0;
/// Ground-truth boxes per frame the graph takes (zero rows pad).
pub const MAX_BOXES: usize = 64;
/// A ground-truth vehicle counts (as a target and in AP) with at least this many points of the first sweep.
pub const MIN_BOX_POINTS: usize = 5;

/// Which tasks a model is trained for (the dissertation's MT and ST rows).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    MultiTask,
    Detection,
    Flow,
}

impl Mode {
    pub fn parse(s: &str) -> Result<Mode> {
        match s {
            "mt" => Ok(Mode::MultiTask),
            "det" => Ok(Mode::Detection),
            "flow" => Ok(Mode::Flow),
            _ => Err(Error::Invalid(format!("unknown --mode '{s}' (mt, det or flow)"))),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Mode::MultiTask => "mt",
            Mode::Detection => "det",
            Mode::Flow => "flow",
        }
    }
    pub fn label(self) -> &'static str {
        match self {
            Mode::MultiTask => "MT",
            _ => "ST",
        }
    }
    pub fn detects(self) -> bool {
        self != Mode::Flow
    }
    pub fn flows(self) -> bool {
        self != Mode::Detection
    }
}

/// Network sizes.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub size: &'static str,
    pub mode: Mode,
    /// Pillar side (m).
    pub pillar: f32,
    /// Points kept per pillar (T).
    pub max_points_per_pillar: usize,
    /// Pillar feature channels (C).
    pub channels: usize,
    /// Backbone blocks: (channels, 3x3 convolutions); blocks 2 and 3 start with stride 2.
    pub blocks: [(usize, usize); 3],
    /// Channels of every upsampling branch.
    pub up_channels: usize,
    /// Points per sweep the graph takes after the crop (padding beyond; more are subsampled).
    pub max_points: usize,
    /// The flow head also sees the mean of block 3's features over the whole grid (`graph::global_context`):
    /// the static world's flow is the ego-motion, one number for the sweep, which local features cannot read
    /// where the scene repeats itself (ground rings, facades along the road). Not in the dissertation's Fig. 3.5.
    pub global_context: bool,
    pub seed: u64,
}

impl Config {
    pub fn new(size: &str, mode: Mode) -> Result<Config> {
        let base = Config {
            size: "paper",
            mode,
            pillar: 0.2,
            max_points_per_pillar: 100,
            channels: 64,
            blocks: [(64, 4), (128, 6), (256, 6)],
            // 64 (not PointPillars' 128): the full-resolution flow concatenation
            // of 64 + 2 x 128 channels over 400 x 352 pillars is 172 MiB, more
            // than lavapipe's 128 MiB storage-binding limit.
            up_channels: 64,
            max_points: 1 << 17,
            global_context: false,
            seed: 0,
        };
        match size {
            "paper" => Ok(base),
            "tiny" => Ok(Config {
                size: "tiny",
                pillar: 0.4,
                max_points_per_pillar: 32,
                channels: 16,
                blocks: [(16, 1), (32, 3), (64, 4)],
                up_channels: 16,
                max_points: 81_920,
                ..base
            }),
            _ => Err(Error::Invalid(format!("unknown --config '{size}' (tiny or paper)"))),
        }
    }

    pub fn grid(&self) -> PillarGrid {
        PillarGrid { range: RANGE, size: [self.pillar, self.pillar] }
    }
    /// (nx, ny) of the full-resolution pillar grid.
    pub fn dims(&self) -> (usize, usize) {
        let r = RANGE;
        (((r[3] - r[0]) / self.pillar).round() as usize, ((r[4] - r[1]) / self.pillar).round() as usize)
    }
    /// (nx, ny) of the detection head (half resolution).
    pub fn head_dims(&self) -> (usize, usize) {
        let (nx, ny) = self.dims();
        (nx / 2, ny / 2)
    }
    pub fn anchors(&self) -> usize {
        let (hx, hy) = self.head_dims();
        hx * hy * ANCHOR_ROTATIONS.len()
    }
    pub fn anchor_tensor(&self) -> Result<crate::Tensor> {
        let (hx, hy) = self.head_dims();
        let cell = 2.0 * self.pillar;
        crate::ops::anchors::anchor_grid(
            [RANGE[0], RANGE[1]],
            [cell, cell],
            hx,
            hy,
            ANCHOR_SIZE,
            ANCHOR_Z,
            &ANCHOR_ROTATIONS,
        )
    }

    /// The metadata a checkpoint carries so that eval and infer rebuild the same network.
    pub fn metadata(&self) -> Vec<(String, String)> {
        vec![
            ("model".into(), NAME.into()),
            ("config".into(), self.size.into()),
            ("mode".into(), self.mode.name().into()),
            ("global_context".into(), self.global_context.to_string()),
            ("seed".into(), self.seed.to_string()),
        ]
    }

    /// The name tables and pictures give the network: config, plus "+GC" with the global-context branch.
    pub fn label(&self) -> String {
        format!("{}{}", self.size, if self.global_context { "+GC" } else { "" })
    }

    pub fn from_metadata(meta: &std::collections::BTreeMap<String, String>, path: &std::path::Path) -> Result<Config> {
        if meta.get("model").map(String::as_str) != Some(NAME) {
            return Err(Error::file(
                path,
                format!(
                    "is not a {NAME} checkpoint (its metadata names model '{}')",
                    meta.get("model").map(String::as_str).unwrap_or("none")
                ),
            ));
        }
        let get = |k: &str| {
            meta.get(k).cloned().ok_or_else(|| Error::file(path, format!("checkpoint metadata has no '{k}'")))
        };
        let mut cfg = Config::new(&get("config")?, Mode::parse(&get("mode")?)?)?;
        cfg.seed = get("seed")?.parse().unwrap_or(0);
        // Checkpoints from before the branch existed have no such key: they are without it.
        cfg.global_context = match meta.get("global_context").map(String::as_str) {
            None | Some("false") => false,
            Some("true") => true,
            Some(other) => {
                return Err(Error::file(
                    path,
                    format!("checkpoint metadata 'global_context' is '{other}', not true/false"),
                ));
            }
        };
        Ok(cfg)
    }
}

/// Is a box a vehicle worth detecting (the crop keeps its centre)?
pub fn in_range(b: &Box7) -> bool {
    b[0] >= RANGE[0] && b[0] < RANGE[3] && b[1] >= RANGE[1] && b[1] < RANGE[4]
}
