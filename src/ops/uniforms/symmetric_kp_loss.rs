//! The uniform blocks of shaders/symmetric_kp_loss.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/symmetric_kp_loss.wgsl `Params`.
    pub struct SymKpLossParams: "Params" in "symmetric_kp_loss" {
        n: u32,
        m: u32,
        s: u32,
        instances: u32,
    }
}
