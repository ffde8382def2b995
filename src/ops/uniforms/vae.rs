//! The uniform blocks of shaders/vae.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/vae.wgsl `Params`.
    pub struct VaeKernelParams: "Params" in "vae" {
        /// elements (sample, kl, bernoulli) or pixels (mixture)
        n: u32,
        stream: u32,
        seed_lo: u32,
        seed_hi: u32,
        /// 1.0 that the compiler cannot fold (see src/rng.rs)
        one: f32,
        /// mixture components M
        mix: u32,
        /// image channels C (1 or 3)
        chans: u32,
        /// H * W
        plane: u32,
        /// discretisation bins (256 for 8-bit images)
        bins: f32,
    }
}
