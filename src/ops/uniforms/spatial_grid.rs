//! The uniform blocks of shaders/spatial_grid.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/spatial_grid.wgsl `Params`.
    pub struct SpatialGridParams: "Params" in "spatial_grid" {
        /// batch
        b: u32,
        /// points per cloud
        n: u32,
        /// queries per cloud
        m: u32,
        /// neighbours
        k: u32,
        radius2: f32,
        one: f32,
        has_count: u32,
        /// cells per cloud in the key space
        cap: u32,
        radius: f32,
        /// loop iterations per query and dispatch
        budget: u32,
        /// most own-cell points of all queries, in units of 16
        work_limit: u32,
        /// 1: word 4 of each cloud's grid words holds the cell size to use (neighbors::GridCells)
        cell_hint: u32,
        /// points per cell of the box the volume rule aims at (neighbors::points_per_cell)
        per_cell: u32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
}
