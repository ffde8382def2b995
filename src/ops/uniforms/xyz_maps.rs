//! The uniform block of shaders/xyz_maps.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/xyz_maps.wgsl `Params`.
    pub struct XyzMapParams: "Params" in "xyz_maps" {
        h: u32,
        w: u32,
        h_out: u32,
        w_out: u32,
        stride: u32,
        /// B
        scenes: u32,
        /// pixels per scene: V h w
        pixels: u32,
        /// remap: index slots per scene (N k)
        slots: u32,
        /// pixel_spacing: grid cell size / pixel spacing
        cell_scale: f32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}
