//! The uniform blocks of shaders/linear.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/linear.wgsl `Params`.
    pub struct LinearParams: "Params" in "linear" {
        rows: u32,
        cols: u32,
        _p0: u32,
        _p1: u32,
    }
}
