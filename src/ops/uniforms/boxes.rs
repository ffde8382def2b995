//! The uniform blocks of shaders/boxes.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/boxes.wgsl `Params`.
    pub struct BoxParams: "Params" in "boxes" {
        /// boxes a (NMS: boxes)
        n: u32,
        /// boxes b
        m: u32,
        /// 5 (x, y, l, w, yaw) or 7 (x, y, z, l, w, h, yaw)
        dims: u32,
        _words: u32,
        /// NMS IoU threshold
        threshold: f32,
        max_out: u32,
        /// NMS: this dispatch's candidates c0..c1
        c0: u32,
        c1: u32,
        one: f32,
        first: u32,
        last: u32,
        _p0: u32,
    }
}
