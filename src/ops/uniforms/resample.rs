//! The uniform blocks of shaders/resample.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/resample.wgsl `Params`.
    pub struct ResampleParams: "Params" in "resample" {
        h: u32,
        w: u32,
        h_out: u32,
        w_out: u32,
        align_corners: u32,
        _p0: u32,
        /// source rows per output row (see src/ops/resample.rs)
        scale_y: f32,
        scale_x: f32,
    }
}
