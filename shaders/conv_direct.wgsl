// The static half of the direct convolution kernels (src/ops/conv_direct.rs
// generates the kernels themselves, one per tile structure): the second
// pass of a chunked weight gradient, which sums each weight's partial sums
// over the chunks in chunk order (deterministic; no atomics).
//!include common

struct SumParams {
    m: u32,       // weight elements
    chunks: u32,  // partial sums per element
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
