//! SyMFM6D (dissertation sec. 4.5, appendix B.2): 6D poses of every object
//! of a scene from several RGB-D views, with the views fused deeply by
//! multi-directional fusion modules at every level of the two branches, and
//! trained with a loss that knows each object's symmetries.
//!
//! - `graph`: the network (Fig. 4.4): RandLA-Net point branch, CNN image
//!   branch shared over the views, point-to-pixel (eq. 4.3) and
//!   pixel-to-point (eq. 4.4) fusion at each of the 4 + 3 levels, MV6D's three
//!   heads at Table B.3's widths, and the symmetry-aware objective (eq. 4.5
//!   inside eq. 4.1's structure, sec. 4.5.7);
//! - `sample`: MV6D's samples (`mv6d::sample`) plus what SyMFM6D needs: the
//!   cloud in random order (RandLA-Net's random sampling keeps a prefix), an
//!   XYZ map per view, and per point its targets under every symmetry of its
//!   object;
//! - `job`, `eval`, `picture`, `commands`: training, Table 4.6's evaluation,
//!   Fig. 4.10's keypoint picture and the command line.
//!
//! The pose stage (mean shift + least-squares fit, sec. 4.5.5) is MV6D's
//! (`mv6d::pose`), as the dissertation says; the keypoints are SIFT-FPS ones
//! (`models/keypoints_sift.json`, sec. 4.5.4) where the dataset has them.

pub mod commands;
pub mod eval;
pub mod graph;
pub mod job;
pub mod picture;
pub mod sample;

use crate::{Error, Result};

pub const NAME: &str = "symfm6d";
pub use crate::models::mv6d::KEYPOINTS;

/// One stage of the image branch's encoder: a ResNet-like layer group or
/// PSPNet's pyramid pooling module.
#[derive(Clone, Debug, PartialEq)]
pub enum CnnStage {
    /// Residual layers at `stride` (a stride-2 convolution first where the
    /// stride grows): (width, basic blocks) per layer, as ResNet-34's layers.
    Res { stride: usize, layers: Vec<(usize, usize)> },
    /// PSPNet's pyramid pooling (bins, width after the bottleneck); keeps the stride.
    Pyramid { bins: Vec<usize>, out: usize },
}

/// Network sizes and input sizes (Table B.2 for `paper`).
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub size: &'static str,
    pub width: usize,
    pub height: usize,
    /// Points sampled per view (paper: 12,800 in all).
    pub points_per_view: usize,
    /// RandLA-Net: channels after the first fully connected layer (8).
    pub fc0: usize,
    /// d_out of each dilated residual block (its output has 2 d_out
    /// channels); each level keeps 1/`decimation` of the points.
    pub encoder: Vec<usize>,
    pub decimation: usize,
    /// Neighbours of RandLA-Net's local feature aggregation (16).
    pub neighbours: usize,
    /// Point widths of the decoder's levels, coarse to fine, and the final c_p.
    pub decoder: Vec<usize>,
    pub c_p: usize,
    /// The image branch: the stem's widths (two stride-2 convolutions to 1/4),
    /// the encoder stages (one per RandLA-Net level), the decoder stages
    /// (stride, width) and the final c_i at 1/2.
    pub stem: [usize; 2],
    pub cnn_down: Vec<CnnStage>,
    pub cnn_up: Vec<(usize, usize)>,
    pub c_i: usize,
    /// Nearest pixels per point (K_i, eq. 4.4) and points per pixel (K_p, eq. 4.3).
    pub k_i: usize,
    pub k_p: usize,
    /// Head MLP widths (Table B.3: 128-128-128).
    pub head: Vec<usize>,
    /// Object ids of the classes 1.. (class 0 is background).
    pub objects: Vec<u32>,
    pub seed: u64,
}

impl Config {
    pub fn new(size: &str, objects: Vec<u32>) -> Result<Config> {
        match size {
            "tiny" => Ok(Config {
                size: "tiny",
                width: 160,
                height: 120,
                points_per_view: 1024,
                fc0: 8,
                encoder: vec![16, 32, 64, 128],
                decimation: 4,
                neighbours: 16,
                decoder: vec![128, 64, 32],
                c_p: 32,
                stem: [16, 32],
                cnn_down: vec![
                    CnnStage::Res { stride: 4, layers: vec![(32, 1)] },
                    CnnStage::Res { stride: 8, layers: vec![(64, 1)] },
                    CnnStage::Res { stride: 8, layers: vec![(96, 1)] },
                    CnnStage::Res { stride: 8, layers: vec![(128, 1)] },
                ],
                cnn_up: vec![(4, 64), (2, 32), (2, 32)],
                c_i: 32,
                k_i: 16,
                k_p: 1,
                head: vec![64, 64, 64],
                objects,
                seed: 0,
            }),
            // Table B.2: ResNet-34's layers 1-4 (3, 4, 6, 3 blocks; layers 3 and 4 kept at 1/8 as PSPNet's dilated
            // ResNet has them) and PSPNet's pyramid pooling to 1024; RandLA-Net d_out 32-64-128-256.
            "paper" => Ok(Config {
                size: "paper",
                width: 640,
                height: 480,
                points_per_view: 12_800,
                fc0: 8,
                encoder: vec![32, 64, 128, 256],
                decimation: 4,
                neighbours: 16,
                decoder: vec![256, 128, 64],
                c_p: 64,
                stem: [64, 64],
                cnn_down: vec![
                    CnnStage::Res { stride: 4, layers: vec![(64, 3)] },
                    CnnStage::Res { stride: 8, layers: vec![(128, 4)] },
                    CnnStage::Res { stride: 8, layers: vec![(256, 6), (512, 3)] },
                    CnnStage::Pyramid { bins: vec![1, 2, 3, 6], out: 1024 },
                ],
                cnn_up: vec![(4, 256), (2, 64), (2, 64)],
                c_i: 64,
                k_i: 16,
                k_p: 1,
                head: vec![128, 128, 128],
                objects,
                seed: 0,
            }),
            _ => Err(Error::Invalid(format!("unknown --config '{size}' (tiny or paper)"))),
        }
    }

    /// Classes including background.
    pub fn classes(&self) -> usize {
        self.objects.len() + 1
    }

    pub fn class_of(&self, obj_id: u32) -> Option<usize> {
        self.objects.iter().position(|&o| o == obj_id).map(|i| i + 1)
    }

    /// Points of each level of the point branch: N, N/4, ..., one more than the encoder's blocks.
    pub fn level_points(&self, views: usize) -> Vec<usize> {
        let n = self.points_per_view * views;
        (0..=self.encoder.len()).map(|l| n / self.decimation.pow(l as u32)).collect()
    }

    /// The resolution of the final pixel features (1/2 of the input, as MV6D's).
    pub fn feature_dims(&self) -> (usize, usize) {
        (self.width / 2, self.height / 2)
    }

    /// What MV6D's sampler needs of this config (image size, points, objects, seed):
    /// SyMFM6D's samples start as MV6D's (`sample`).
    pub fn sampling(&self) -> crate::models::mv6d::Config {
        let mut m = crate::models::mv6d::Config::new("tiny", self.objects.clone()).expect("tiny is a known size");
        m.width = self.width;
        m.height = self.height;
        m.points_per_view = self.points_per_view;
        m.seed = self.seed;
        m
    }

    /// Refuses image sizes and point counts the network cannot take.
    pub fn check(&self, views: usize) -> Result<()> {
        let n = self.points_per_view * views;
        let step = self.decimation.pow(self.encoder.len() as u32);
        if views == 0 || n == 0 || !n.is_multiple_of(step) {
            return Err(Error::Invalid(format!(
                "symfm6d {}: the point branch keeps 1/{} of the points {} times, so the cloud's {n} points must be a \
                    positive multiple of {step}",
                self.size,
                self.decimation,
                self.encoder.len()
            )));
        }
        if self.width == 0 || self.height == 0 || !self.width.is_multiple_of(8) || !self.height.is_multiple_of(8) {
            return Err(Error::Invalid(format!(
                "symfm6d {}: the image branch works at 1/8 of the input, so width and height must be multiples of 8; \
                    got {}x{}",
                self.size, self.width, self.height
            )));
        }
        Ok(())
    }

    pub fn metadata(&self) -> Vec<(String, String)> {
        crate::models::mv6d::pose_metadata(NAME, self.size, &self.objects, self.width, self.height, self.seed)
    }

    pub fn from_metadata(meta: &std::collections::BTreeMap<String, String>, path: &std::path::Path) -> Result<Config> {
        let f = crate::models::mv6d::PoseFields::read(meta, path, NAME)?;
        let mut cfg = Config::new(&f.config, f.objects)?;
        (cfg.width, cfg.height, cfg.seed) = (f.width, f.height, f.seed);
        Ok(cfg)
    }
}
