//! The uniform blocks of shaders/se.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/se.wgsl `Params`.
    pub struct SeParams: "Params" in "se" {
        n: u32,
        c: u32,
        s: u32,
        hw: u32,
    }
}
