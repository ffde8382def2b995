//! The uniform blocks of shaders/optim.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/optim.wgsl `Params`.
    pub struct OptimParams: "Params" in "optim" {
        n: u32,
        nesterov: u32,
        decoupled: u32,
        _pad: u32,
        /// SGD: momentum
        beta1: f32,
        /// SGD: dampening
        beta2: f32,
        eps: f32,
        weight_decay: f32,
    }
}
