//! The uniform blocks of shaders/pillars.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/pillars.wgsl `Params`.
    pub struct PillarParams: "Params" in "pillars" {
        /// points
        n: u32,
        nx: u32,
        ny: u32,
        /// T: points kept per pillar
        t_max: u32,
        /// range min (x, y, z, -)
        lo: [f32; 4],
        /// range max
        hi: [f32; 4],
        /// pillar size (dx, dy, 1/dx, 1/dy)
        size: [f32; 4],
        seed_lo: u32,
        seed_hi: u32,
        stream: u32,
        one: f32,
    }
}

uniform_block! {
    /// shaders/pillars.wgsl `ScatterParams`.
    pub struct PillarScatterParams: "ScatterParams" in "pillars" {
        /// points
        n: u32,
        /// channels
        c: u32,
        /// nx * ny
        cells: u32,
        /// 1: features are [C, N] (channels first), 0: [N, C]
        cf: u32,
    }
}
