//! The uniform blocks of shaders/normals.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/normals.wgsl `NormalParams`.
    pub struct NormalParams: "NormalParams" in "normals" {
        v: u32,
        h: u32,
        w: u32,
        one: f32,
    }
}
