//! The uniform blocks of shaders/layout.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/layout.wgsl `Params`.
    pub struct StridedCopyParams: "Params" in "layout" {
        /// copy_x32: iteration elements; copy_x16: destination words
        n: u32,
        rank: u32,
        src_base: i32,
        dst_base: u32,
        /// copy_x16 only
        axis: u32,
        lo: u32,
        hi: u32,
        /// copy_x16: destination elements
        n_elems: u32,
        dims: [[u32; 4]; 2],
        src_strides: [[i32; 4]; 2],
        dst_strides: [[u32; 4]; 2],
    }
}

uniform_block! {
    /// shaders/layout.wgsl `GridParams`.
    pub struct GridCopyParams: "GridParams" in "layout" {
        d2: u32,
        d1: u32,
        d0: u32,
        src_base: i32,
        /// along (d2, d1, d0)
        src_strides: [i32; 4],
        dst_strides: [u32; 4],
        dst_base: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}
