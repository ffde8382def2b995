// symmetric_kp_loss (SyMFM6D eq. 4.5) and its backward; see
// src/ops/symmetric_kp_loss.rs for the pinned behaviours and the limits the
// Rust side checks (the loop budget).
// Forward, deterministic without float atomics:
//   skl_point_errors: err[i, s] = sum_j sum_xyz |pred[i, j] - targets[i, s, j]|
//     for each point and valid slot (0 elsewhere), and the point's sort key
//     min(instance, I); the points are then sorted by key (sort.wgsl,
//     stable) into one segment of sorted positions per instance;
//   skl_reduce: one workgroup per instance; per block of 32 slots each lane
//     sums its share of the segment per slot (positions lane, lane + 64, ...),
//     lanes s < 32 add the 64 lane sums in lane order, lane 0 keeps the min.
// Backward: skl_counts (points per instance, one workgroup each), then
// skl_backward (one invocation per point).
//!include common

struct Params {
    n: u32,         // points
    m: u32,         // keypoints per point
    s: u32,         // symmetry slots
    instances: u32, // I
}
@group(0) @binding(0) var<uniform> p: Params;

const WG: u32 = 64u;
const SLOT_BLOCK: u32 = 32u;

// ---- forward 1: per point and slot ----
@group(0) @binding(1) var<storage, read> pe_pred: array<f32>;
@group(0) @binding(2) var<storage, read> pe_targets: array<f32>;
@group(0) @binding(3) var<storage, read> pe_instance: array<u32>;
@group(0) @binding(4) var<storage, read> pe_sym: array<u32>;
@group(0) @binding(5) var<storage, read_write> pe_err: array<f32>;
@group(0) @binding(6) var<storage, read_write> pe_keys: array<u32>;

// x (folded into y) over points, z over slots.
@compute @workgroup_size(WG)
fn skl_point_errors(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let s = gid.z;
    let inst = pe_instance[i];
    let slots = select(min(pe_sym[min(inst, p.instances - 1u)], p.s), 0u, inst >= p.instances);
    // Background points and invalid slots sum nothing: a loop bound of 0 rather than a branch around the loop.
    let m = select(0u, p.m, s < slots);
    let pb = i * p.m * 3u;
    let tb = (i * p.s + s) * p.m * 3u;
    var e = 0.0;
    for (var j = 0u; j < m; j = j + 1u) {
        let a = pb + 3u * j;
        let b = tb + 3u * j;
        let dx = abs(pe_pred[a] - pe_targets[b]);
        let dy = abs(pe_pred[a + 1u] - pe_targets[b + 1u]);
        let dz = abs(pe_pred[a + 2u] - pe_targets[b + 2u]);
        e = e + ((dx + dy) + dz);
    }
    pe_err[i * p.s + s] = e;
    if (s == 0u) { pe_keys[i] = min(inst, p.instances); }
}

// The same with M a multiple of 4: a (point, slot)'s 3 M values are 3 M / 4
// vec4s (on llvmpipe a vec4 load costs about two scalar ones, not four).
@group(0) @binding(1) var<storage, read> pe4_pred: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> pe4_targets: array<vec4<f32>>;

fn sum4(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

@compute @workgroup_size(WG)
fn skl_point_errors4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let s = gid.z;
    let inst = pe_instance[i];
    let slots = select(min(pe_sym[min(inst, p.instances - 1u)], p.s), 0u, inst >= p.instances);
    let q = (p.m >> 2u) * 3u;
    let qs = select(0u, q, s < slots);
    let pb = i * q;
    let tb = (i * p.s + s) * q;
    var e = 0.0;
    for (var j = 0u; j < qs; j = j + 1u) {
        e = e + sum4(abs(pe4_pred[pb + j] - pe4_targets[tb + j]));
    }
    pe_err[i * p.s + s] = e;
    if (s == 0u) { pe_keys[i] = min(inst, p.instances); }
}

// ---- forward 2: per instance ----
@group(0) @binding(1) var<storage, read> rd_err: array<f32>;
@group(0) @binding(2) var<storage, read> rd_order: array<u32>;
@group(0) @binding(3) var<storage, read> rd_start: array<u32>;
@group(0) @binding(4) var<storage, read> rd_end: array<u32>;
@group(0) @binding(5) var<storage, read> rd_sym: array<u32>;
@group(0) @binding(6) var<storage, read_write> rd_loss: array<f32>;
@group(0) @binding(7) var<storage, read_write> rd_choice: array<u32>;

var<workgroup> lane_sums: array<f32, 2048>; // SLOT_BLOCK x WG
var<workgroup> slot_sums: array<f32, SLOT_BLOCK>;

@compute @workgroup_size(WG)
fn skl_reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let inst = wid.x;
    let lane = lid.x;
    // With no points the sort never ran: every segment is empty.
    let empty = p.n == 0u;
    let start = select(rd_start[inst], 0u, empty);
    let end = select(rd_end[inst], 0u, empty);
    let slots = min(rd_sym[inst], p.s);
    var best = 0.0;
    var choice = 0u;
    // Blocks over all S slots (a uniform bound for the barriers); slots past the instance's count sum nothing.
    for (var s0 = 0u; s0 < p.s; s0 = s0 + SLOT_BLOCK) {
        let s1 = clamp(slots, s0, s0 + SLOT_BLOCK);
        for (var s = s0; s < s1; s = s + 1u) {
            var acc = 0.0;
            for (var q = start + lane; q < end; q = q + WG) {
                acc = acc + rd_err[rd_order[q] * p.s + s];
            }
            lane_sums[(s - s0) * WG + lane] = acc;
        }
        workgroupBarrier();
        if (lane < s1 - s0) {
            var t = 0.0;
            for (var l = 0u; l < WG; l = l + 1u) {
                t = t + lane_sums[lane * WG + l];
            }
            slot_sums[lane] = t;
        }
        workgroupBarrier();
        if (lane == 0u) {
            // Strictly lower wins (ties keep the lower slot); the first NaN beats every number.
            for (var s = s0; s < s1; s = s + 1u) {
                let t = slot_sums[s - s0];
                if ((s == 0u) | select(t < best, !is_nan(best), is_nan(t))) {
                    best = t;
                    choice = s;
                }
            }
        }
        workgroupBarrier();
    }
    if (lane == 0u) {
        let count = end - start;
        let none = (slots == 0u) | (count == 0u);
        rd_loss[inst] = select(best / f32(count * p.m), 0.0, none);
        rd_choice[inst] = select(choice, 0u, none);
    }
}

// ---- backward 1: points per instance ----
@group(0) @binding(1) var<storage, read> ct_instance: array<u32>;
@group(0) @binding(2) var<storage, read_write> ct_counts: array<u32>;

var<workgroup> lane_counts: array<u32, WG>;

@compute @workgroup_size(WG)
fn skl_counts(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let inst = wid.x;
    let lane = lid.x;
    var c = 0u;
    for (var i = lane; i < p.n; i = i + WG) {
        c = c + select(0u, 1u, ct_instance[i] == inst);
    }
    lane_counts[lane] = c;
    workgroupBarrier();
    if (lane == 0u) {
        var t = 0u;
        for (var l = 0u; l < WG; l = l + 1u) {
            t = t + lane_counts[l];
        }
        ct_counts[inst] = t;
    }
}

// ---- backward 2: d pred = g / (N_I M) sign(pred - targets[choice]) ----
@group(0) @binding(1) var<storage, read> bw_pred: array<f32>;
@group(0) @binding(2) var<storage, read> bw_targets: array<f32>;
@group(0) @binding(3) var<storage, read> bw_instance: array<u32>;
@group(0) @binding(4) var<storage, read> bw_sym: array<u32>;
@group(0) @binding(5) var<storage, read> bw_choice: array<u32>;
@group(0) @binding(6) var<storage, read> bw_counts: array<u32>;
@group(0) @binding(7) var<storage, read> bw_g: array<f32>;
@group(0) @binding(8) var<storage, read_write> bw_dpred: array<f32>;

@compute @workgroup_size(WG)
fn skl_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let inst = bw_instance[i];
    let at = min(inst, p.instances - 1u);
    let count = bw_counts[at];
    let live = (inst < p.instances) & (min(bw_sym[at], p.s) > 0u) & (count > 0u);
    let scale = bw_g[at] / f32(count * p.m);
    let c = min(bw_choice[at], p.s - 1u);
    let pb = i * p.m * 3u;
    let tb = (i * p.s + c) * p.m * 3u;
    for (var k = 0u; k < 3u * p.m; k = k + 1u) {
        let d = bw_pred[pb + k] - bw_targets[tb + k];
        // sign(0) = 0 as abs's backward; NaN compares false both ways, so it gives 0 too. The zero is a
        // constant, not scale * 0: llvmpipe's float math does not keep the sign of a zero product.
        let nonzero = (d > 0.0) | (d < 0.0);
        bw_dpred[pb + k] = select(0.0, select(-scale, scale, d > 0.0), live & nonzero);
    }
}
