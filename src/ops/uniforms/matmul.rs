//! The uniform blocks of the generated matmul and matmul_shared families.

use crate::uniform_block;

uniform_block! {
    /// The `Params` of the generated matmul and matmul_shared families (the same struct in both).
    pub struct MatmulParams: "Params" in "matmul", "matmul_shared" {
        m: u32,
        n: u32,
        k: u32,
        batch_rank: u32,
        a_row_stride: u32,
        a_k_stride: u32,
        /// elements between rows of B (k)
        b_row_stride: u32,
        /// n / 4 (vec4 kernels)
        n4: u32,
        /// element offsets of this dispatch's A, B and C (split-K: each chunk
        /// of K is its own dispatch, offset to its first k, writing its
        /// partial product at c_base)
        a_base: u32,
        b_base: u32,
        c_base: u32,
        /// elements between columns of B: 1, or K for a B^T read in place (scalar kernels)
        b_col_stride: u32,
        batch_dims: [[u32; 4]; 2],
        a_batch_strides: [[u32; 4]; 2],
        b_batch_strides: [[u32; 4]; 2],
    }
}

uniform_block! {
    /// The `ChunkParams` of the generated matmul family.
    pub struct SplitKSumParams: "ChunkParams" in "matmul" {
        /// elements of the product
        total: u32,
        chunks: u32,
        _pad0: u32,
        _pad1: u32,
    }
}

uniform_block! {
    /// The `TransposeParams` of the generated matmul family.
    pub struct TransposeParams: "TransposeParams" in "matmul" {
        /// N
        rows: u32,
        /// K
        cols: u32,
        batches: u32,
        _pad: u32,
    }
}
