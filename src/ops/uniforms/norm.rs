//! The uniform blocks of shaders/norm.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/norm.wgsl `Params`.
    pub struct BatchNormParams: "Params" in "norm" {
        /// batch
        n: u32,
        /// channels
        c: u32,
        /// pixels per plane
        hw: u32,
        /// 1: batch statistics (and running-stat updates); 0: running statistics
        training: u32,
        eps: f32,
        momentum: f32,
        _p0: u32,
        _p1: u32,
        /// magic numbers of a division by hw (udiv in common.wgsl)
        div_hw: [u32; 4],
        /// ... and by hw / 4 (the vec4 kernels)
        div_hw4: [u32; 4],
    }
}
