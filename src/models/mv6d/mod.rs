//! MV6D (dissertation sec. 4.4, appendix B.1): 6D poses of every object of
//! a scene from several RGB-D views with known camera poses.
//!
//! - `sample`: a scene's views fused into one cloud in camera 1's frame
//!   (sec. 4.4.1), points sampled per view with RGB, normal and their pixel,
//!   and the per-point targets (class, keypoint and centre offsets);
//! - `graph`: the network (PointNet++ geometric branch, CNN visual branch
//!   shared over the views, DenseFusion, the three heads) and eq. 4.1's loss;
//! - `pose`: the pose stage (sec. 4.4.2): mean shift of the centre votes,
//!   segmentation refined by the distance to that centre, mean shift of each
//!   keypoint's votes, least-squares fit (eq. 4.2), batched over objects;
//! - `job`: training; `eval`: ADD(-S) AUC tables with the single-view and
//!   late-fusion baselines; `picture`: pose overlays; `commands`: the CLI.

pub mod commands;
pub mod eval;
pub mod graph;
pub mod job;
pub mod picture;
pub mod pose;
pub mod sample;

use crate::{Error, Result};

pub const NAME: &str = "mv6d";
/// Keypoints per object (PVN3D: 8 by FPS) plus the centre.
pub const KEYPOINTS: usize = 8;
/// Eq. 4.1: L = 2 L_kp + 1 L_sem + 1 L_ctr.
pub const LAMBDA_KP: f32 = 2.0;
pub const LAMBDA_SEM: f32 = 1.0;
pub const LAMBDA_CTR: f32 = 1.0;
/// The focal loss's gamma on the semantic logits (PVN3D).
pub const FOCAL_GAMMA: f32 = 2.0;

/// Network sizes and input sizes.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub size: &'static str,
    /// Image size the visual branch takes (the dataset's size).
    pub width: usize,
    pub height: usize,
    /// Points sampled per view (paper: 12,800).
    pub points_per_view: usize,
    /// PointNet++ set abstraction levels: (samples, [(radius m, neighbours)], shared MLP widths per scale).
    pub sa: Vec<(usize, Vec<(f32, usize)>, Vec<usize>)>,
    /// Feature propagation MLP widths, from the coarsest level up.
    pub fp: Vec<Vec<usize>>,
    /// Channels per point of each branch (paper 128).
    pub branch: usize,
    /// CNN encoder widths (each stage halves the resolution) and residual blocks per stage.
    pub cnn: Vec<usize>,
    pub cnn_blocks: Vec<usize>,
    /// PSPNet's pyramid pooling on the deepest feature map: the bin counts
    /// (paper 1, 2, 3, 6, as PSPNet and PVN3D) and the width after it (paper
    /// 1024); no bins, no module.
    pub pyramid: Vec<usize>,
    pub pyramid_out: usize,
    /// DenseFusion: the point-wise widths (paper 256) and the global width (paper 1024).
    pub fusion_point: usize,
    pub fusion_global: usize,
    /// Head MLP widths (paper 1024-512-128).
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
                sa: vec![
                    (512, vec![(0.02, 16), (0.05, 16)], vec![32, 32]),
                    (128, vec![(0.06, 16), (0.14, 16)], vec![64, 64]),
                ],
                fp: vec![vec![64], vec![64]],
                branch: 64,
                cnn: vec![32, 64, 128],
                cnn_blocks: vec![1, 1, 1],
                pyramid: vec![],
                pyramid_out: 0,
                fusion_point: 128,
                fusion_global: 256,
                head: vec![128, 64],
                objects,
                seed: 0,
            }),
            "paper" => Ok(Config {
                size: "paper",
                width: 640,
                height: 480,
                points_per_view: 12_800,
                sa: vec![
                    (4096, vec![(0.01, 16), (0.02, 32)], vec![32, 32, 64]),
                    (1024, vec![(0.02, 16), (0.04, 32)], vec![64, 64, 128]),
                    (256, vec![(0.04, 16), (0.08, 32)], vec![128, 128, 256]),
                    (64, vec![(0.08, 16), (0.16, 32)], vec![256, 256, 512]),
                ],
                fp: vec![vec![256, 256], vec![256, 256], vec![256, 128], vec![128, 128]],
                branch: 128,
                // ResNet-34's widths and block counts.
                cnn: vec![64, 128, 256, 512],
                cnn_blocks: vec![3, 4, 6, 3],
                pyramid: vec![1, 2, 3, 6],
                pyramid_out: 1024,
                fusion_point: 256,
                fusion_global: 1024,
                head: vec![1024, 512, 128],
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

    /// The class of an object id (None: not a class of this model).
    pub fn class_of(&self, obj_id: u32) -> Option<usize> {
        self.objects.iter().position(|&o| o == obj_id).map(|i| i + 1)
    }

    /// The resolution of the pixel features: the input halved (the decoder stops one stage short).
    pub fn feature_dims(&self) -> (usize, usize) {
        (self.width / 2, self.height / 2)
    }

    pub fn metadata(&self) -> Vec<(String, String)> {
        pose_metadata(NAME, self.size, &self.objects, self.width, self.height, self.seed)
    }

    pub fn from_metadata(meta: &std::collections::BTreeMap<String, String>, path: &std::path::Path) -> Result<Config> {
        let f = PoseFields::read(meta, path, NAME)?;
        let mut cfg = Config::new(&f.config, f.objects)?;
        (cfg.width, cfg.height, cfg.seed) = (f.width, f.height, f.seed);
        Ok(cfg)
    }
}

/// The checkpoint metadata both pose models (MV6D, SyMFM6D) write.
pub fn pose_metadata(
    model: &str,
    size: &str,
    objects: &[u32],
    width: usize,
    height: usize,
    seed: u64,
) -> Vec<(String, String)> {
    let objects = objects.iter().map(|o| o.to_string()).collect::<Vec<_>>().join(",");
    vec![
        ("model".into(), model.into()),
        ("config".into(), size.into()),
        ("objects".into(), objects),
        ("width".into(), width.to_string()),
        ("height".into(), height.to_string()),
        ("seed".into(), seed.to_string()),
    ]
}

/// `pose_metadata` read back, checked to be of `model`.
pub struct PoseFields {
    pub config: String,
    pub objects: Vec<u32>,
    pub width: usize,
    pub height: usize,
    pub seed: u64,
}

impl PoseFields {
    pub fn read(
        meta: &std::collections::BTreeMap<String, String>,
        path: &std::path::Path,
        model: &str,
    ) -> Result<PoseFields> {
        if meta.get("model").map(String::as_str) != Some(model) {
            return Err(Error::file(
                path,
                format!(
                    "is not a {model} checkpoint (its metadata names model '{}')",
                    meta.get("model").map(String::as_str).unwrap_or("none")
                ),
            ));
        }
        let get = |k: &str| {
            meta.get(k).cloned().ok_or_else(|| Error::file(path, format!("checkpoint metadata has no '{k}'")))
        };
        let objects: Vec<u32> = get("objects")?
            .split(',')
            .map(|s| s.parse().map_err(|_| Error::file(path, "checkpoint metadata 'objects' is not a list of ids")))
            .collect::<Result<_>>()?;
        Ok(PoseFields {
            config: get("config")?,
            objects,
            width: get("width")?.parse().map_err(|_| Error::file(path, "bad 'width' in the metadata"))?,
            height: get("height")?.parse().map_err(|_| Error::file(path, "bad 'height' in the metadata"))?,
            seed: get("seed")?.parse().unwrap_or(0),
        })
    }
}
