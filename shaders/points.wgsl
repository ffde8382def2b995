// Point-cloud operators (PointNet++ family): farthest point sampling, brute
// force kNN and ball query, grouping, three-nearest interpolation, random
// sampling without replacement. The spatial-grid kNN / ball query for large
// clouds live in spatial_grid.wgsl.
//
// Distances are squared Euclidean, computed as ((dx dx) one + (dy dy) one) +
// (dz dz) one with `one` a runtime 1.0, so no compiler fusion can make the
// GPU's distances differ from the CPU reference's: index results are exact.
//!include common
//!include philox
//!include topk

const NONE_IDX: u32 = 0xffffffffu;

struct Params {
    b: u32,          // batch
    n: u32,          // points per cloud
    m: u32,          // queries (or samples) per cloud
    k: u32,          // neighbours / samples per query
    radius2: f32,
    one: f32,
    has_count: u32,  // 1: count[b] valid points per cloud
    c: u32,          // feature channels
    seed_lo: u32,
    seed_hi: u32,
    stream: u32,
    j0: u32,         // this dispatch's chunk: points j0..j1 (kNN, ball query) or FPS steps
    j1: u32,
    first: u32,      // 1 on the first chunk
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

// Every loop here is bounded per dispatch: llvmpipe ends all loops of an
// invocation once 65535 iterations have run in total (gallivm's loop
// limiter), silently. Long scans are split into chunks, one dispatch each,
// carrying their state in the output buffers.

fn d2(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = a - b;
    return ((d.x * d.x) * p.one + (d.y * d.y) * p.one) + (d.z * d.z) * p.one;
}

@group(0) @binding(1) var<storage, read> pts: array<f32>;
@group(0) @binding(2) var<storage, read> count: array<u32>;

// The kNN ranking distance: NaN ranks as +inf (then by index).
fn rank_d2(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = d2(a, b);
    return select(d, bitcast<f32>(0x7f800000u), is_nan(d));
}

fn point(b: u32, i: u32) -> vec3<f32> {
    let at = (b * p.n + i) * 3u;
    return vec3<f32>(pts[at], pts[at + 1u], pts[at + 2u]);
}

fn valid_count(b: u32) -> u32 {
    return select(p.n, min(count[b], p.n), p.has_count == 1u);
}

// ---- farthest point sampling: one workgroup per cloud, steps j0..j1 per dispatch ----
// State per cloud in structure-of-arrays form, [x | y | z | distance to the
// chosen set], each n4 = ceil(n / 4) vec4s: every lane loads four points per
// component at once (3x faster on llvmpipe than one point per iteration,
// whose loads became gathers). Padding slots hold distance -1: never chosen.
@group(0) @binding(3) var<storage, read_write> fps_soa: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> fps_out: array<u32>;
const FPS_WG: u32 = 64u;
var<workgroup> red_d: array<f32, FPS_WG>;
var<workgroup> red_i: array<u32, FPS_WG>;

// Start at index 0; each step takes the point farthest from the chosen set
// (ties: lowest index); slots beyond the valid count repeat index 0. The
// chosen set's distances persist in fps_soa between dispatches; the last
// dispatch (j1 == m) fills the slots beyond the valid count.
@compute @workgroup_size(FPS_WG)
fn fps(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let nv = valid_count(b);
    let n4 = (p.n + 3u) / 4u;
    let nv4 = (nv + 3u) / 4u;
    let xs = b * 4u * n4;
    let ys = xs + n4;
    let zs = ys + n4;
    let ds = zs + n4;
    if (p.first == 1u) {
        for (var j = t; j < nv4; j = j + FPS_WG) {
            var c = array<vec3<f32>, 4>();
            var d = vec4<f32>(-1.0);
            for (var e = 0u; e < 4u; e = e + 1u) {
                let i = 4u * j + e;
                c[e] = point(b, min(i, nv - 1u));
                d[e] = select(-1.0, bitcast<f32>(0x7f800000u), i < nv);
            }
            fps_soa[xs + j] = vec4<f32>(c[0].x, c[1].x, c[2].x, c[3].x);
            fps_soa[ys + j] = vec4<f32>(c[0].y, c[1].y, c[2].y, c[3].y);
            fps_soa[zs + j] = vec4<f32>(c[0].z, c[1].z, c[2].z, c[3].z);
            fps_soa[ds + j] = d;
        }
        if (t == 0u) { fps_out[b * p.m] = 0u; }
    }
    storageBarrier();
    workgroupBarrier();
    // The last chosen point: from the previous dispatch, or index 0.
    var sel = select(fps_out[b * p.m + max(p.j0, 1u) - 1u], 0u, p.first == 1u);
    let steps = min(p.j1, nv);
    for (var s = max(p.j0, 1u); s < steps; s = s + 1u) {
        let q = point(b, sel);
        // Per lane and vector component the farthest so far; strict, and each
        // component sees its points in index order, so ties keep the lowest.
        var best4 = vec4<f32>(-1.0);
        var idx4 = vec4<u32>(0u);
        for (var j = t; j < nv4; j = j + FPS_WG) {
            let dx = fps_soa[xs + j] - vec4<f32>(q.x);
            let dy = fps_soa[ys + j] - vec4<f32>(q.y);
            let dz = fps_soa[zs + j] - vec4<f32>(q.z);
            let d = min(fps_soa[ds + j], ((dx * dx) * p.one + (dy * dy) * p.one) + (dz * dz) * p.one);
            fps_soa[ds + j] = d;
            let better = d > best4;
            best4 = select(best4, d, better);
            idx4 = select(idx4, vec4<u32>(4u * j) + vec4<u32>(0u, 1u, 2u, 3u), better);
        }
        var best = best4.x;
        var best_i = idx4.x;
        for (var e = 1u; e < 4u; e = e + 1u) {
            let better = (best4[e] > best) | ((best4[e] == best) & (idx4[e] < best_i));
            best = select(best, best4[e], better);
            best_i = select(best_i, idx4[e], better);
        }
        red_d[t] = best;
        red_i[t] = best_i;
        workgroupBarrier();
        for (var w = FPS_WG / 2u; w > 0u; w = w / 2u) {
            if (t < w) {
                let od = red_d[t + w];
                let oi = red_i[t + w];
                if ((od > red_d[t]) | ((od == red_d[t]) & (oi < red_i[t]))) {
                    red_d[t] = od;
                    red_i[t] = oi;
                }
            }
            workgroupBarrier();
        }
        sel = red_i[0];
        if (t == 0u) { fps_out[b * p.m + s] = sel; }
        workgroupBarrier();
    }
    if (p.j1 == p.m) {
        for (var s = max(nv, 1u) + t; s < p.m; s = s + FPS_WG) {
            fps_out[b * p.m + s] = 0u;
        }
    }
}

// ---- kNN, brute force: one invocation per query ----
@group(0) @binding(3) var<storage, read> queries: array<f32>;
@group(0) @binding(4) var<storage, read_write> knn_idx: array<u32>;
@group(0) @binding(5) var<storage, read_write> knn_d2: array<f32>;

fn query(b: u32, i: u32) -> vec3<f32> {
    let at = (b * p.m + i) * 3u;
    return vec3<f32>(queries[at], queries[at + 1u], queries[at + 2u]);
}

// Writes the sorted list, repeating the last neighbour into unfilled slots;
// an empty cloud gives index 0 and distance +inf in every slot.
fn knn_store(o: u32) {
    let found = top_n;
    let last = max(found, 1u) - 1u;
    for (var s = 0u; s < p.k; s = s + 1u) {
        let src_slot = min(s, last);
        knn_idx[o * p.k + s] = select(0u, top_i_at(src_slot), found > 0u);
        knn_d2[o * p.k + s] = select(bitcast<f32>(0x7f800000u), top_d_at(src_slot), found > 0u);
    }
}

// The list of an earlier chunk: its length is where the first repeat starts
// (neighbours are distinct points; repeats are the filler).
fn knn_load(o: u32) {
    top_n = p.k;
    var prev = NONE_IDX;
    for (var s = 0u; s < p.k; s = s + 1u) {
        let i = knn_idx[o * p.k + s];
        topk_set(s, knn_d2[o * p.k + s], i, p.k);
        if ((s > 0u) & (top_n == p.k) & (i == prev)) { top_n = s; }
        prev = i;
    }
    // The bar of a list that is not full is never read (top_n < k admits all).
}

@compute @workgroup_size(64)
fn knn_brute(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= p.b * p.m) { return; }
    let b = o / p.m;
    let q = query(b, o % p.m);
    let nv = valid_count(b);
    topk_clear();
    if (p.first == 0u) { knn_load(o); }
    for (var j = p.j0; j < min(p.j1, nv); j = j + 1u) {
        topk_insert(rank_d2(point(b, j), q), j, p.k);
    }
    knn_store(o);
}

// ---- ball query, brute force: the first k points (index order) with d2 < r2 ----
@group(0) @binding(4) var<storage, read_write> bq_idx: array<u32>;
@group(0) @binding(5) var<storage, read_write> bq_count: array<u32>;

// Unfilled slots repeat the first hit; no hit: all slots 0, count 0. Earlier
// chunks left their hits in bq_idx and their number in bq_count.
@compute @workgroup_size(64)
fn ball_query_brute(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= p.b * p.m) { return; }
    let b = o / p.m;
    let q = query(b, o % p.m);
    let nv = valid_count(b);
    var found = select(bq_count[o], 0u, p.first == 1u);
    for (var j = p.j0; (j < min(p.j1, nv)) & (found < p.k); j = j + 1u) {
        if (d2(point(b, j), q) < p.radius2) {
            bq_idx[o * p.k + found] = j;
            found = found + 1u;
        }
    }
    let first_hit = bq_idx[o * p.k];
    for (var s = found; s < p.k; s = s + 1u) {
        bq_idx[o * p.k + s] = select(first_hit, 0u, found == 0u);
    }
    bq_count[o] = found;
}

// ---- group_points: grouped[b, c, m, j] = features[b, c, idx[b, m, j]] (0 when idx >= n) ----
@group(0) @binding(1) var<storage, read> g_feat: array<f32>;
@group(0) @binding(2) var<storage, read> g_idx: array<u32>;
@group(0) @binding(3) var<storage, read_write> g_out: array<f32>;

@compute @workgroup_size(256)
fn group_points(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    let mk = p.m * p.k;
    if (o >= p.b * p.c * mk) { return; }
    let b = o / (p.c * mk);
    let bc = o / mk;
    let slot = o % mk;
    let i = g_idx[b * mk + slot];
    g_out[o] = select(0.0, g_feat[bc * p.n + min(i, p.n - 1u)], i < p.n);
}

// ---- three_interpolate: out[b, c, m] = sum_j w[b, m, j] features[b, c, idx[b, m, j]] ----
@group(0) @binding(3) var<storage, read> ti_w: array<f32>;

@compute @workgroup_size(256)
fn three_interpolate(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.c * p.m) { return; }
    let b = o / (p.c * p.m);
    let bc = o / p.m;
    let m = o % p.m;
    var acc = 0.0;
    for (var j = 0u; j < 3u; j = j + 1u) {
        let s = (b * p.m + m) * 3u + j;
        let i = g_idx[s];
        let f = select(0.0, g_feat[bc * p.n + min(i, p.n - 1u)], i < p.n);
        acc = acc + (ti_w[s] * f) * p.one;
    }
    ti_out[o] = acc;
}
@group(0) @binding(4) var<storage, read_write> ti_out: array<f32>;

// ---- backward of both: a CSR of the index slots sorted by target point ----
// seg_start/seg_end[b * n + i] delimit the sorted slots that read point i;
// the slots hold flat positions (b * m + m_i) * k + j in increasing order, so
// each sum runs in index order: deterministic, no float atomics. Dispatch
// chunks take segment positions j0..j1 (the loop budget) and add to the sum
// of the chunks before.
@group(0) @binding(1) var<storage, read> bw_dy: array<f32>;
@group(0) @binding(2) var<storage, read> bw_slots: array<u32>;
@group(0) @binding(3) var<storage, read> bw_start: array<u32>;
@group(0) @binding(4) var<storage, read> bw_end: array<u32>;
@group(0) @binding(5) var<storage, read> bw_w: array<f32>;
@group(0) @binding(6) var<storage, read_write> bw_out: array<f32>;
@group(0) @binding(5) var<storage, read_write> bw_group_out: array<f32>;

// d features [b, c, i] = sum over slots s reading i of dy[b, c, s] (group_points).
@compute @workgroup_size(256)
fn group_points_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.c * p.n) { return; }
    let b = o / (p.c * p.n);
    let c = (o / p.n) % p.c;
    let key = b * p.n + o % p.n;
    let mk = p.m * p.k;
    var acc = select(bw_group_out[o], 0.0, p.first == 1u);
    let end = min(bw_end[key], bw_start[key] + p.j1);
    for (var s = bw_start[key] + p.j0; s < end; s = s + 1u) {
        let slot = bw_slots[s] - b * mk;
        acc = acc + bw_dy[(b * p.c + c) * mk + slot];
    }
    bw_group_out[o] = acc;
}

// d features [b, c, i] = sum over slots (m, j) reading i of w[b, m, j] dy[b, c, m] (three_interpolate).
@compute @workgroup_size(256)
fn three_interpolate_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.c * p.n) { return; }
    let b = o / (p.c * p.n);
    let c = (o / p.n) % p.c;
    let key = b * p.n + o % p.n;
    var acc = select(bw_out[o], 0.0, p.first == 1u);
    let end = min(bw_end[key], bw_start[key] + p.j1);
    for (var s = bw_start[key] + p.j0; s < end; s = s + 1u) {
        let slot = bw_slots[s];
        let m = (slot / 3u) % p.m;
        acc = acc + (bw_w[slot] * bw_dy[(b * p.c + c) * p.m + m]) * p.one;
    }
    bw_out[o] = acc;
}

// Keys of the CSR: slot s of cloud b reading point i gets key b * n + i;
// out-of-range indices get b_total * n (no segment).
@group(0) @binding(1) var<storage, read> key_idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> key_out: array<u32>;

@compute @workgroup_size(256)
fn slot_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    let mk = p.m * p.k;
    if (s >= p.b * mk) { return; }
    let i = key_idx[s];
    key_out[s] = select(p.b * p.n, (s / mk) * p.n + i, i < p.n);
}

// ---- random_sample: sort Philox keys per cloud, keep the first m ----
@group(0) @binding(1) var<storage, read> rs_count: array<u32>;
@group(0) @binding(2) var<storage, read_write> rs_keys: array<u32>;

fn rs_valid(b: u32) -> u32 {
    return select(p.n, min(rs_count[b], p.n), p.has_count == 1u);
}

// Key of point i of cloud b: Philox word b * n + i (the layout of src/rng.rs);
// points beyond the valid count get 0xffffffff and, the sort being stable
// and their indices larger, come after every valid point.
@compute @workgroup_size(256)
fn random_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.b * p.n) { return; }
    let b = e / p.n;
    let w = philox4x32_10(vec4<u32>(e / 4u, p.stream, 0u, 0u), vec2<u32>(p.seed_lo, p.seed_hi));
    rs_keys[e] = select(0xffffffffu, w[e % 4u], e % p.n < rs_valid(b));
}

@group(0) @binding(2) var<storage, read> rs_sorted: array<u32>;
@group(0) @binding(3) var<storage, read_write> rs_out: array<u32>;

// out[b, s] = the s-th point of the shuffled cloud; slots beyond the valid
// count repeat the first sample; an empty cloud gives 0.
@compute @workgroup_size(256)
fn random_finish(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.m) { return; }
    let b = o / p.m;
    let s = o % p.m;
    let nv = rs_valid(b);
    let first = rs_sorted[b * p.n];
    let pick = rs_sorted[b * p.n + min(s, p.n - 1u)];
    rs_out[o] = select(select(first, pick, s < nv), 0u, nv == 0u);
}

// ---- three_interpolate, gradient of the weights ----
// dw[b, m, j] = sum_c dy[b, c, m] features[b, c, idx[b, m, j]], summed over c in order.
@group(0) @binding(1) var<storage, read> wg_dy: array<f32>;
@group(0) @binding(2) var<storage, read> wg_feat: array<f32>;
@group(0) @binding(3) var<storage, read> wg_idx: array<u32>;
@group(0) @binding(4) var<storage, read_write> wg_out: array<f32>;

@compute @workgroup_size(256)
fn three_interpolate_weight_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    if (s >= p.b * p.m * 3u) { return; }
    let b = s / (p.m * 3u);
    let m = (s / 3u) % p.m;
    let i = wg_idx[s];
    var acc = 0.0;
    if (i < p.n) {
        for (var c = 0u; c < p.c; c = c + 1u) {
            acc = acc + (wg_dy[(b * p.c + c) * p.m + m] * wg_feat[(b * p.c + c) * p.n + i]) * p.one;
        }
    }
    wg_out[s] = acc;
}
