//! The uniform blocks of shaders/reduce.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/reduce.wgsl `Params`.
    pub struct ReduceParams: "Params" in "reduce" {
        outer: u32,
        len: u32,
        inner: u32,
        n_out: u32,
    }
}

uniform_block! {
    /// shaders/reduce.wgsl `ArgScatterParams`.
    pub struct ArgScatterParams: "ArgScatterParams" in "reduce" {
        len: u32,
        inner: u32,
        /// elements of dx
        n: u32,
        _pad: u32,
    }
}

uniform_block! {
    /// shaders/reduce.wgsl `SumToParams`.
    pub struct SumToParams: "SumToParams" in "reduce" {
        outputs: u32,
        /// summands per output
        count: u32,
        _p0: u32,
        _p1: u32,
        /// kept dims (innermost last), 1 where unused
        kept: [u32; 4],
        kept_stride: [u32; 4],
        /// summed dims
        red: [u32; 4],
        red_stride: [u32; 4],
        /// magic numbers: / kept.z, / kept.y
        div_k2: [u32; 4],
        div_k1: [u32; 4],
        /// / red.z, / red.y
        div_r2: [u32; 4],
        div_r1: [u32; 4],
    }
}
