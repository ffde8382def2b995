//! The uniform blocks of shaders/gather.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/gather.wgsl `Params`.
    pub struct GatherParams: "Params" in "gather" {
        outer: u32,
        len: u32,
        inner: u32,
        k_count: u32,
        /// elements of the output
        n: u32,
        /// 1 when indices are i32
        signed_idx: u32,
        /// scatter: this dispatch's indices k0..k1 (llvmpipe's loop budget,
        /// see kernel.rs LOOP_BUDGET); later chunks add to the output
        k0: u32,
        k1: u32,
    }
}
