// Rotated boxes (detection heads, dissertation ch. 3): exact BEV
// intersection by Sutherland-Hodgman clipping of one rectangle by the other,
// IoU in BEV and in 3D (z is the box centre), and greedy rotated NMS.
//!include common

const NONE: u32 = 0xffffffffu;
const MAXV: u32 = 12u;  // clipped polygon vertices (at most 8; slack for ties)

struct Params {
    n: u32,          // boxes a (NMS: boxes)
    m: u32,          // boxes b
    dims: u32,       // 5 (x, y, l, w, yaw) or 7 (x, y, z, l, w, h, yaw)
    words: u32,      // NMS: mask words per row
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

// Corners counter-clockwise: (l/2, w/2), (-l/2, w/2), (-l/2, -w/2), (l/2, -w/2) rotated by yaw.
struct Rect {
    c: array<vec2<f32>, 4>,
    area: f32,
}

fn rect(x: f32, y: f32, l: f32, w: f32, yaw: f32) -> Rect {
    let cs = cos(yaw);
    let sn = sin(yaw);
    var r: Rect;
    let hx = array<f32, 4>(0.5 * l, -0.5 * l, -0.5 * l, 0.5 * l);
    let hy = array<f32, 4>(0.5 * w, 0.5 * w, -0.5 * w, -0.5 * w);
    for (var k = 0u; k < 4u; k = k + 1u) {
        r.c[k] = vec2<f32>(x + ((hx[k] * cs) * p.one - (hy[k] * sn) * p.one), y + ((hx[k] * sn) * p.one + (hy[k] * cs) * p.one));
    }
    r.area = abs(l * w);
    return r;
}

fn cross2(a: vec2<f32>, b: vec2<f32>) -> f32 {
    return (a.x * b.y) * p.one - (a.y * b.x) * p.one;
}

var<private> poly: array<vec2<f32>, MAXV>;
var<private> tmp: array<vec2<f32>, MAXV>;

// Area of a ∩ b: a clipped by the four edges of b (inside = left of the edge, inclusive).
fn intersection_area(a: Rect, b: Rect) -> f32 {
    if ((a.area <= 0.0) | (b.area <= 0.0)) { return 0.0; }
    var n = 4u;
    for (var k = 0u; k < 4u; k = k + 1u) { poly[k] = a.c[k]; }
    for (var e = 0u; e < 4u; e = e + 1u) {
        let e0 = b.c[e];
        let e1 = b.c[(e + 1u) % 4u];
        let dir = e1 - e0;
        var m = 0u;
        for (var k = 0u; k < n; k = k + 1u) {
            let cur = poly[k];
            let nxt = poly[(k + 1u) % n];
            let sc = cross2(dir, cur - e0);
            let sn = cross2(dir, nxt - e0);
            if (sc >= 0.0) {
                tmp[min(m, MAXV - 1u)] = cur;
                m = m + 1u;
            }
            if ((sc >= 0.0) != (sn >= 0.0)) {
                let t = sc / (sc - sn);
                tmp[min(m, MAXV - 1u)] = cur + (nxt - cur) * t;
                m = m + 1u;
            }
        }
        n = min(m, MAXV);
        for (var k = 0u; k < n; k = k + 1u) { poly[k] = tmp[k]; }
        if (n == 0u) { return 0.0; }
    }
    var s = 0.0;
    for (var k = 0u; k < n; k = k + 1u) {
        s = s + cross2(poly[k], poly[(k + 1u) % n]);
    }
    return abs(0.5 * s);
}

fn iou_of(inter: f32, area_a: f32, area_b: f32) -> f32 {
    let uni = area_a + area_b - inter;
    return select(0.0, inter / uni, uni > 0.0);
}

// ---- IoU matrices: one invocation per pair ----
@group(0) @binding(1) var<storage, read> boxes_a: array<f32>;
@group(0) @binding(2) var<storage, read> boxes_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> iou_out: array<f32>;

fn box_rect(from_a: bool, i: u32) -> Rect {
    let o = i * p.dims;
    let v = select(boxes_b[o], boxes_a[o], from_a);
    let y = select(boxes_b[o + 1u], boxes_a[o + 1u], from_a);
    let li = select(2u, 3u, p.dims == 7u);
    let l = select(boxes_b[o + li], boxes_a[o + li], from_a);
    let w = select(boxes_b[o + li + 1u], boxes_a[o + li + 1u], from_a);
    let yaw = select(boxes_b[o + p.dims - 1u], boxes_a[o + p.dims - 1u], from_a);
    return rect(v, y, l, w, yaw);
}

@compute @workgroup_size(64)
fn iou_matrix(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= p.n * p.m) { return; }
    let i = o / p.m;
    let j = o % p.m;
    let a = box_rect(true, i);
    let b = box_rect(false, j);
    var inter = intersection_area(a, b);
    var va = a.area;
    var vb = b.area;
    if (p.dims == 7u) {
        let za = boxes_a[i * 7u + 2u];
        let ha = abs(boxes_a[i * 7u + 5u]);
        let zb = boxes_b[j * 7u + 2u];
        let hb = abs(boxes_b[j * 7u + 5u]);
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

@group(0) @binding(1) var<storage, read> nm_rects: array<f32>;
@group(0) @binding(2) var<storage, read_write> nm_mask: array<u32>;

fn sorted_rect(s: u32) -> Rect {
    var r: Rect;
    for (var k = 0u; k < 4u; k = k + 1u) {
        r.c[k] = vec2<f32>(nm_rects[s * 12u + 2u * k], nm_rects[s * 12u + 2u * k + 1u]);
    }
    r.area = nm_rects[s * 12u + 8u];
    return r;
}

// mask[s * words + w] bit t: candidate s suppresses the later candidate 32 w + t.
@compute @workgroup_size(64)
fn nms_mask(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= p.n * p.words) { return; }
    let s = o / p.words;
    let w = o % p.words;
    // Words wholly at or below the diagonal hold no later candidate.
    if (w * 32u + 31u <= s) {
        nm_mask[o] = 0u;
        return;
    }
    let ca = vec3<f32>(nm_rects[s * 12u + 9u], nm_rects[s * 12u + 10u], nm_rects[s * 12u + 11u]);
    var bits = 0u;
    for (var t = 0u; t < 32u; t = t + 1u) {
        let j = w * 32u + t;
        let jj = min(j, p.n - 1u);
        let cb = vec3<f32>(nm_rects[jj * 12u + 9u], nm_rects[jj * 12u + 10u], nm_rects[jj * 12u + 11u]);
        let dc = ca.xy - cb.xy;
        let reach = ca.z + cb.z;
        // Circles apart: IoU 0, no clipping (most pairs).
        if ((j > s) & (j < p.n) & (dot(dc, dc) <= reach * reach)) {
            let iou = iou_of(intersection_area(sorted_rect(s), sorted_rect(j)), nm_rects[s * 12u + 8u], nm_rects[j * 12u + 8u]);
            bits = bits | select(0u, 1u << t, iou > p.threshold);
        }
    }
    nm_mask[o] = bits;
}

// Greedy selection in score order by one workgroup, candidates c0..c1 per
// dispatch (the loop budget); the removed set and the count carry over.
@group(0) @binding(1) var<storage, read> sel_order: array<u32>;
@group(0) @binding(2) var<storage, read> sel_mask: array<u32>;
@group(0) @binding(3) var<storage, read_write> sel_removed: array<u32>;
@group(0) @binding(4) var<storage, read_write> sel_keep: array<u32>;
@group(0) @binding(5) var<storage, read_write> sel_count: array<u32>;

const MAX_WORDS: u32 = 512u;
var<workgroup> removed: array<u32, MAX_WORDS>;

@compute @workgroup_size(64)
fn nms_select(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    for (var w = t; w < p.words; w = w + 64u) {
        removed[w] = select(sel_removed[w], 0u, p.first == 1u);
    }
    var count = select(sel_count[0], 0u, p.first == 1u);
    workgroupBarrier();
    for (var c = p.c0; c < p.c1; c = c + 1u) {
        let gone = ((removed[c / 32u] >> (c % 32u)) & 1u) == 1u;
        if ((!gone) & (count < p.max_out)) {
            if (t == 0u) { sel_keep[count] = sel_order[c]; }
            count = count + 1u;
            for (var w = c / 32u + t; w < p.words; w = w + 64u) {
                removed[w] = removed[w] | sel_mask[c * p.words + w];
            }
        }
        workgroupBarrier();
    }
    for (var w = t; w < p.words; w = w + 64u) {
        sel_removed[w] = removed[w];
    }
    if (p.last == 1u) {
        for (var s = count + t; s < p.max_out; s = s + 64u) {
            sel_keep[s] = NONE;
        }
    }
    if (t == 0u) { sel_count[0] = count; }
}
