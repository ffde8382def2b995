//! The uniform blocks of shaders/fill.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/fill.wgsl `Params`.
    pub struct FillParams: "Params" in "fill" {
        /// 32-bit words to write
        n_words: u32,
        /// elements
        n: u32,
        /// fill: the bit pattern of one word (two halves for f16)
        word: u32,
        /// arange: start (bits of the output dtype; f32 for f16)
        start_bits: u32,
        /// arange: step, likewise
        step_bits: u32,
    }
}
