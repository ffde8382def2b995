// batch_norm2d over NCHW: per-channel statistics (one workgroup per channel,
// a fixed-shape tree: deterministic), normalisation, and the backward pass.
//!include common

struct Params {
    n: u32,           // batch
    c: u32,           // channels
    hw: u32,          // pixels per plane
    training: u32,    // 1: batch statistics (and running-stat updates); 0: running statistics
    eps: f32,
    momentum: f32,
    _p0: u32,
    _p1: u32,
    div_hw: vec4<u32>,  // magic numbers of a division by hw (udiv in common.wgsl)
    div_hw4: vec4<u32>, // ... and by hw / 4 (the vec4 kernels)
}
@group(0) @binding(0) var<uniform> p: Params;

const WG_TREE: u32 = 64u;
var<workgroup> tree_a: array<f32, WG_TREE>;
var<workgroup> tree_b: array<f32, WG_TREE>;

// Sums of two per-lane partials over the workgroup, in a fixed order.
fn tree_sum2(t: u32, a: f32, b: f32) -> vec2<f32> {
    tree_a[t] = a;
    tree_b[t] = b;
    workgroupBarrier();
    for (var s = WG_TREE / 2u; s > 0u; s = s / 2u) {
        if (t < s) {
            tree_a[t] = tree_a[t] + tree_a[t + s];
            tree_b[t] = tree_b[t] + tree_b[t + s];
        }
        workgroupBarrier();
    }
    let r = vec2<f32>(tree_a[0], tree_b[0]);
    workgroupBarrier();
    return r;
}

// ---- statistics: mean and 1/sqrt(var + eps) per channel, running stats updated in place ----
@group(0) @binding(1) var<storage, read> st_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> st_rmean: array<f32>;
@group(0) @binding(3) var<storage, read_write> st_rvar: array<f32>;
@group(0) @binding(4) var<storage, read_write> st_mean: array<f32>;
@group(0) @binding(5) var<storage, read_write> st_invstd: array<f32>;

// One workgroup per channel; two passes (mean, then centred squares) for accuracy.
// Channel ch's batch statistics and the running ones (m values per channel).
fn write_stats(ch: u32, mean: f32, var_b: f32, m: u32) {
    st_mean[ch] = mean;
    st_invstd[ch] = 1.0 / sqrt(var_b + p.eps);
    // PyTorch: the running variance takes the unbiased batch variance.
    let unbiased = var_b * f32(m) / f32(max(m, 2u) - 1u);
    st_rmean[ch] = (1.0 - p.momentum) * st_rmean[ch] + p.momentum * mean;
    st_rvar[ch] = (1.0 - p.momentum) * st_rvar[ch] + p.momentum * unbiased;
}

@compute @workgroup_size(WG_TREE)
fn bn_stats(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ch = wid.x;
    let t = lid.x;
    let m = p.n * p.hw;
    var s = 0.0;
    for (var i = t; i < m; i = i + WG_TREE) {
        let b = udiv(i, p.div_hw);
        s = s + st_x[(b * p.c + ch) * p.hw + (i - b * p.hw)];
    }
    let mean = tree_sum2(t, s, 0.0).x / f32(m);
    var q = 0.0;
    for (var i = t; i < m; i = i + WG_TREE) {
        let b = udiv(i, p.div_hw);
        let d = st_x[(b * p.c + ch) * p.hw + (i - b * p.hw)] - mean;
        q = q + d * d;
    }
    let var_b = tree_sum2(t, q, 0.0).x / f32(m);
    if (t == 0u) { write_stats(ch, mean, var_b, m); }
}

// The same with four pixels per load (hw a multiple of 4): on llvmpipe a
// load costs the same for one element or a vec4, so these read 4x less often.
@group(0) @binding(1) var<storage, read> st_x4: array<vec4<f32>>;

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

@compute @workgroup_size(WG_TREE)
fn bn_stats4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ch = wid.x;
    let t = lid.x;
    let hw4 = p.hw / 4u;
    let m4 = p.n * hw4;
    let m = p.n * p.hw;
    var s = 0.0;
    for (var i = t; i < m4; i = i + WG_TREE) {
        let b = udiv(i, p.div_hw4);
        s = s + hsum(st_x4[(b * p.c + ch) * hw4 + (i - b * hw4)]);
    }
    let mean = tree_sum2(t, s, 0.0).x / f32(m);
    var q = 0.0;
    for (var i = t; i < m4; i = i + WG_TREE) {
        let b = udiv(i, p.div_hw4);
        let d = st_x4[(b * p.c + ch) * hw4 + (i - b * hw4)] - vec4<f32>(mean);
        q = q + hsum(d * d);
    }
    let var_b = tree_sum2(t, q, 0.0).x / f32(m);
    if (t == 0u) { write_stats(ch, mean, var_b, m); }
}

// ---- normalisation: y = gamma (x - mean) invstd + beta ----
@group(0) @binding(1) var<storage, read> nm_x: array<f32>;
@group(0) @binding(2) var<storage, read> nm_gamma: array<f32>;
@group(0) @binding(3) var<storage, read> nm_beta: array<f32>;
@group(0) @binding(4) var<storage, read> nm_mean: array<f32>;
@group(0) @binding(5) var<storage, read> nm_var: array<f32>;   // training: invstd; inference: running variance
@group(0) @binding(6) var<storage, read_write> nm_y: array<f32>;

// x over pixels (256-lane chunks), y over channels, z over the batch: the channel's constants are uniform.
@compute @workgroup_size(256)
fn bn_normalize(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let px = wid.x * 256u + lid.x;
    if (px >= p.hw) { return; }
    let ch = wid.y;
    let i = (wid.z * p.c + ch) * p.hw + px;
    let invstd = select(1.0 / sqrt(nm_var[ch] + p.eps), nm_var[ch], p.training == 1u);
    nm_y[i] = nm_gamma[ch] * ((nm_x[i] - nm_mean[ch]) * invstd) + nm_beta[ch];
}

// ---- backward ----
// dbeta = sum dy, dgamma = sum dy xhat; with batch statistics
// dx = gamma invstd (dy - dbeta / M - xhat dgamma / M), else dx = gamma invstd dy.
@group(0) @binding(1) var<storage, read> bw_x: array<f32>;
@group(0) @binding(2) var<storage, read> bw_dy: array<f32>;
@group(0) @binding(3) var<storage, read> bw_mean: array<f32>;
@group(0) @binding(4) var<storage, read> bw_invstd: array<f32>;
@group(0) @binding(5) var<storage, read_write> bw_dgamma: array<f32>;
@group(0) @binding(6) var<storage, read_write> bw_dbeta: array<f32>;

@compute @workgroup_size(WG_TREE)
fn bn_backward_reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ch = wid.x;
    let t = lid.x;
    let m = p.n * p.hw;
    let mean = bw_mean[ch];
    let invstd = bw_invstd[ch];
    var sd = 0.0;
    var sdx = 0.0;
    for (var i = t; i < m; i = i + WG_TREE) {
        let b = udiv(i, p.div_hw);
        let at = (b * p.c + ch) * p.hw + (i - b * p.hw);
        let dy = bw_dy[at];
        sd = sd + dy;
        sdx = sdx + dy * ((bw_x[at] - mean) * invstd);
    }
    let r = tree_sum2(t, sd, sdx);
    if (t == 0u) {
        bw_dbeta[ch] = r.x;
        bw_dgamma[ch] = r.y;
    }
}

@group(0) @binding(1) var<storage, read> bw_x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bw_dy4: array<vec4<f32>>;

@compute @workgroup_size(WG_TREE)
fn bn_backward_reduce4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ch = wid.x;
    let t = lid.x;
    let hw4 = p.hw / 4u;
    let m4 = p.n * hw4;
    let mean = vec4<f32>(bw_mean[ch]);
    let invstd = vec4<f32>(bw_invstd[ch]);
    var sd = 0.0;
    var sdx = 0.0;
    for (var i = t; i < m4; i = i + WG_TREE) {
        let b = udiv(i, p.div_hw4);
        let at = (b * p.c + ch) * hw4 + (i - b * hw4);
        let dy = bw_dy4[at];
        sd = sd + hsum(dy);
        sdx = sdx + hsum(dy * ((bw_x4[at] - mean) * invstd));
    }
    let r = tree_sum2(t, sd, sdx);
    if (t == 0u) {
        bw_dbeta[ch] = r.x;
        bw_dgamma[ch] = r.y;
    }
}

@group(0) @binding(1) var<storage, read> bx_x: array<f32>;
@group(0) @binding(2) var<storage, read> bx_dy: array<f32>;
@group(0) @binding(3) var<storage, read> bx_gamma: array<f32>;
@group(0) @binding(4) var<storage, read> bx_mean: array<f32>;
@group(0) @binding(5) var<storage, read> bx_invstd: array<f32>;
@group(0) @binding(6) var<storage, read> bx_dgamma: array<f32>;
@group(0) @binding(7) var<storage, read> bx_dbeta: array<f32>;
@group(0) @binding(8) var<storage, read_write> bx_dx: array<f32>;

@compute @workgroup_size(256)
fn bn_backward_dx(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let px = wid.x * 256u + lid.x;
    if (px >= p.hw) { return; }
    let ch = wid.y;
    let i = (wid.z * p.c + ch) * p.hw + px;
    let invstd = bx_invstd[ch];
    let scale = bx_gamma[ch] * invstd;
    var dx = scale * bx_dy[i];
    if (p.training == 1u) {
        let m = f32(p.n * p.hw);
        let xhat = (bx_x[i] - bx_mean[ch]) * invstd;
        dx = scale * (bx_dy[i] - bx_dbeta[ch] / m - xhat * bx_dgamma[ch] / m);
    }
    bx_dx[i] = dx;
}

// ---- invstd from running variance (inference-mode backward) ----
@group(0) @binding(1) var<storage, read> iv_var: array<f32>;
@group(0) @binding(2) var<storage, read_write> iv_out: array<f32>;

@compute @workgroup_size(64)
fn bn_invstd(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x < p.c) { iv_out[gid.x] = 1.0 / sqrt(iv_var[gid.x] + p.eps); }
}
