//! The uniform blocks of shaders/softmax.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/softmax.wgsl `Params`.
    pub struct SoftmaxParams: "Params" in "softmax" {
        len: u32,
        inner: u32,
        n_rows: u32,
        _pad: u32,
    }
}
