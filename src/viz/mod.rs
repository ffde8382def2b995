//! PNG pictures: image grids (FusionVAE's Fig. 5.3, `percept fuse`).

pub mod grid;

pub use grid::{grid, save_png};
