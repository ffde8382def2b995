// The static half of the direct convolution kernels (src/ops/conv_direct.rs
// generates the kernels themselves, one per tile structure): the second
// pass of a chunked weight gradient, which sums each weight's (and bias
// gradient's) partial sums over the chunks in chunk order (deterministic;
// no atomics).
//!include common

struct SumParams {
    m: u32,       // elements of a chunk's block (weights, then bias gradients)
    chunks: u32,  // partial sums per element
    m_w: u32,     // weight elements (the bias gradients follow them)
}
@group(0) @binding(0) var<uniform> p: SumParams;
@group(0) @binding(1) var<storage, read> partial: array<f32>;
@group(0) @binding(2) var<storage, read_write> dw: array<f32>;

@compute @workgroup_size(64)
fn sum_chunks(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.m) { return; }
    var acc = 0.0;
    for (var z = 0u; z < p.chunks; z = z + 1u) {
        acc = acc + partial[z * p.m + i];
    }
    dw[i] = acc;
}

// The same with the bias gradients after the weights in each block.
@group(0) @binding(3) var<storage, read_write> dbias: array<f32>;

@compute @workgroup_size(64)
fn sum_chunks_bias(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.m) { return; }
    var acc = 0.0;
    for (var z = 0u; z < p.chunks; z = z + 1u) {
        acc = acc + partial[z * p.m + i];
    }
    if (i < p.m_w) {
        dw[i] = acc;
    } else {
        dbias[i - p.m_w] = acc;
    }
}
