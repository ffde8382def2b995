//! The uniform blocks of shaders/conv_direct.wgsl and of the direct convolutions generated at run time.

use crate::uniform_block;

uniform_block! {
    /// shaders/conv_direct.wgsl `SumParams`.
    pub struct ChunkSumParams: "SumParams" in "conv_direct" {
        /// elements of a chunk's block (weights, then bias gradients)
        m: u32,
        /// partial sums per element
        chunks: u32,
        /// weight elements (the bias gradients follow them)
        m_w: u32,
    }
}

uniform_block! {
    /// The direct convolution kernels generated at run time (src/ops/conv_direct.rs),
    /// family "conv": their WGSL struct `DirectParams` is rendered from this one.
    pub struct DirectConvParams: "DirectParams" generated for "conv" {
        c_in: u32,
        h: u32,
        w: u32,
        c_out: u32,
        h_out: u32,
        w_out: u32,
        cin_g: u32,
        cout_g: u32,
        pad_y: u32,
        pad_x: u32,
        groups_x: u32,
        n_groups: u32,
        s_out: u32,
        s_in: u32,
        s_g: u32,
        chunk: u32,
        /// magic numbers of / groups_x
        div_gx: [u32; 4],
        /// ... of / row groups (h_out / orows, rounded up); .x is the count
        div_hg: [u32; 4],
    }
}
