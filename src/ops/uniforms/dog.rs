//! The uniform blocks of shaders/dog.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/dog.wgsl `DogParams`.
    pub struct DogParams: "DogParams" in "dog" {
        s: u32,
        h: u32,
        w: u32,
        planes: u32,
        contrast: f32,
        edge: f32,
        edge_limit: f32,
        one: f32,
    }
}
