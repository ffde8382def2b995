//! The uniform blocks of shaders/bench.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/bench.wgsl `Params`.
    pub struct BenchParams: "Params" in "bench" {
        iters: u32,
        /// copy: vec4 elements
        n4: u32,
        _pad0: u32,
        _pad1: u32,
    }
}
