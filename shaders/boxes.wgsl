// Rotated boxes (detection heads, dissertation ch. 3): exact BEV
// intersection by Sutherland-Hodgman clipping of one rectangle by the other,
// IoU in BEV and in 3D (z is the box centre), and greedy rotated NMS.
//!include common

const NONE: u32 = 0xffffffffu;

struct Params {
    n: u32,          // boxes a (NMS: boxes)
    m: u32,          // boxes b
    dims: u32,       // 5 (x, y, l, w, yaw) or 7 (x, y, z, l, w, h, yaw)
    _words: u32,
    threshold: f32,  // NMS IoU threshold
    max_out: u32,
    c0: u32,         // NMS: this dispatch's candidates c0..c1
    c1: u32,
    one: f32,
    first: u32,
    last: u32,
    _p0: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

//!include rect

// ---- IoU matrices: one invocation per pair ----
@group(0) @binding(1) var<storage, read> boxes_a: array<f32>;
@group(0) @binding(2) var<storage, read> boxes_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> iou_out: array<f32>;

fn box_value(from_a: bool, i: u32, k: u32) -> f32 {
    return select(boxes_b[i * p.dims + k], boxes_a[i * p.dims + k], from_a);
}

// Valid: positive sizes (l, w; h in 3D) and every value finite.
fn box_valid(from_a: bool, i: u32) -> bool {
    var ok = true;
    for (var k = 0u; k < p.dims; k = k + 1u) {
        ok = ok & is_finite(box_value(from_a, i, k));
    }
    let li = select(2u, 3u, p.dims == 7u);
    ok = ok & (box_value(from_a, i, li) > 0.0) & (box_value(from_a, i, li + 1u) > 0.0);
    return ok & ((p.dims == 5u) | (box_value(from_a, i, 5u) > 0.0));
}

// The power of two that brings the pair's largest magnitude (all values but
// the yaw) to [1, 2), as pair_scale in boxes.rs: exact, and no overflow.
fn pair_scale(i: u32, j: u32) -> f32 {
    var m = 0.0;
    for (var k = 0u; k + 1u < p.dims; k = k + 1u) {
        m = max(m, max(abs(box_value(true, i, k)), abs(box_value(false, j, k))));
    }
    let e = i32((bitcast<u32>(m) >> 23u)) - 127;
    return bitcast<f32>(u32(127 - e) << 23u);
}

fn box_rect(from_a: bool, i: u32, s: f32) -> Rect {
    let li = select(2u, 3u, p.dims == 7u);
    let v = box_value(from_a, i, 0u) * s;
    let y = box_value(from_a, i, 1u) * s;
    let l = box_value(from_a, i, li) * s;
    let w = box_value(from_a, i, li + 1u) * s;
    return rect(v, y, l, w, box_value(from_a, i, p.dims - 1u));
}

@compute @workgroup_size(64)
fn iou_matrix(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= p.n * p.m) { return; }
    let i = o / p.m;
    let j = o % p.m;
    if (!box_valid(true, i) | !box_valid(false, j)) {
        iou_out[o] = 0.0;
        return;
    }
    let s = pair_scale(i, j);
    let a = box_rect(true, i, s);
    let b = box_rect(false, j, s);
    var inter = intersection_area(a, b);
    var va = a.area;
    var vb = b.area;
    if (p.dims == 7u) {
        let za = boxes_a[i * 7u + 2u] * s;
        let ha = boxes_a[i * 7u + 5u] * s;
        let zb = boxes_b[j * 7u + 2u] * s;
        let hb = boxes_b[j * 7u + 5u] * s;
        let overlap = max(0.0, min(za + 0.5 * ha, zb + 0.5 * hb) - max(za - 0.5 * ha, zb - 0.5 * hb));
        inter = inter * overlap;
        va = va * ha;
        vb = vb * hb;
    }
    iou_out[o] = iou_of(inter, va, vb);
}

// ---- NMS ----
// Keys for the descending sort: NaN scores rank last (as -inf).
@group(0) @binding(1) var<storage, read> nk_scores: array<f32>;
@group(0) @binding(2) var<storage, read_write> nk_keys: array<f32>;

@compute @workgroup_size(256)
fn nms_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 256u);
    if (i >= p.n) { return; }
    let s = nk_scores[i];
    nk_keys[i] = select(s, bitcast<f32>(0xff800000u), is_nan(s));
}

// Boxes in score order as rectangles: 8 corner coordinates, the area, and
// the centre and radius of the circle through the corners.
@group(0) @binding(1) var<storage, read> ns_boxes: array<f32>;
@group(0) @binding(2) var<storage, read> ns_order: array<u32>;
@group(0) @binding(3) var<storage, read_write> ns_rects: array<f32>;

@compute @workgroup_size(256)
fn nms_rects(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    if (s >= p.n) { return; }
    let o = ns_order[s] * 5u;
    let r = rect(ns_boxes[o], ns_boxes[o + 1u], ns_boxes[o + 2u], ns_boxes[o + 3u], ns_boxes[o + 4u]);
    for (var k = 0u; k < 4u; k = k + 1u) {
        ns_rects[s * 12u + 2u * k] = r.c[k].x;
        ns_rects[s * 12u + 2u * k + 1u] = r.c[k].y;
    }
    ns_rects[s * 12u + 8u] = r.area;
    // The circle through the corners: far pairs are rejected by it alone.
    let c = 0.5 * (r.c[0] + r.c[2]);
    ns_rects[s * 12u + 9u] = c.x;
    ns_rects[s * 12u + 10u] = c.y;
    ns_rects[s * 12u + 11u] = 0.5 * length(r.c[0] - r.c[2]);
}

// ---- NMS's spatial blocks ----
// The candidates in Morton order of their circle centres, cut into blocks of
// 64 with the box around their circles: a kept candidate tests only the
// candidates of the blocks its circle can reach, instead of every later one.
const NMS_BLOCK: u32 = 64u;

fn finite2(v: vec2<f32>) -> bool {
    let e = bitcast<vec2<u32>>(v) & vec2<u32>(0x7f800000u);
    return all(e != vec2<u32>(0x7f800000u));
}

// The box of the finite circle centres (one workgroup).
@group(0) @binding(1) var<storage, read> nb_rects: array<f32>;
@group(0) @binding(2) var<storage, read_write> nb_bounds: array<vec4<f32>>;
var<workgroup> nb_lo: array<vec2<f32>, 256>;
var<workgroup> nb_hi: array<vec2<f32>, 256>;

@compute @workgroup_size(256)
fn nms_bounds(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    var lo = vec2<f32>(bitcast<f32>(0x7f800000u));
    var hi = -lo;
    for (var s = t; s < p.n; s = s + 256u) {
        let c = vec2<f32>(nb_rects[s * 12u + 9u], nb_rects[s * 12u + 10u]);
        if (finite2(c)) {
            lo = min(lo, c);
            hi = max(hi, c);
        }
    }
    nb_lo[t] = lo;
    nb_hi[t] = hi;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            nb_lo[t] = min(nb_lo[t], nb_lo[t + w]);
            nb_hi[t] = max(nb_hi[t], nb_hi[t + w]);
        }
        workgroupBarrier();
    }
    if (t == 0u) { nb_bounds[0] = vec4<f32>(nb_lo[0], nb_hi[0]); }
}

// 16 bits per axis interleaved; non-finite centres last.
@group(0) @binding(2) var<storage, read> nm_bounds: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> nm_keys: array<u32>;

fn spread16(v: u32) -> u32 {
    var x = v & 0xffffu;
    x = (x | (x << 8u)) & 0x00ff00ffu;
    x = (x | (x << 4u)) & 0x0f0f0f0fu;
    x = (x | (x << 2u)) & 0x33333333u;
    x = (x | (x << 1u)) & 0x55555555u;
    return x;
}

@compute @workgroup_size(256)
fn nms_morton(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    if (s >= p.n) { return; }
    let c = vec2<f32>(nb_rects[s * 12u + 9u], nb_rects[s * 12u + 10u]);
    var key = 0xffffffffu;
    if (finite2(c)) {
        let b = nm_bounds[0];
        let span = max(b.zw - b.xy, vec2<f32>(1e-30));
        let q = vec2<u32>(clamp((c - b.xy) / span * 65535.0, vec2<f32>(0.0), vec2<f32>(65535.0)));
        key = spread16(q.x) | (spread16(q.y) << 1u);
    }
    nm_keys[s] = key;
}

// One lane per block: its entries (centre, radius, sorted position) and the
// box around their circles; a block with a non-finite circle gets an
// unbounded box (always tested).
@group(0) @binding(2) var<storage, read> nb_morder: array<u32>;
@group(0) @binding(3) var<storage, read_write> nb_ent: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> nb_box: array<vec4<f32>>;

@compute @workgroup_size(64)
fn nms_blocks(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_index(gid, nwg, 64u);
    if (k >= p.m) { return; }
    let inf = bitcast<f32>(0x7f800000u);
    var lo = vec2<f32>(inf);
    var hi = -lo;
    var bad = false;
    for (var e = k * NMS_BLOCK; e < (k + 1u) * NMS_BLOCK; e = e + 1u) {
        var en = vec4<f32>(0.0, 0.0, -1.0, bitcast<f32>(NONE));
        if (e < p.n) {
            let s = nb_morder[e];
            en = vec4<f32>(nb_rects[s * 12u + 9u], nb_rects[s * 12u + 10u], nb_rects[s * 12u + 11u], bitcast<f32>(s));
            lo = min(lo, en.xy - vec2<f32>(en.z));
            hi = max(hi, en.xy + vec2<f32>(en.z));
            bad = bad | !finite2(en.xy) | !finite2(en.zz);
        }
        nb_ent[e] = en;
    }
    nb_box[k] = select(vec4<f32>(lo, hi), vec4<f32>(-inf, -inf, inf, inf), bad);
}

@group(0) @binding(1) var<storage, read> g_order: array<u32>;
@group(0) @binding(2) var<storage, read> g_rects: array<f32>;
@group(0) @binding(3) var<storage, read_write> g_removed: array<u32>;
@group(0) @binding(4) var<storage, read_write> g_keep: array<u32>;
@group(0) @binding(5) var<storage, read_write> g_count: array<u32>;

fn sorted_rect(s: u32) -> Rect {
    var r: Rect;
    let o = s * 12u;
    r.c[0] = vec2<f32>(g_rects[o], g_rects[o + 1u]);
    r.c[1] = vec2<f32>(g_rects[o + 2u], g_rects[o + 3u]);
    r.c[2] = vec2<f32>(g_rects[o + 4u], g_rects[o + 5u]);
    r.c[3] = vec2<f32>(g_rects[o + 6u], g_rects[o + 7u]);
    r.area = g_rects[o + 8u];
    return r;
}

fn circle(s: u32) -> vec3<f32> {
    return vec3<f32>(g_rects[s * 12u + 9u], g_rects[s * 12u + 10u], g_rects[s * 12u + 11u]);
}

@group(0) @binding(6) var<storage, read> g_ent: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> g_box: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> g_state: array<u32>;

// A kept candidate's circle cannot reach any circle of block box b (with a
// relative margin far above the rounding of the exact circle test).
fn block_apart(b: vec4<f32>, ca: vec3<f32>) -> bool {
    let margin = 1e-5 * (abs(ca.x) + abs(ca.y) + ca.z + abs(b.x) + abs(b.y) + abs(b.z) + abs(b.w)) + 1e-30;
    let reach = ca.z + margin;
    return (b.x > ca.x + reach) | (b.z < ca.x - reach) | (b.y > ca.y + reach) | (b.w < ca.y - reach);
}

// Loop iterations of one clipping at most (LOOPS_PER_CLIP in src/ops/boxes.rs).
const LOOPS_PER_CLIP: u32 = 80u;
const NMS_WG: u32 = 64u;
const NMS_MAX_BLOCKS: u32 = 2048u;
var<workgroup> wg_c: u32;
var<workgroup> wg_count: u32;
var<workgroup> wg_hits: atomic<u32>;
var<workgroup> wg_nhits: u32;
var<workgroup> wg_list: array<u32, NMS_MAX_BLOCKS>;

// Greedy NMS in score order by one workgroup, as the CPU does it: lane 0
// finds the next candidate not yet removed, the lanes test the blocks its
// circle can reach, then every candidate of those blocks later in the order
// (the circle test first, clipping only for pairs whose circles meet), four
// blocks per round. Work: kept x nearby candidates, no N x N mask. Each
// dispatch goes on while its worst case fits the loop budget (c0 is the
// iterations it may start a candidate with); where it stopped carries over
// in g_state, and a dispatch that finds the work done returns at once.
@compute @workgroup_size(NMS_WG)
fn nms_greedy(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    let nb = p.m;
    let limit = p.c0;
    var used = 0u;
    if (p.first == 1u) {
        for (var j = t; j < p.n; j = j + NMS_WG) { g_removed[j] = 0u; }
        used = p.n / NMS_WG + 1u;
        if (t == 0u) {
            g_state[0] = 0u;
            g_state[1] = 0u;
        }
    }
    storageBarrier();
    workgroupBarrier();
    if (t == 0u) {
        wg_c = g_state[0];
        wg_count = g_state[1];
    }
    var c = workgroupUniformLoad(&wg_c);
    var count = workgroupUniformLoad(&wg_count);
    loop {
        if ((c >= p.n) | (count >= p.max_out) | (used > limit)) { break; }
        // The next candidate not removed, scanning as far as the budget allows.
        if (t == 0u) {
            let stop = min(p.n, c + (limit - used) + 1u);
            var s = c;
            while ((s < stop) && (g_removed[s] == 1u)) { s = s + 1u; }
            // Found (bit 31) and where the scan ended, in one word (N <= 2^17).
            wg_c = s | select(0u, 0x80000000u, s < stop);
            atomicStore(&wg_hits, 0u);
        }
        let scanned = workgroupUniformLoad(&wg_c);
        let s = scanned & 0x7fffffffu;
        let found = scanned >> 31u;
        used = used + (s - c) + 1u;
        c = s;
        if (found == 0u) { continue; }
        let a = sorted_rect(c);
        let ca = circle(c);
        for (var k = t; k < nb; k = k + NMS_WG) {
            if (!block_apart(g_box[k], ca)) {
                wg_list[atomicAdd(&wg_hits, 1u)] = k;
            }
        }
        workgroupBarrier();
        if (t == 0u) { wg_nhits = atomicLoad(&wg_hits); }
        let hits = workgroupUniformLoad(&wg_nhits);
        let per_round = NMS_WG / NMS_BLOCK;
        let rounds = (hits + per_round - 1u) / per_round;
        for (var r = 0u; r < rounds; r = r + 1u) {
            let slot = per_round * r + t / NMS_BLOCK;
            if (slot < hits) {
                let e = wg_list[slot] * NMS_BLOCK + t % NMS_BLOCK;
                let en = g_ent[e];
                let j = bitcast<u32>(en.w);
                if ((e < p.n) & (j > c) & (j < p.n)) {
                    let dc = ca.xy - en.xy;
                    let reach = ca.z + en.z;
                    if ((g_removed[j] == 0u) & (dot(dc, dc) <= reach * reach)) {
                        let iou = iou_of(intersection_area(a, sorted_rect(j)), a.area, g_rects[j * 12u + 8u]);
                        if (iou > p.threshold) { g_removed[j] = 1u; }
                    }
                }
            }
        }
        if (t == 0u) { g_keep[count] = g_order[c]; }
        count = count + 1u;
        c = c + 1u;
        used = used + (nb + NMS_WG - 1u) / NMS_WG + rounds * (LOOPS_PER_CLIP + 2u) + 2u;
        storageBarrier();
        workgroupBarrier();
    }
    if (t == 0u) {
        g_state[0] = c;
        g_state[1] = count;
    }
    if (p.last == 1u) {
        for (var s = count + t; s < p.max_out; s = s + NMS_WG) {
            g_keep[s] = NONE;
        }
        if (t == 0u) { g_count[0] = count; }
    }
}
