// Anchor-based detection heads (SECOND / PointPillars; dissertation eq. 3.1
// and 3.5): the residual box coding, the angle-aware residual difference of
// the regression loss, and the assignment of anchors to ground-truth boxes.
// Boxes are rows (x, y, z, l, w, h, yaw). See src/ops/anchors.rs.
//!include common

const NONE: u32 = 0xffffffffu;

struct Params {
    n: u32,        // rows (anchors); elementwise kernels: elements
    m: u32,        // ground-truth boxes
    c0: u32,       // gt_best: this dispatch's anchors c0..c1
    c1: u32,
    pos_iou: f32,
    neg_iou: f32,
    one: f32,
    _p0: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

//!include rect

// ---- box coding: one invocation per row ----
@group(0) @binding(1) var<storage, read> bc_anchors: array<f32>;
@group(0) @binding(2) var<storage, read> bc_in: array<f32>;
@group(0) @binding(3) var<storage, read_write> bc_out: array<f32>;

// The residual code of box b against anchor a (eq. 3.1):
// (x_g - x_a) / d_a, (y_g - y_a) / d_a, (z_g - z_a) / h_a, log(l_g / l_a), log(w_g / w_a), log(h_g / h_a), yaw_g - yaw_a.
// Constant indices only, so the arrays stay in registers.
fn code_of(a: array<f32, 7>, b: array<f32, 7>) -> array<f32, 7> {
    let diag = sqrt(a[3] * a[3] + a[4] * a[4]);
    return array<f32, 7>((b[0] - a[0]) / diag, (b[1] - a[1]) / diag, (b[2] - a[2]) / a[5], log(b[3] / a[3]), log(b[4] / a[4]), log(b[5] / a[5]), b[6] - a[6]);
}

@compute @workgroup_size(64)
fn box_encode(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.n) { return; }
    let o = i * 7u;
    let a = array<f32, 7>(bc_anchors[o], bc_anchors[o + 1u], bc_anchors[o + 2u], bc_anchors[o + 3u], bc_anchors[o + 4u], bc_anchors[o + 5u], bc_anchors[o + 6u]);
    let b = array<f32, 7>(bc_in[o], bc_in[o + 1u], bc_in[o + 2u], bc_in[o + 3u], bc_in[o + 4u], bc_in[o + 5u], bc_in[o + 6u]);
    let c = code_of(a, b);
    bc_out[o] = c[0];
    bc_out[o + 1u] = c[1];
    bc_out[o + 2u] = c[2];
    bc_out[o + 3u] = c[3];
    bc_out[o + 4u] = c[4];
    bc_out[o + 5u] = c[5];
    bc_out[o + 6u] = c[6];
}

@compute @workgroup_size(64)
fn box_decode(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.n) { return; }
    let o = i * 7u;
    let la = bc_anchors[o + 3u];
    let wa = bc_anchors[o + 4u];
    let ha = bc_anchors[o + 5u];
    let diag = sqrt(la * la + wa * wa);
    bc_out[o] = (bc_in[o] * diag) * p.one + bc_anchors[o];
    bc_out[o + 1u] = (bc_in[o + 1u] * diag) * p.one + bc_anchors[o + 1u];
    bc_out[o + 2u] = (bc_in[o + 2u] * ha) * p.one + bc_anchors[o + 2u];
    bc_out[o + 3u] = exp(bc_in[o + 3u]) * la;
    bc_out[o + 4u] = exp(bc_in[o + 4u]) * wa;
    bc_out[o + 5u] = exp(bc_in[o + 5u]) * ha;
    bc_out[o + 6u] = bc_in[o + 6u] + bc_anchors[o + 6u];
}

// d(deltas) of box_decode from (anchors, deltas, dy).
@group(0) @binding(3) var<storage, read> bd_dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> bd_dx: array<f32>;

@compute @workgroup_size(64)
fn box_decode_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.n) { return; }
    let o = i * 7u;
    let la = bc_anchors[o + 3u];
    let wa = bc_anchors[o + 4u];
    let ha = bc_anchors[o + 5u];
    let diag = sqrt(la * la + wa * wa);
    bd_dx[o] = bd_dy[o] * diag;
    bd_dx[o + 1u] = bd_dy[o + 1u] * diag;
    bd_dx[o + 2u] = bd_dy[o + 2u] * ha;
    bd_dx[o + 3u] = bd_dy[o + 3u] * (exp(bc_in[o + 3u]) * la);
    bd_dx[o + 4u] = bd_dy[o + 4u] * (exp(bc_in[o + 4u]) * wa);
    bd_dx[o + 5u] = bd_dy[o + 5u] * (exp(bc_in[o + 5u]) * ha);
    bd_dx[o + 6u] = bd_dy[o + 6u];
}

// ---- the residual difference of eq. 3.5: pred - target, sin() on the angle ----
@group(0) @binding(1) var<storage, read> rd_pred: array<f32>;
@group(0) @binding(2) var<storage, read> rd_target: array<f32>;
@group(0) @binding(3) var<storage, read_write> rd_out: array<f32>;

@compute @workgroup_size(64)
fn residual_delta(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.n) { return; }
    let d = rd_pred[i] - rd_target[i];
    rd_out[i] = select(d, sin(d), i % 7u == 6u);
}

@group(0) @binding(3) var<storage, read> rb_dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> rb_dpred: array<f32>;
@group(0) @binding(5) var<storage, read_write> rb_dtarget: array<f32>;

@compute @workgroup_size(64)
fn residual_delta_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.n) { return; }
    let d = rd_pred[i] - rd_target[i];
    let g = rb_dy[i] * select(1.0, cos(d), i % 7u == 6u);
    rb_dpred[i] = g;
    rb_dtarget[i] = -g;
}

// ---- anchor assignment ----
// 1. BEV IoU of every (anchor, box) pair.
@group(0) @binding(1) var<storage, read> at_anchors: array<f32>;
@group(0) @binding(2) var<storage, read> at_gt: array<f32>;
@group(0) @binding(3) var<storage, read_write> at_iou: array<f32>;

fn row_rect(from_anchor: bool, i: u32) -> Rect {
    let o = i * 7u;
    if (from_anchor) {
        return rect(at_anchors[o], at_anchors[o + 1u], at_anchors[o + 3u], at_anchors[o + 4u], at_anchors[o + 6u]);
    }
    return rect(at_gt[o], at_gt[o + 1u], at_gt[o + 3u], at_gt[o + 4u], at_gt[o + 6u]);
}

// Are the circles around anchor (centre ac, radius ra) and box j apart by
// more than a relative margin? Then so are the rectangles, by far more than
// clipping rounds, so their clipped intersection is empty and the IoU
// exactly 0: the pair needs no clipping. Non-finite or non-positive sizes
// may pass or fail the test; both ways give 0.
fn circles_apart(ac: vec2<f32>, ra: f32, j: u32) -> bool {
    let b = j * 7u;
    let d = ac - vec2<f32>(at_gt[b], at_gt[b + 1u]);
    let rb = 0.5 * sqrt(at_gt[b + 3u] * at_gt[b + 3u] + at_gt[b + 4u] * at_gt[b + 4u]);
    let scale = abs(ac.x) + abs(ac.y) + abs(at_gt[b]) + abs(at_gt[b + 1u]) + ra + rb;
    let reach = ra + rb + 1e-4 * scale + 1e-30;
    return dot(d, d) > reach * reach;
}

// One invocation per anchor, over the boxes c0..c1; lanes are neighbouring
// anchors, which meet the same few boxes. The far boxes are skipped in a
// loop, not a branch: llvmpipe runs a branch for every lane (masked) but
// ends a loop as soon as no lane has work left, so the clipping runs once
// per box that some lane meets, not once per box (as a branch it saved
// little: 319 ms against 703 ms for clipping every pair, and 93 ms as a
// loop; docs/engine.md rule 18).
@compute @workgroup_size(64)
fn anchor_iou(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.n) { return; }
    let a = row_rect(true, i);
    let o = i * 7u;
    let ac = vec2<f32>(at_anchors[o], at_anchors[o + 1u]);
    let ra = 0.5 * sqrt(at_anchors[o + 3u] * at_anchors[o + 3u] + at_anchors[o + 4u] * at_anchors[o + 4u]);
    var j = p.c0;
    loop {
        // `&&`, against kernel rule 1: with `&` and a clamped index this
        // loop measured 1.45x slower (anchor_targets bench, one A/B run).
        while ((j < p.c1) && circles_apart(ac, ra, j)) {
            at_iou[i * p.m + j] = 0.0;
            j = j + 1u;
        }
        if (j >= p.c1) { break; }
        let b = row_rect(false, j);
        at_iou[i * p.m + j] = iou_of(intersection_area(a, b), a.area, b.area);
        j = j + 1u;
    }
}

// 2. Each box's best IoU over the anchors c0..c1 of this dispatch, folded
// into best[] (f32 bits; IoUs are >= 0 so the bits order like the values).
@group(0) @binding(1) var<storage, read> gb_iou: array<f32>;
@group(0) @binding(2) var<storage, read_write> gb_best: array<u32>;

@compute @workgroup_size(64)
fn gt_best(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let g = linear_index(gid, nwg, 64u);
    if (g >= p.m) { return; }
    var best = select(gb_best[g], 0u, p.c0 == 0u);
    for (var a = p.c0; a < p.c1; a = a + 1u) {
        best = max(best, bitcast<u32>(gb_iou[a * p.m + g]));
    }
    gb_best[g] = best;
}

// 3. Per anchor: the box of highest IoU (lowest index on ties); positive when
// that IoU >= pos_iou or the anchor is some box's best (IoU > 0), negative
// when below neg_iou and not positive, otherwise ignored.
@group(0) @binding(3) var<storage, read> as_iou: array<f32>;
@group(0) @binding(4) var<storage, read> as_best: array<u32>;
@group(0) @binding(5) var<storage, read_write> as_labels: array<f32>;
@group(0) @binding(6) var<storage, read_write> as_weights: array<f32>;
@group(0) @binding(7) var<storage, read_write> as_targets: array<f32>;
@group(0) @binding(8) var<storage, read_write> as_matched: array<u32>;

@compute @workgroup_size(64)
fn assign(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let a = linear_index(gid, nwg, 64u);
    if (a >= p.n) { return; }
    var top = 0.0;
    var arg = NONE;
    var forced = false;
    for (var g = 0u; g < p.m; g = g + 1u) {
        let v = as_iou[a * p.m + g];
        if (v > top) {
            top = v;
            arg = g;
        }
        forced = forced | ((v > 0.0) & (bitcast<u32>(v) == as_best[g]));
    }
    let pos = (arg != NONE) & (forced | (top >= p.pos_iou));
    let neg = (!pos) & (top < p.neg_iou);
    as_labels[a] = select(0.0, 1.0, pos);
    as_weights[a] = select(0.0, 1.0, pos | neg);
    as_matched[a] = select(NONE, arg, pos);
    let o = a * 7u;
    if (pos) {
        let q = arg * 7u;
        let an = array<f32, 7>(at_anchors[o], at_anchors[o + 1u], at_anchors[o + 2u], at_anchors[o + 3u], at_anchors[o + 4u], at_anchors[o + 5u], at_anchors[o + 6u]);
        let gt = array<f32, 7>(at_gt[q], at_gt[q + 1u], at_gt[q + 2u], at_gt[q + 3u], at_gt[q + 4u], at_gt[q + 5u], at_gt[q + 6u]);
        let c = code_of(an, gt);
        as_targets[o] = c[0];
        as_targets[o + 1u] = c[1];
        as_targets[o + 2u] = c[2];
        as_targets[o + 3u] = c[3];
        as_targets[o + 4u] = c[4];
        as_targets[o + 5u] = c[5];
        as_targets[o + 6u] = c[6];
    } else {
        for (var k = 0u; k < 7u; k = k + 1u) { as_targets[o + k] = 0.0; }
    }
}
