// Optimizer updates, in place: each invocation updates one parameter element
// and its optimizer state, following torch.optim's formulas (see
// src/ops/optim.rs). `hyper` holds [learning rate, gradient scale]; the scale
// carries gradient-norm clipping; `step` is the 1-based step count; `bias`
// holds Adam's bias corrections (1 - beta1^t, 1 - beta2^t), computed once per
// step by step_increment (WGSL's pow lost 2e-5 at beta2 = 0.999, t = 1000).
//!include common
//!include philox

struct Params {
    n: u32,
    nesterov: u32,
    decoupled: u32,
    _pad: u32,
    beta1: f32,      // SGD: momentum
    beta2: f32,      // SGD: dampening
    eps: f32,
    weight_decay: f32,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> grad: array<f32>;
@group(0) @binding(2) var<storage, read> step: array<u32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> hyper: array<f32>;
@group(0) @binding(5) var<storage, read_write> param: array<f32>;
@group(0) @binding(6) var<storage, read_write> m1: array<f32>;
@group(0) @binding(7) var<storage, read_write> m2: array<f32>;

const WG: u32 = 256u;

@compute @workgroup_size(WG)
fn adam_update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let lr = hyper[0];
    var w = param[i];
    var g = grad[i] * hyper[1];
    if (p.decoupled == 1u) {
        w = w * (1.0 - lr * p.weight_decay);
    } else {
        g = g + p.weight_decay * w;
    }
    let m = p.beta1 * m1[i] + (1.0 - p.beta1) * g;
    let v = p.beta2 * m2[i] + (1.0 - p.beta2) * g * g;
    let denom = sqrt(v) / sqrt(bias[1]) + p.eps;
    m1[i] = m;
    m2[i] = v;
    param[i] = w - (lr / bias[0]) * (m / denom);
}

@compute @workgroup_size(WG)
fn adamax_update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let lr = hyper[0];
    let w = param[i];
    let g = grad[i] * hyper[1] + p.weight_decay * w;
    let m = p.beta1 * m1[i] + (1.0 - p.beta1) * g;
    let u = max(p.beta2 * m2[i], abs(g) + p.eps);
    m1[i] = m;
    m2[i] = u;
    param[i] = w - (lr / bias[0]) * (m / u);
}

// SGD without momentum: no buffer.
@compute @workgroup_size(WG)
fn sgd_plain_update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let w = param[i];
    param[i] = w - hyper[0] * (grad[i] * hyper[1] + p.weight_decay * w);
}

// SGD with momentum (beta1) and dampening (beta2); m1 is the momentum buffer.
@compute @workgroup_size(WG)
fn sgd_update(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let lr = hyper[0];
    let w = param[i];
    var g = grad[i] * hyper[1] + p.weight_decay * w;
    if (p.beta1 != 0.0) {
        var buf = g;
        if (step[0] > 1u) {
            buf = p.beta1 * m1[i] + (1.0 - p.beta2) * g;
        }
        m1[i] = buf;
        g = select(buf, g + p.beta1 * buf, p.nesterov == 1u);
    }
    param[i] = w - lr * g;
}

// The step counter, in place, and this step's bias corrections
// (1 - beta1^t, 1 - beta2^t) (lane 0 of one workgroup).
@group(0) @binding(1) var<storage, read_write> counter: array<u32>;
@group(0) @binding(2) var<storage, read_write> bias_out: array<f32>;

// 1 - b^n as -expm1(n ln b): the RNG's portable ln keeps its relative
// accuracy next to 1 (WGSL's log may be 2^-21 off in absolute terms there),
// and Kahan's expm1 avoids the cancellation of 1 - b^n for small n (plain pow
// lost 2e-5 at 0.999^1000, repeated squaring as much).
fn one_minus_pow(b: f32, n: u32) -> f32 {
    if (n == 0u) { return 0.0; }
    if (b <= 0.0) { return 1.0; }
    let x = f32(n) * portable_ln(b, 1.0);
    let u = exp(x);
    if (u == 1.0) { return -x; }
    let um1 = u - 1.0;
    if (um1 == -1.0) { return 1.0; }
    return -(um1 * x / portable_ln(u, 1.0));
}

@compute @workgroup_size(64)
fn step_increment(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x == 0u) {
        let t = counter[0] + 1u;
        counter[0] = t;
        bias_out[0] = one_minus_pow(p.beta1, t);
        bias_out[1] = one_minus_pow(p.beta2, t);
    }
}

// ---- sum of squares (the squared global gradient norm) -------------------
// Pass 1: each workgroup sums 4096 elements (SUM_SQUARES_CHUNK): lane l adds
// x[base + j 256 + l]^2 for j = 0..15 in order, then the lanes' sums meet in
// a fixed tree. Pass 2: one workgroup sums the partial sums the same way.
// Deterministic: the order never depends on timing.
@group(0) @binding(1) var<storage, read> ss_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> ss_out: array<f32>;
var<workgroup> ss_tree: array<f32, 256>;

fn ss_reduce(lid: u32, v: f32) -> f32 {
    ss_tree[lid] = v;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half = half / 2u) {
        if (lid < half) {
            ss_tree[lid] = ss_tree[lid] + ss_tree[lid + half];
        }
        workgroupBarrier();
    }
    return ss_tree[0];
}

@compute @workgroup_size(256)
fn sum_squares_partial(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let w = wid.x + wid.y * nwg.x;
    let base = w * 4096u + lid.x;
    var acc = 0.0;
    for (var j = 0u; j < 16u; j = j + 1u) {
        let i = base + j * 256u;
        let x = select(0.0, ss_in[min(i, p.n - 1u)], i < p.n);
        acc = acc + x * x;
    }
    let total = ss_reduce(lid.x, acc);
    // Grids folded into y may have a few workgroups past the last chunk.
    if ((lid.x == 0u) & (w < max((p.n + 4095u) / 4096u, 1u))) {
        ss_out[w] = total;
    }
}

@compute @workgroup_size(256)
fn sum_squares_final(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    for (var i = lid.x; i < p.n; i = i + 256u) {
        acc = acc + ss_in[i];
    }
    let total = ss_reduce(lid.x, acc);
    if (lid.x == 0u) {
        ss_out[0] = total;
    }
}
