//! The uniform blocks of shaders/anchors.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/anchors.wgsl `Params`.
    pub struct AnchorParams: "Params" in "anchors" {
        /// rows (anchors); elementwise kernels: elements
        n: u32,
        /// ground-truth boxes
        m: u32,
        /// gt_best: this dispatch's anchors c0..c1
        c0: u32,
        c1: u32,
        pos_iou: f32,
        neg_iou: f32,
        one: f32,
        _p0: u32,
    }
}
