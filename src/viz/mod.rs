//! PNG pictures: image grids (FusionVAE's Fig. 5.3, `percept fuse`) and
//! bird's-eye views of LiDAR scenes (PillarFlowNet's Fig. 3.1), SIFT-FPS
//! keypoints on rendered views of objects, line charts (learning curves).

pub mod bev;
pub mod chart;
pub mod grid;
pub mod keypoints;

pub use grid::{grid, save_png};
