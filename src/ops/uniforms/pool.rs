//! The uniform blocks of shaders/pool.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/pool.wgsl `Params`.
    pub struct PoolParams: "Params" in "pool" {
        h: u32,
        w: u32,
        h_out: u32,
        w_out: u32,
        kh: u32,
        kw: u32,
        stride_y: u32,
        stride_x: u32,
        pad_y: u32,
        pad_x: u32,
        dil_y: u32,
        dil_x: u32,
        count_include_pad: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}
