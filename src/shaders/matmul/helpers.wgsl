// Split-K: out[i] = the chunks' partial products of element i, summed in chunk order.
struct ChunkParams {
    total: u32,   // elements of the product
    chunks: u32,
    _pad0: u32,
    _pad1: u32,
}
@group(0) @binding(0) var<uniform> kp: ChunkParams;
@group(0) @binding(1) var<storage, read> k_parts: array<f32>;
@group(0) @binding(2) var<storage, read_write> k_sum: array<f32>;

@compute @workgroup_size(256)
fn matmul_sum_chunks(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= kp.total) { return; }
    var s = 0.0;
    for (var c = 0u; c < kp.chunks; c = c + 1u) {
        s = s + k_parts[c * kp.total + i];
    }
    k_sum[i] = s;
}

// B^T -> B for the transpose_b case: out[z][k][n] = in[z][n][k] (in is [Z, N, K]).
struct TransposeParams {
    rows: u32,   // N
    cols: u32,   // K
    batches: u32,
    _pad: u32,
}
@group(0) @binding(0) var<uniform> tp: TransposeParams;
@group(0) @binding(1) var<storage, read> t_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> t_out: array<f32>;

@compute @workgroup_size(16, 16)
fn transpose_batched(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x; // k
    let row = gid.y; // n
    if (col >= tp.cols || row >= tp.rows) { return; }
    let base = gid.z * tp.rows * tp.cols;
    t_out[base + col * tp.rows + row] = t_in[base + row * tp.cols + col];
}
