//
// C[b] = A[b] @ B[b] for row-major C [.., M, N]. A is read through strides
// (row stride, k stride), so A^T costs nothing; B is read as [K, N] with unit
// column stride (the host transposes B into scratch first when asked for B^T,
// except for a short K, where the scalar kernels read B^T in place).
// Each invocation computes an RM x (4*CV) tile (vec4 kernels, N % 4 == 0) or
// an RM x CN tile (scalar kernels). The RM rows of a workgroup come from
// workgroup_id.y, so every A load is uniform across the lanes of a workgroup;
// lanes differ only in their columns of B.
// Out-of-range rows and columns are clamped on load and skipped on store.

struct Params {
    m: u32,
    n: u32,
    k: u32,
    batch_rank: u32,
    a_row_stride: u32,
    a_k_stride: u32,
    b_row_stride: u32,   // elements between rows of B (k)
    n4: u32,             // n / 4 (vec4 kernels)
    a_base: u32,         // element offsets of this dispatch's A, B and C (split-K:
    b_base: u32,         // each chunk of K is its own dispatch, offset to its first
    c_base: u32,         // k, writing its partial product at c_base)
    b_col_stride: u32,   // elements between columns of B: 1, or K for a B^T read in place (scalar kernels)
    batch_dims: array<vec4<u32>, 2>,
    a_batch_strides: array<vec4<u32>, 2>,
    b_batch_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> c4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bs: array<f32>;
@group(0) @binding(3) var<storage, read_write> cs: array<f32>;

override WGX: u32 = 16u;

// Element offsets of batch z's A and B matrices (broadcast dims have stride 0).
fn batch_offsets(z: u32) -> vec2<u32> {
    var rem = z;
    var oa = p.a_base;
    var ob = p.b_base;
    for (var d = p.batch_rank; d > 0u; d = d - 1u) {
        let i = d - 1u;
        let s = p.batch_dims[i / 4u][i % 4u];
        let c = rem % s;
        rem = rem / s;
        oa = oa + c * p.a_batch_strides[i / 4u][i % 4u];
        ob = ob + c * p.b_batch_strides[i / 4u][i % 4u];
    }
    return vec2<u32>(oa, ob);
}
