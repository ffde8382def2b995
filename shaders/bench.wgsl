// Roofline probes for `percept bench`: the adapter's FMA peak and its copy
// bandwidth, measured in the same run as the kernels they are compared with.

struct Params {
    iters: u32,
    n4: u32,      // copy: vec4 elements
    _pad0: u32,
    _pad1: u32,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> sink: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> copy_src: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> copy_dst: array<vec4<f32>>;

// 16 independent vec4 FMA chains per invocation: enough to cover FMA latency
// (with 4 chains llvmpipe measured ~35 GFLOP/s, with 16 about 70: latency, not the roof).
@compute @workgroup_size(64)
fn fma_peak(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = f32(gid.x) * 1e-7;
    var a0 = vec4<f32>(s); var a1 = a0 + 0.1; var a2 = a0 + 0.2; var a3 = a0 + 0.3;
    var a4 = a0 + 0.4; var a5 = a0 + 0.5; var a6 = a0 + 0.6; var a7 = a0 + 0.7;
    var a8 = a0 + 0.8; var a9 = a0 + 0.9; var a10 = a0 + 1.0; var a11 = a0 + 1.1;
    var a12 = a0 + 1.2; var a13 = a0 + 1.3; var a14 = a0 + 1.4; var a15 = a0 + 1.5;
    let m = vec4<f32>(0.999);
    let c = vec4<f32>(0.001);
    for (var i = 0u; i < p.iters; i = i + 1u) {
        a0 = fma(a0, m, c); a1 = fma(a1, m, c); a2 = fma(a2, m, c); a3 = fma(a3, m, c);
        a4 = fma(a4, m, c); a5 = fma(a5, m, c); a6 = fma(a6, m, c); a7 = fma(a7, m, c);
        a8 = fma(a8, m, c); a9 = fma(a9, m, c); a10 = fma(a10, m, c); a11 = fma(a11, m, c);
        a12 = fma(a12, m, c); a13 = fma(a13, m, c); a14 = fma(a14, m, c); a15 = fma(a15, m, c);
    }
    sink[gid.x] = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7 + a8 + a9 + a10 + a11 + a12 + a13 + a14 + a15;
}

@compute @workgroup_size(256)
fn copy_bandwidth(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= p.n4) { return; }
    copy_dst[i] = copy_src[i];
}
