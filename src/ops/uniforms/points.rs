//! The uniform blocks of shaders/points.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/points.wgsl `Params`.
    pub struct PointKernelParams: "Params" in "points" {
        /// batch
        b: u32,
        /// points per cloud
        n: u32,
        /// queries (or samples) per cloud
        m: u32,
        /// neighbours / samples per query
        k: u32,
        radius2: f32,
        one: f32,
        /// 1: count[b] valid points per cloud
        has_count: u32,
        /// feature channels
        c: u32,
        seed_lo: u32,
        seed_hi: u32,
        stream: u32,
        /// this dispatch's chunk: points j0..j1 (kNN, ball query) or FPS steps
        j0: u32,
        j1: u32,
        /// 1 on the first chunk
        first: u32,
        _p0: u32,
        _p1: u32,
    }
}
