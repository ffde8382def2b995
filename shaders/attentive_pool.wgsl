// attentive_pool (RandLA-Net) and its backward over features and scores
// [B, C, N, K] viewed as rows of K neighbours: one invocation per row.
// Pass 1 takes the row's maximum score, pass 2 sums e_k = exp(s_k - max) and
// e_k f_k, and the output divides once: y = sum e_k f_k / sum e_k. The
// backward recomputes both sums and writes, per neighbour, w_k = e_k / sum,
// df_k = w_k g and ds_k = w_k g (f_k - y) in a third pass.
// Rows with a NaN, a +inf or only -inf scores give NaN with no test of their
// own (as softmax.wgsl): s - max is NaN for some k there, so the sum is NaN.
// The *4 entry points read a row as K / 4 vec4s (K a multiple of 4): on
// llvmpipe a vec4 load costs about two scalar ones, not four. K is checked
// against the loop budget on the Rust side (src/ops/attentive_pool.rs).
//!include common

struct Params {
    rows: u32,
    k: u32,
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

const WG: u32 = 64u;

fn max4(v: vec4<f32>) -> f32 {
    return max(max(v.x, v.y), max(v.z, v.w));
}

fn sum4(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

// ---- forward ----
@group(0) @binding(1) var<storage, read> ap_f: array<f32>;
@group(0) @binding(2) var<storage, read> ap_s: array<f32>;
@group(0) @binding(3) var<storage, read_write> ap_y: array<f32>;

@compute @workgroup_size(WG)
fn attentive_pool(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.rows) { return; }
    let base = r * p.k;
    var m = bitcast<f32>(0xff800000u);
    for (var k = 0u; k < p.k; k = k + 1u) {
        m = max(m, ap_s[base + k]);
    }
    var sum = 0.0;
    var acc = 0.0;
    for (var k = 0u; k < p.k; k = k + 1u) {
        let e = exp(ap_s[base + k] - m);
        sum = sum + e;
        acc = acc + e * ap_f[base + k];
    }
    ap_y[r] = acc / sum;
}

@group(0) @binding(1) var<storage, read> ap4_f: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ap4_s: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn attentive_pool4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.rows) { return; }
    let k4 = p.k >> 2u;
    let base = r * k4;
    var m = bitcast<f32>(0xff800000u);
    for (var k = 0u; k < k4; k = k + 1u) {
        m = max(m, max4(ap4_s[base + k]));
    }
    var sum = 0.0;
    var acc = 0.0;
    for (var k = 0u; k < k4; k = k + 1u) {
        let e = exp(ap4_s[base + k] - vec4<f32>(m));
        sum = sum + sum4(e);
        acc = acc + sum4(e * ap4_f[base + k]);
    }
    ap_y[r] = acc / sum;
}

// ---- backward ----
@group(0) @binding(1) var<storage, read> ab_f: array<f32>;
@group(0) @binding(2) var<storage, read> ab_s: array<f32>;
@group(0) @binding(3) var<storage, read> ab_g: array<f32>;
@group(0) @binding(4) var<storage, read_write> ab_df: array<f32>;
@group(0) @binding(5) var<storage, read_write> ab_ds: array<f32>;

@compute @workgroup_size(WG)
fn attentive_pool_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.rows) { return; }
    let base = r * p.k;
    var m = bitcast<f32>(0xff800000u);
    for (var k = 0u; k < p.k; k = k + 1u) {
        m = max(m, ab_s[base + k]);
    }
    var sum = 0.0;
    var acc = 0.0;
    for (var k = 0u; k < p.k; k = k + 1u) {
        let e = exp(ab_s[base + k] - m);
        sum = sum + e;
        acc = acc + e * ab_f[base + k];
    }
    let y = acc / sum;
    let g = ab_g[r];
    for (var k = 0u; k < p.k; k = k + 1u) {
        let at = base + k;
        let wg = exp(ab_s[at] - m) / sum * g;
        ab_df[at] = wg;
        ab_ds[at] = wg * (ab_f[at] - y);
    }
}

@group(0) @binding(1) var<storage, read> ab4_f: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ab4_s: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> ab4_df: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> ab4_ds: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn attentive_pool_backward4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.rows) { return; }
    let k4 = p.k >> 2u;
    let base = r * k4;
    var m = bitcast<f32>(0xff800000u);
    for (var k = 0u; k < k4; k = k + 1u) {
        m = max(m, max4(ab4_s[base + k]));
    }
    var sum = 0.0;
    var acc = 0.0;
    for (var k = 0u; k < k4; k = k + 1u) {
        let e = exp(ab4_s[base + k] - vec4<f32>(m));
        sum = sum + sum4(e);
        acc = acc + sum4(e * ab4_f[base + k]);
    }
    let y = acc / sum;
    let g = ab_g[r];
    for (var k = 0u; k < k4; k = k + 1u) {
        let at = base + k;
        let wg = exp(ab4_s[at] - vec4<f32>(m)) / vec4<f32>(sum) * g;
        ab4_df[at] = wg;
        ab4_ds[at] = wg * (ab4_f[at] - vec4<f32>(y));
    }
}

// ---- K = 16 (RandLA-Net's neighbours): the row's four vec4s of scores and
// features stay in named registers, so each is loaded once instead of two
// (forward) or three (backward) times. The operations and their order are the
// *4 kernels'.
@compute @workgroup_size(WG)
fn attentive_pool16(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.rows) { return; }
    let base = r * 4u;
    let s0 = ap4_s[base];
    let s1 = ap4_s[base + 1u];
    let s2 = ap4_s[base + 2u];
    let s3 = ap4_s[base + 3u];
    let m = vec4<f32>(max(max(max(max(bitcast<f32>(0xff800000u), max4(s0)), max4(s1)), max4(s2)), max4(s3)));
    let e0 = exp(s0 - m);
    let e1 = exp(s1 - m);
    let e2 = exp(s2 - m);
    let e3 = exp(s3 - m);
    let sum = (((0.0 + sum4(e0)) + sum4(e1)) + sum4(e2)) + sum4(e3);
    let acc = (((0.0 + sum4(e0 * ap4_f[base])) + sum4(e1 * ap4_f[base + 1u])) + sum4(e2 * ap4_f[base + 2u]))
        + sum4(e3 * ap4_f[base + 3u]);
    ap_y[r] = acc / sum;
}

@compute @workgroup_size(WG)
fn attentive_pool_backward16(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.rows) { return; }
    let base = r * 4u;
    let s0 = ab4_s[base];
    let s1 = ab4_s[base + 1u];
    let s2 = ab4_s[base + 2u];
    let s3 = ab4_s[base + 3u];
    let f0 = ab4_f[base];
    let f1 = ab4_f[base + 1u];
    let f2 = ab4_f[base + 2u];
    let f3 = ab4_f[base + 3u];
    let m = vec4<f32>(max(max(max(max(bitcast<f32>(0xff800000u), max4(s0)), max4(s1)), max4(s2)), max4(s3)));
    let e0 = exp(s0 - m);
    let e1 = exp(s1 - m);
    let e2 = exp(s2 - m);
    let e3 = exp(s3 - m);
    let sum = (((0.0 + sum4(e0)) + sum4(e1)) + sum4(e2)) + sum4(e3);
    let acc = (((0.0 + sum4(e0 * f0)) + sum4(e1 * f1)) + sum4(e2 * f2)) + sum4(e3 * f3);
    let y = vec4<f32>(acc / sum);
    let g = ab_g[r];
    let sv = vec4<f32>(sum);
    let w0 = e0 / sv * g;
    let w1 = e1 / sv * g;
    let w2 = e2 / sv * g;
    let w3 = e3 / sv * g;
    ab4_df[base] = w0;
    ab4_df[base + 1u] = w1;
    ab4_df[base + 2u] = w2;
    ab4_df[base + 3u] = w3;
    ab4_ds[base] = w0 * (f0 - y);
    ab4_ds[base + 1u] = w1 * (f1 - y);
    ab4_ds[base + 2u] = w2 * (f2 - y);
    ab4_ds[base + 3u] = w3 * (f3 - y);
}
