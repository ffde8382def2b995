// The bias of `linear`, added in place after the matmul: y[r, o] += b[o].
//!include common

struct Params {
    rows: u32,
    cols: u32,
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> bias: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

// x over columns (256-lane chunks), y and z over rows.
@compute @workgroup_size(256)
fn linear_bias(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = wid.x * 256u + lid.x;
    let r = wid.y + wid.z * nwg.y;
    if ((c >= p.cols) | (r >= p.rows)) { return; }
    y[r * p.cols + c] = y[r * p.cols + c] + bias[c];
}
