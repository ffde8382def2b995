//! The uniform blocks of shaders/elementwise.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/elementwise.wgsl `Params`.
    pub struct ElementwiseParams: "Params" in "elementwise" {
        /// output elements
        n: u32,
        /// dims after coalescing (binary)
        rank: u32,
        /// pow: the exponent
        alpha: f32,
        _pad1: u32,
        out_shape: [[u32; 4]; 2],
        a_strides: [[u32; 4]; 2],
        b_strides: [[u32; 4]; 2],
    }
}

uniform_block! {
    /// shaders/elementwise.wgsl `CastParams`.
    pub struct CastParams: "CastParams" in "elementwise" {
        /// output 32-bit words
        n_words: u32,
        /// output elements
        n_elems: u32,
    }
}

uniform_block! {
    /// shaders/elementwise.wgsl `GridParams`.
    pub struct BinaryGridParams: "GridParams" in "elementwise" {
        /// innermost dim (x, in WG chunks)
        d2: u32,
        /// middle dim (y)
        d1: u32,
        /// outer dim (z)
        d0: u32,
        _pad: u32,
        /// strides of a along (d2, d1, d0)
        a_strides: [u32; 4],
        b_strides: [u32; 4],
    }
}
