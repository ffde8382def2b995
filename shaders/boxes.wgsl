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

var<workgroup> wg_count: u32;

// Greedy NMS in score order by one workgroup, as the CPU does it: each kept
// candidate's 64 lanes test the later candidates (the circle through the
// corners first, clipping only for pairs whose circles meet) and mark the
// suppressed ones. Candidates c0..c1 per dispatch (the loop budget); the
// removed flags and the count carry over in buffers. Work: kept x N tests,
// no N x N mask.
@compute @workgroup_size(64)
fn nms_greedy(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    if (p.first == 1u) {
        for (var j = t; j < p.n; j = j + 64u) { g_removed[j] = 0u; }
    }
    if (t == 0u) { wg_count = select(g_count[0], 0u, p.first == 1u); }
    storageBarrier();
    workgroupBarrier();
    for (var c = p.c0; c < p.c1; c = c + 1u) {
        let count = workgroupUniformLoad(&wg_count);
        let gone = g_removed[c] == 1u;
        if ((!gone) & (count < p.max_out)) {
            let a = sorted_rect(c);
            let ca = circle(c);
            for (var j = c + 1u + t; j < p.n; j = j + 64u) {
                let cb = circle(j);
                let dc = ca.xy - cb.xy;
                let reach = ca.z + cb.z;
                if ((g_removed[j] == 0u) & (dot(dc, dc) <= reach * reach)) {
                    let iou = iou_of(intersection_area(a, sorted_rect(j)), a.area, g_rects[j * 12u + 8u]);
                    if (iou > p.threshold) { g_removed[j] = 1u; }
                }
            }
            if (t == 0u) {
                g_keep[count] = g_order[c];
                wg_count = count + 1u;
            }
        }
        storageBarrier();
        workgroupBarrier();
    }
    let count = workgroupUniformLoad(&wg_count);
    if (p.last == 1u) {
        for (var s = count + t; s < p.max_out; s = s + 64u) {
            g_keep[s] = NONE;
        }
    }
    if (t == 0u) { g_count[0] = count; }
}
