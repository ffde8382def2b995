// gather and scatter along an axis. Data is viewed as [outer, len, inner],
// the (flattened) indices as [k_count]; out-of-range indices read 0 (gather)
// or are skipped (scatter). Negative i32 indices count from the end.
// Dtype-blind for 32-bit data (moved as u32 words); scatter-add is f32, i32
// or u32 arithmetic chosen by DT.
//!include common

struct Params {
    outer: u32,
    len: u32,
    inner: u32,
    k_count: u32,
    n: u32,          // elements of the output
    signed_idx: u32, // 1 when indices are i32
    k0: u32,         // scatter: this dispatch's indices k0..k1 (llvmpipe's loop
    k1: u32,         // budget, see kernel.rs LOOP_BUDGET); later chunks add to the output
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> data: array<u32>;
@group(0) @binding(2) var<storage, read> idx: array<u32>;
@group(0) @binding(3) var<storage, read_write> gather_out: array<u32>;
@group(0) @binding(3) var<storage, read> updates: array<u32>;
@group(0) @binding(4) var<storage, read_write> scatter_out: array<u32>;

const WG: u32 = 256u;
// scatter: 0 = assign (last index wins), 1 = add in index order.
override ADD: u32 = 0u;
// scatter-add arithmetic: a DTypeCode (DTYPE_F32, DTYPE_U32 or DTYPE_I32; src/shader_codes.rs).
override DT: u32 = 0u;

// Index k resolved against the axis length; 0xffffffff when out of range.
fn resolve(k: u32) -> u32 {
    return resolve_raw(idx[k]);
}

fn resolve_raw(raw: u32) -> u32 {
    if (p.signed_idx == 1u) {
        let s = bitcast<i32>(raw);
        let r = select(s, s + i32(p.len), s < 0);
        if ((r < 0) | (r >= i32(p.len))) { return 0xffffffffu; }
        return u32(r);
    }
    if (raw >= p.len) { return 0xffffffffu; }
    return raw;
}

@compute @workgroup_size(WG)
fn gather_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n) { return; }
    let inner = o % p.inner;
    let k = (o / p.inner) % p.k_count;
    let outer = o / (p.inner * p.k_count);
    let j = resolve(k);
    var v = 0u;
    if (j != 0xffffffffu) {
        v = data[(outer * p.len + j) * p.inner + inner];
    }
    gather_out[o] = v;
}

fn add_bits(a: u32, b: u32) -> u32 {
    switch DT {
        case DTYPE_F32: { return bitcast<u32>(bitcast<f32>(a) + bitcast<f32>(b)); }
        case DTYPE_U32, DTYPE_I32, default: { return a + b; } // two's complement: the same for i32 and u32
    }
}

// One invocation per output element; it visits every index in order, so the
// result does not depend on scheduling (cost: output elements x indices).
@compute @workgroup_size(WG)
fn scatter_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n) { return; }
    let inner = o % p.inner;
    let j = (o / p.inner) % p.len;
    let outer = o / (p.inner * p.len);
    var v = select(scatter_out[o], data[o], p.k0 == 0u);
    for (var k = p.k0; k < p.k1; k = k + 1u) {
        if (resolve(k) == j) {
            let u = updates[(outer * p.k_count + k) * p.inner + inner];
            if (ADD == 1u) {
                v = add_bits(v, u);
            } else {
                v = u;
            }
        }
    }
    scatter_out[o] = v;
}

// ---- scatter-add over sorted indices --------------------------------------
// order: original index positions sorted stably by target; start/end: each
// target's segment of order. Sums in index order, like scatter_main.
@group(0) @binding(1) var<storage, read> sa_data: array<u32>;
@group(0) @binding(2) var<storage, read> sa_order: array<u32>;
@group(0) @binding(3) var<storage, read> sa_updates: array<u32>;
@group(0) @binding(4) var<storage, read> sa_start: array<u32>;
@group(0) @binding(5) var<storage, read> sa_end: array<u32>;
@group(0) @binding(6) var<storage, read_write> sa_out: array<u32>;

@compute @workgroup_size(WG)
fn scatter_add_sorted(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n) { return; }
    let inner = o % p.inner;
    let j = (o / p.inner) % p.len;
    let outer = o / (p.inner * p.len);
    var v = select(sa_out[o], sa_data[o], p.k0 == 0u);
    let s0 = sa_start[j] + p.k0;
    let s1 = min(sa_end[j], sa_start[j] + p.k1);
    for (var s = s0; s < s1; s = s + 1u) {
        v = add_bits(v, sa_updates[(outer * p.k_count + sa_order[s]) * p.inner + inner]);
    }
    sa_out[o] = v;
}

// ---- scatter backward (reduction none) ----------------------------------
// winners[j] = 1 + the last index position k writing target j, 0 if none.
@group(0) @binding(1) var<storage, read> sw_idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> sw_winners: array<u32>;

@compute @workgroup_size(WG)
fn scatter_winners(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = linear_index(gid, nwg, WG);
    if (j >= p.len) { return; }
    var w = select(sw_winners[j], 0u, p.k0 == 0u);
    for (var k = p.k0; k < p.k1; k = k + 1u) {
        w = select(w, k + 1u, resolve_raw(sw_idx[k]) == j);
    }
    sw_winners[j] = w;
}

@group(0) @binding(1) var<storage, read> sb_winners: array<u32>;
@group(0) @binding(2) var<storage, read> sb_dy: array<f32>;
@group(0) @binding(3) var<storage, read_write> sb_d_data: array<f32>;

@compute @workgroup_size(WG)
fn scatter_backward_data(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n) { return; }
    let j = (o / p.inner) % p.len;
    sb_d_data[o] = select(sb_dy[o], 0.0, sb_winners[j] != 0u);
}

@group(0) @binding(1) var<storage, read> su_idx: array<u32>;
@group(0) @binding(2) var<storage, read> su_winners: array<u32>;
@group(0) @binding(3) var<storage, read> su_dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> su_d_upd: array<f32>;

@compute @workgroup_size(WG)
fn scatter_backward_updates(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n) { return; }
    let inner = o % p.inner;
    let k = (o / p.inner) % p.k_count;
    let outer = o / (p.inner * p.k_count);
    let j = resolve_raw(su_idx[k]);
    var v = 0.0;
    if (j != 0xffffffffu) {
        if (su_winners[j] == k + 1u) {
            v = su_dy[(outer * p.len + j) * p.inner + inner];
        }
    }
    su_d_upd[o] = v;
}

// ---- one_hot ----------------------------------------------------------------
// p.len = classes; out[k * classes + c] = (idx[k] == c).
@group(0) @binding(1) var<storage, read> oh_idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> oh_out: array<f32>;

@compute @workgroup_size(WG)
fn one_hot(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n) { return; }
    let c = o % p.len;
    // Negative or too large: a zero row (labels use -1 for "ignore"), unlike gather.
    let raw = oh_idx[o / p.len];
    let neg = (p.signed_idx == 1u) & (bitcast<i32>(raw) < 0);
    oh_out[o] = select(0.0, 1.0, (raw == c) & !neg);
}
