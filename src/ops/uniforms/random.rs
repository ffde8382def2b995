//! The uniform blocks of shaders/random.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/random.wgsl `Params`.
    pub struct RandomParams: "Params" in "random" {
        n: u32,
        stream: u32,
        seed_lo: u32,
        seed_hi: u32,
        offset_lo: u32,
        offset_hi: u32,
        /// uniform: low; normal: mean
        a: f32,
        /// uniform: high - low; normal: std
        b: f32,
        one: f32,
        has_offset_input: u32,
    }
}
