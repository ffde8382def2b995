//! The uniform blocks of shaders/attentive_pool.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/attentive_pool.wgsl `Params`.
    pub struct AttentivePoolParams: "Params" in "attentive_pool" {
        rows: u32,
        k: u32,
        _p0: u32,
        _p1: u32,
    }
}
