// Squeeze-and-Excitation's gate in one kernel (src/ops/se.rs): for each
// sample, pooled = mean_hw(x) and gate = sigmoid(W2 relu(W1 pooled + b1) + b2)
// with W1 [S, C], W2 [C, S]; and its gradients in two kernels. Sums over
// channels and hidden units run in index order in f32, as the CPU reference;
// `SeGate::fits` keeps every loop under llvmpipe's loop budget.
//!include common
//!include elementwise_math

struct Params {
    n: u32,
    c: u32,
    s: u32,
    hw: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

const SE_WG: u32 = 64u;
const MAX_CHANNELS: u32 = 1024u;

@group(0) @binding(2) var<storage, read> w1: array<f32>;
@group(0) @binding(3) var<storage, read> b1: array<f32>;
@group(0) @binding(4) var<storage, read> w2: array<f32>;
@group(0) @binding(5) var<storage, read> b2: array<f32>;

// relu that keeps NaN (as the elementwise op).
fn relu_nan(u: f32) -> f32 {
    return select(u, 0.0, u < 0.0);
}

// ---- forward: one workgroup per sample. The lanes pool 16 channels at a
// time: lane t sums elements t, t + 64, ... of each (the 8 lanes of a SIMD
// group read 8 neighbours), one barrier, then lane i < 16 adds the 64
// partials of its channel in order: two barriers per 16 channels (a tree
// per channel cost six, and llvmpipe's barriers are coroutine switches).
// Then lane j computes hidden unit j and lane i the gate of channel i ----
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(6) var<storage, read_write> gate_out: array<f32>;
@group(0) @binding(7) var<storage, read_write> pooled_out: array<f32>;
const POOL_CHANNELS: u32 = 16u;
var<workgroup> wg_pooled: array<f32, MAX_CHANNELS>;
var<workgroup> wg_hidden: array<f32, MAX_CHANNELS>;
var<workgroup> partial: array<f32, 1024>;  // POOL_CHANNELS x SE_WG

@compute @workgroup_size(64)
fn se_gate(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let k = wid.x + wid.y * nwg.x;
    if (k >= p.n) { return; }
    let t = lid.x;
    for (var i0 = 0u; i0 < p.c; i0 = i0 + POOL_CHANNELS) {
        for (var q = 0u; q < POOL_CHANNELS; q = q + 1u) {
            var acc = 0.0;
            if (i0 + q < p.c) {
                let row = (k * p.c + i0 + q) * p.hw;
                for (var e = t; e < p.hw; e = e + SE_WG) {
                    acc = acc + x[row + e];
                }
            }
            partial[q * SE_WG + t] = acc;
        }
        workgroupBarrier();
        if ((t < POOL_CHANNELS) & (i0 + t < p.c)) {
            var sum = 0.0;
            for (var l = 0u; l < SE_WG; l = l + 1u) {
                sum = sum + partial[t * SE_WG + l];
            }
            let mean = sum / f32(p.hw);
            wg_pooled[i0 + t] = mean;
            pooled_out[k * p.c + i0 + t] = mean;
        }
        workgroupBarrier();
    }
    for (var j = t; j < p.s; j = j + SE_WG) {
        var acc = 0.0;
        for (var i = 0u; i < p.c; i = i + 1u) {
            acc = acc + w1[j * p.c + i] * wg_pooled[i];
        }
        wg_hidden[j] = relu_nan(acc + b1[j]);
    }
    workgroupBarrier();
    for (var i = t; i < p.c; i = i + SE_WG) {
        var acc = 0.0;
        for (var j = 0u; j < p.s; j = j + 1u) {
            acc = acc + w2[i * p.s + j] * wg_hidden[j];
        }
        gate_out[k * p.c + i] = sigmoid(acc + b2[i]);
    }
}

// ---- backward, a lane per sample: the hidden units h (recomputed), the
// gate's pre-activation gradient dz2 = dg g (1 - g), the hidden gradient
// dz1 = (W2^T dz2) where h > 0, and d pooled = W1^T dz1. Scratch: h [N, S],
// dz1 [N, S], dz2 [N, C] from 0, N S, 2 N S ----
@group(0) @binding(1) var<storage, read> pooled: array<f32>;
@group(0) @binding(6) var<storage, read> d_gate: array<f32>;
@group(0) @binding(7) var<storage, read_write> d_pooled: array<f32>;
@group(0) @binding(8) var<storage, read_write> work: array<f32>;

@compute @workgroup_size(64)
fn se_backward_samples(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_index(gid, nwg, SE_WG);
    if (k >= p.n) { return; }
    let c = p.c;
    let s = p.s;
    let at_dz1 = p.n * s;
    let at_dz2 = 2u * p.n * s;
    for (var j = 0u; j < s; j = j + 1u) {
        var acc = 0.0;
        for (var i = 0u; i < c; i = i + 1u) {
            acc = acc + w1[j * c + i] * pooled[k * c + i];
        }
        work[k * s + j] = relu_nan(acc + b1[j]);
    }
    for (var i = 0u; i < c; i = i + 1u) {
        var acc = 0.0;
        for (var j = 0u; j < s; j = j + 1u) {
            acc = acc + w2[i * s + j] * work[k * s + j];
        }
        let g = sigmoid(acc + b2[i]);
        work[at_dz2 + k * c + i] = d_gate[k * c + i] * (g * (1.0 - g));
    }
    for (var j = 0u; j < s; j = j + 1u) {
        var dh = 0.0;
        for (var i = 0u; i < c; i = i + 1u) {
            dh = dh + w2[i * s + j] * work[at_dz2 + k * c + i];
        }
        work[at_dz1 + k * s + j] = select(0.0, dh, work[k * s + j] > 0.0);
    }
    for (var i = 0u; i < c; i = i + 1u) {
        var acc = 0.0;
        for (var j = 0u; j < s; j = j + 1u) {
            acc = acc + w1[j * c + i] * work[at_dz1 + k * s + j];
        }
        d_pooled[k * c + i] = acc;
    }
}

// ---- backward, a lane per weight: d W1 (S C), d b1 (S), d W2 (C S),
// d b2 (C), each a sum over the samples in order ----
@group(0) @binding(2) var<storage, read> bw_work: array<f32>;
@group(0) @binding(3) var<storage, read_write> d_w1: array<f32>;
@group(0) @binding(4) var<storage, read_write> d_b1: array<f32>;
@group(0) @binding(5) var<storage, read_write> d_w2: array<f32>;
@group(0) @binding(6) var<storage, read_write> d_b2: array<f32>;

@compute @workgroup_size(64)
fn se_backward_weights(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, SE_WG);
    let n = p.n;
    let c = p.c;
    let s = p.s;
    let at_dz1 = n * s;
    let at_dz2 = 2u * n * s;
    var acc = 0.0;
    if (e < s * c) {
        let j = e / c;
        let i = e % c;
        for (var k = 0u; k < n; k = k + 1u) { acc = acc + bw_work[at_dz1 + k * s + j] * pooled[k * c + i]; }
        d_w1[e] = acc;
    } else if (e < s * c + s) {
        let j = e - s * c;
        for (var k = 0u; k < n; k = k + 1u) { acc = acc + bw_work[at_dz1 + k * s + j]; }
        d_b1[j] = acc;
    } else if (e < 2u * s * c + s) {
        let f = e - s * c - s;
        let i = f / s;
        let j = f % s;
        for (var k = 0u; k < n; k = k + 1u) { acc = acc + bw_work[at_dz2 + k * c + i] * bw_work[k * s + j]; }
        d_w2[f] = acc;
    } else if (e < 2u * s * c + s + c) {
        let i = e - 2u * s * c - s;
        for (var k = 0u; k < n; k = k + 1u) { acc = acc + bw_work[at_dz2 + k * c + i]; }
        d_b2[i] = acc;
    }
}
