//! The uniform blocks of shaders/adaptive_pool.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/adaptive_pool.wgsl `Params`.
    pub struct AdaptivePoolParams: "Params" in "adaptive_pool" {
        h: u32,
        w: u32,
        h_out: u32,
        w_out: u32,
    }
}
