// Geometry for 6D pose estimation (dissertation ch. 4): mean shift over
// keypoint votes, the weighted least-squares rigid fit (Horn's quaternion
// method), ADD / ADD-S pose distances, depth unprojection to a multi-view
// cloud. Loops stay within llvmpipe's loop budget per dispatch (see
// kernel.rs LOOP_BUDGET): mean shift runs one dispatch per iteration.
//!include common

const NONE: u32 = 0xffffffffu;

struct Params {
    b: u32,
    n: u32,
    has_mask: u32,
    blurring: u32,
    inv_2bw2: f32,   // 1 / (2 bandwidth^2)
    bw2: f32,        // bandwidth^2
    stop2: f32,      // (bandwidth * 1e-3)^2
    one: f32,
    iter: u32,       // this dispatch's iteration (ping-pong parity)
    _p0: u32,
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

fn d2(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = a - b;
    return ((d.x * d.x) * p.one + (d.y * d.y) * p.one) + (d.z * d.z) * p.one;
}

// ---- mean shift ----
@group(0) @binding(1) var<storage, read> ms_pts: array<f32>;
@group(0) @binding(2) var<storage, read> ms_mask: array<u32>;

fn ms_point(b: u32, j: u32) -> vec3<f32> {
    let at = (b * p.n + j) * 3u;
    return vec3<f32>(ms_pts[at], ms_pts[at + 1u], ms_pts[at + 2u]);
}

// Valid: not masked out, and finite (a NaN or infinite vote does not vote).
fn ms_valid(b: u32, j: u32) -> bool {
    return is_finite3(ms_point(b, j)) & ((p.has_mask == 0u) | (ms_mask[b * p.n + j] != 0u));
}

@group(0) @binding(3) var<storage, read_write> ms_init_modes: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> ms_init_done: array<u32>;

// Seeds start at the points themselves (w = 1 marks a valid seed).
@compute @workgroup_size(256)
fn mean_shift_init(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 256u);
    if (i < p.b) { ms_init_done[i] = 0u; }
    if (i >= p.b * p.n) { return; }
    let b = i / p.n;
    ms_init_modes[i] = vec4<f32>(ms_point(b, i % p.n), select(0.0, 1.0, ms_valid(b, i % p.n)));
}

@group(0) @binding(2) var<storage, read> ms_cur: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> ms_next: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> ms_shift: array<f32>;
@group(0) @binding(5) var<storage, read> ms_done: array<u32>;

// One iteration for seed i: the Gaussian-weighted mean of the input points
// (standard, PVN3D) or of the current seeds (blurring); clouds that have
// converged copy their seeds through.
@compute @workgroup_size(64)
fn mean_shift_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.b * p.n) { return; }
    let b = i / p.n;
    let c = ms_cur[i];
    if ((ms_done[b] == 1u) | (c.w == 0.0)) {
        ms_next[i] = c;
        ms_shift[i] = 0.0;
        return;
    }
    var num = vec3<f32>(0.0);
    var den = 0.0;
    for (var j = 0u; j < p.n; j = j + 1u) {
        let other = ms_cur[b * p.n + j];
        // Invalid points add exactly 0 (their coordinates may be NaN).
        let a = select(vec3<f32>(0.0), select(ms_point(b, j), other.xyz, p.blurring == 1u), other.w != 0.0);
        let w = select(0.0, exp(-d2(c.xyz, a) * p.inv_2bw2), other.w != 0.0);
        num = num + a * w;
        den = den + w;
    }
    let moved = num / den;
    ms_next[i] = vec4<f32>(moved, 1.0);
    ms_shift[i] = d2(moved, c.xyz);
}

// Converged when the largest squared shift is below stop2 (one workgroup per cloud).
@group(0) @binding(1) var<storage, read> ck_shift: array<f32>;
@group(0) @binding(2) var<storage, read_write> ck_done: array<u32>;
var<workgroup> red_f: array<f32, 256>;
var<workgroup> red_u: array<u32, 256>;

@compute @workgroup_size(256)
fn mean_shift_check(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    var m = 0.0;
    for (var j = t; j < p.n; j = j + 256u) {
        m = max(m, ck_shift[b * p.n + j]);
    }
    red_f[t] = m;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) { red_f[t] = max(red_f[t], red_f[t + w]); }
        workgroupBarrier();
    }
    if ((t == 0u) & (red_f[0] < p.stop2)) { ck_done[b] = 1u; }
}

// The winner: the seed with most valid input points strictly within the
// bandwidth (ties: lowest index); then the inliers of its mode.
@group(0) @binding(3) var<storage, read> fin_modes: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cnt_out: array<u32>;
@group(0) @binding(4) var<storage, read> sel_count: array<u32>;
@group(0) @binding(5) var<storage, read_write> sel_mode: array<f32>;
@group(0) @binding(6) var<storage, read_write> sel_inliers: array<u32>;

@compute @workgroup_size(64)
fn mean_shift_count(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 64u);
    if (i >= p.b * p.n) { return; }
    let b = i / p.n;
    let c = fin_modes[i];
    var cnt = 0u;
    for (var j = 0u; j < p.n; j = j + 1u) {
        cnt = cnt + select(0u, 1u, ms_valid(b, j) & (d2(c.xyz, ms_point(b, j)) < p.bw2));
    }
    // Invalid seeds never win.
    cnt_out[i] = select(0u, cnt + 1u, c.w != 0.0);
}

@compute @workgroup_size(256)
fn mean_shift_select(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    var best = 0u;
    var best_i = NONE;
    for (var j = t; j < p.n; j = j + 256u) {
        let c = sel_count[b * p.n + j];
        let better = c > best;
        best = select(best, c, better);
        best_i = select(best_i, j, better);
    }
    red_u[t] = best;
    red_f[t] = bitcast<f32>(best_i);
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            let oc = red_u[t + w];
            let oi = bitcast<u32>(red_f[t + w]);
            let mi = bitcast<u32>(red_f[t]);
            if ((oc > red_u[t]) | ((oc == red_u[t]) & (oi < mi))) {
                red_u[t] = oc;
                red_f[t] = bitcast<f32>(oi);
            }
        }
        workgroupBarrier();
    }
    let win = bitcast<u32>(red_f[0]);
    let found = red_u[0] > 0u;
    let mode = select(vec3<f32>(0.0), fin_modes[b * p.n + min(win, p.n - 1u)].xyz, found);
    if (t == 0u) {
        sel_mode[b * 3u] = mode.x;
        sel_mode[b * 3u + 1u] = mode.y;
        sel_mode[b * 3u + 2u] = mode.z;
    }
    for (var j = t; j < p.n; j = j + 256u) {
        let inside = found & ms_valid(b, j) & (d2(mode, ms_point(b, j)) < p.bw2);
        sel_inliers[b * p.n + j] = select(0u, 1u, inside);
    }
}

// ---- kabsch: Horn's quaternion method, one invocation per problem ----
struct FitParams {
    b: u32,
    k: u32,
    has_weights: u32,
    one: f32,
}
@group(0) @binding(0) var<uniform> fp: FitParams;
@group(0) @binding(1) var<storage, read> fit_src: array<f32>;
@group(0) @binding(2) var<storage, read> fit_dst: array<f32>;
@group(0) @binding(3) var<storage, read> fit_w: array<f32>;
@group(0) @binding(4) var<storage, read_write> fit_rot: array<f32>;
@group(0) @binding(5) var<storage, read_write> fit_trans: array<f32>;
@group(0) @binding(6) var<storage, read_write> fit_degenerate: array<u32>;

fn fit_raw(buf: u32, b: u32, i: u32) -> vec3<f32> {
    let at = (b * fp.k + i) * 3u;
    if (buf == 0u) { return vec3<f32>(fit_src[at], fit_src[at + 1u], fit_src[at + 2u]); }
    return vec3<f32>(fit_dst[at], fit_dst[at + 1u], fit_dst[at + 2u]);
}

fn fit_raw_weight(b: u32, i: u32) -> f32 {
    return select(1.0, fit_w[b * fp.k + i], fp.has_weights == 1u);
}

// A correspondence with a non-finite coordinate or weight takes no part:
// weight 0 and both points read as 0 (so that NaN * 0 adds nothing).
fn fit_ok(b: u32, i: u32) -> bool {
    return is_finite3(fit_raw(0u, b, i)) & is_finite3(fit_raw(1u, b, i)) & is_finite(fit_raw_weight(b, i));
}

fn fit_point(buf: u32, b: u32, i: u32) -> vec3<f32> {
    return select(vec3<f32>(0.0), fit_raw(buf, b, i), fit_ok(b, i));
}

fn fit_weight(b: u32, i: u32) -> f32 {
    return select(0.0, max(fit_raw_weight(b, i), 0.0), fit_ok(b, i));
}

// Is the 3x3 scatter matrix (xx, yy, zz, xy, xz, yz) of rank below 2? Its
// second invariant (sum of principal 2x2 minors) against its trace squared.
fn rank_below_2(s: array<f32, 6>) -> bool {
    let tr = s[0] + s[1] + s[2];
    let i2 = (s[0] * s[1] - s[3] * s[3]) + (s[0] * s[2] - s[4] * s[4]) + (s[1] * s[2] - s[5] * s[5]);
    return !(i2 > 1e-6 * tr * tr);
}

var<private> nm: array<f32, 16>;
var<private> ev: array<f32, 16>;

// One Jacobi rotation zeroing nm[p][q] (row-major 4x4 symmetric), accumulated into ev.
fn jacobi_rotate(a: u32, c: u32) {
    let apq = nm[a * 4u + c];
    if (abs(apq) < 1e-30) { return; }
    let theta = (nm[c * 4u + c] - nm[a * 4u + a]) / (2.0 * apq);
    let t = sign(theta) / (abs(theta) + sqrt(theta * theta + 1.0));
    let tt = select(t, 1.0, theta == 0.0);
    let cs = 1.0 / sqrt(tt * tt + 1.0);
    let sn = tt * cs;
    for (var r = 0u; r < 4u; r = r + 1u) {
        let x = nm[r * 4u + a];
        let y = nm[r * 4u + c];
        nm[r * 4u + a] = cs * x - sn * y;
        nm[r * 4u + c] = sn * x + cs * y;
    }
    for (var r = 0u; r < 4u; r = r + 1u) {
        let x = nm[a * 4u + r];
        let y = nm[c * 4u + r];
        nm[a * 4u + r] = cs * x - sn * y;
        nm[c * 4u + r] = sn * x + cs * y;
    }
    for (var r = 0u; r < 4u; r = r + 1u) {
        let x = ev[r * 4u + a];
        let y = ev[r * 4u + c];
        ev[r * 4u + a] = cs * x - sn * y;
        ev[r * 4u + c] = sn * x + cs * y;
    }
}

@compute @workgroup_size(64)
fn kabsch(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = linear_index(gid, nwg, 64u);
    if (b >= fp.b) { return; }
    var ws = 0.0;
    var cs = vec3<f32>(0.0);
    var cd = vec3<f32>(0.0);
    for (var i = 0u; i < fp.k; i = i + 1u) {
        let w = fit_weight(b, i);
        ws = ws + w;
        cs = cs + fit_point(0u, b, i) * w;
        cd = cd + fit_point(1u, b, i) * w;
    }
    let has_weight = ws > 0.0;
    cs = select(vec3<f32>(0.0), cs / ws, has_weight);
    cd = select(vec3<f32>(0.0), cd / ws, has_weight);
    // Cross-covariance h[r][c] = sum w s_r d_c, and the scatter of each set.
    var h = array<f32, 9>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    var ss = array<f32, 6>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    var sd = array<f32, 6>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (var i = 0u; i < fp.k; i = i + 1u) {
        let w = fit_weight(b, i);
        let s = fit_point(0u, b, i) - cs;
        let d = fit_point(1u, b, i) - cd;
        let ws_ = s * w;
        h[0] += ws_.x * d.x; h[1] += ws_.x * d.y; h[2] += ws_.x * d.z;
        h[3] += ws_.y * d.x; h[4] += ws_.y * d.y; h[5] += ws_.y * d.z;
        h[6] += ws_.z * d.x; h[7] += ws_.z * d.y; h[8] += ws_.z * d.z;
        ss[0] += ws_.x * s.x; ss[1] += ws_.y * s.y; ss[2] += ws_.z * s.z;
        ss[3] += ws_.x * s.y; ss[4] += ws_.x * s.z; ss[5] += ws_.y * s.z;
        let wd = d * w;
        sd[0] += wd.x * d.x; sd[1] += wd.y * d.y; sd[2] += wd.z * d.z;
        sd[3] += wd.x * d.y; sd[4] += wd.x * d.z; sd[5] += wd.y * d.z;
    }
    let degenerate = !has_weight | rank_below_2(ss) | rank_below_2(sd);
    // Horn's symmetric 4x4 matrix; its top eigenvector is the rotation quaternion.
    let sxx = h[0]; let sxy = h[1]; let sxz = h[2];
    let syx = h[3]; let syy = h[4]; let syz = h[5];
    let szx = h[6]; let szy = h[7]; let szz = h[8];
    nm = array<f32, 16>(
        sxx + syy + szz, syz - szy, szx - sxz, sxy - syx,
        syz - szy, sxx - syy - szz, sxy + syx, szx + sxz,
        szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy,
        sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz);
    ev = array<f32, 16>(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    for (var sweep = 0u; sweep < 12u; sweep = sweep + 1u) {
        jacobi_rotate(0u, 1u); jacobi_rotate(0u, 2u); jacobi_rotate(0u, 3u);
        jacobi_rotate(1u, 2u); jacobi_rotate(1u, 3u); jacobi_rotate(2u, 3u);
    }
    var top = 0u;
    for (var j = 1u; j < 4u; j = j + 1u) {
        if (nm[j * 5u] > nm[top * 5u]) { top = j; }
    }
    var q = vec4<f32>(ev[top], ev[4u + top], ev[8u + top], ev[12u + top]);
    q = q / length(q);
    // Sign convention: w >= 0 (q and -q are the same rotation).
    q = select(q, -q, q.x < 0.0);
    let qw = q.x; let qx = q.y; let qy = q.z; let qz = q.w;
    var r = array<f32, 9>(
        1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy));
    if (degenerate) {
        r = array<f32, 9>(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    }
    let rc = vec3<f32>(r[0] * cs.x + r[1] * cs.y + r[2] * cs.z, r[3] * cs.x + r[4] * cs.y + r[5] * cs.z, r[6] * cs.x + r[7] * cs.y + r[8] * cs.z);
    let t = cd - rc;
    for (var j = 0u; j < 9u; j = j + 1u) { fit_rot[b * 9u + j] = r[j]; }
    fit_trans[b * 3u] = t.x;
    fit_trans[b * 3u + 1u] = t.y;
    fit_trans[b * 3u + 2u] = t.z;
    fit_degenerate[b] = select(0u, 1u, degenerate);
}

// ---- pose distance (ADD, ADD-S): the per-vertex terms, then a mean ----
struct PoseParams {
    b: u32,
    pts: u32,        // model points
    symmetric: u32,
    one: f32,
}
@group(0) @binding(0) var<uniform> pp: PoseParams;
@group(0) @binding(1) var<storage, read> pd_model: array<f32>;
@group(0) @binding(2) var<storage, read> pd_rp: array<f32>;
@group(0) @binding(3) var<storage, read> pd_tp: array<f32>;
@group(0) @binding(4) var<storage, read> pd_rg: array<f32>;
@group(0) @binding(5) var<storage, read> pd_tg: array<f32>;
@group(0) @binding(6) var<storage, read_write> pd_moved: array<vec4<f32>>;

fn transform(pred: bool, b: u32, x: vec3<f32>) -> vec3<f32> {
    var m = array<f32, 9>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (var j = 0u; j < 9u; j = j + 1u) {
        m[j] = select(pd_rg[b * 9u + j], pd_rp[b * 9u + j], pred);
    }
    let o = select(vec3<f32>(pd_tg[b * 3u], pd_tg[b * 3u + 1u], pd_tg[b * 3u + 2u]), vec3<f32>(pd_tp[b * 3u], pd_tp[b * 3u + 1u], pd_tp[b * 3u + 2u]), pred);
    return vec3<f32>(
        ((m[0] * x.x) * pp.one + (m[1] * x.y) * pp.one) + (m[2] * x.z) * pp.one,
        ((m[3] * x.x) * pp.one + (m[4] * x.y) * pp.one) + (m[5] * x.z) * pp.one,
        ((m[6] * x.x) * pp.one + (m[7] * x.y) * pp.one) + (m[8] * x.z) * pp.one) + o;
}

// The model under both poses: moved[(b * pts + i) * 2 + 0] predicted, + 1 ground truth.
@compute @workgroup_size(64)
fn pose_transform(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= pp.b * pp.pts) { return; }
    let b = o / pp.pts;
    let i = o % pp.pts;
    let x = vec3<f32>(pd_model[i * 3u], pd_model[i * 3u + 1u], pd_model[i * 3u + 2u]);
    pd_moved[o * 2u] = vec4<f32>(transform(true, b, x), 0.0);
    pd_moved[o * 2u + 1u] = vec4<f32>(transform(false, b, x), 0.0);
}

@group(0) @binding(1) var<storage, read> pt_moved: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> pt_terms: array<f32>;

fn dist(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = a - b;
    return sqrt(((d.x * d.x) * pp.one + (d.y * d.y) * pp.one) + (d.z * d.z) * pp.one);
}

// ADD: |pred x_i - gt x_i|; ADD-S: min_j |pred x_i - gt x_j|.
@compute @workgroup_size(64)
fn pose_terms(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= pp.b * pp.pts) { return; }
    let b = o / pp.pts;
    let pi = pt_moved[o * 2u].xyz;
    var d = dist(pi, pt_moved[o * 2u + 1u].xyz);
    if (pp.symmetric == 1u) {
        for (var j = 0u; j < pp.pts; j = j + 1u) {
            d = min(d, dist(pi, pt_moved[(b * pp.pts + j) * 2u + 1u].xyz));
        }
    }
    pt_terms[o] = d;
}

@group(0) @binding(1) var<storage, read> pm_terms: array<f32>;
@group(0) @binding(2) var<storage, read_write> pm_out: array<f32>;

// The mean of each batch's terms, summed in index order.
@compute @workgroup_size(64)
fn pose_mean(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = linear_index(gid, nwg, 64u);
    if (b >= pp.b) { return; }
    var s = 0.0;
    for (var i = 0u; i < pp.pts; i = i + 1u) {
        s = s + pm_terms[b * pp.pts + i];
    }
    pm_out[b] = s / f32(pp.pts);
}

// ---- depth unprojection: pixel (u, v) = (column, row) of view k ----
struct UnprojectParams {
    v: u32,
    h: u32,
    w: u32,
    one: f32,
}
@group(0) @binding(0) var<uniform> up: UnprojectParams;
@group(0) @binding(1) var<storage, read> un_depth: array<f32>;
@group(0) @binding(2) var<storage, read> un_k: array<f32>;
@group(0) @binding(3) var<storage, read> un_pose: array<f32>;
@group(0) @binding(4) var<storage, read_write> un_points: array<f32>;
@group(0) @binding(5) var<storage, read_write> un_valid: array<u32>;

// Camera ray through the pixel, scaled to the depth z, then cam_to_ref:
// y_n = (v - cy) / fy, x_n = (u - cx - skew y_n) / fx. Invalid depth (not
// positive, or not finite): point 0 and valid 0.
@compute @workgroup_size(256)
fn unproject_depth(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= up.v * up.h * up.w) { return; }
    let k = e / (up.h * up.w);
    let u = f32(e % up.w);
    let v = f32((e / up.w) % up.h);
    let z = un_depth[e];
    let ok = (z > 0.0) & (z < 3e38);
    let kb = k * 9u;
    let yn = (v - un_k[kb + 5u]) / un_k[kb + 4u];
    let xn = (u - un_k[kb + 2u] - (un_k[kb + 1u] * yn) * up.one) / un_k[kb];
    let c = vec3<f32>(xn * z, yn * z, z);
    let tb = k * 16u;
    let r = vec3<f32>(
        (((un_pose[tb] * c.x) * up.one + (un_pose[tb + 1u] * c.y) * up.one) + (un_pose[tb + 2u] * c.z) * up.one) + un_pose[tb + 3u],
        (((un_pose[tb + 4u] * c.x) * up.one + (un_pose[tb + 5u] * c.y) * up.one) + (un_pose[tb + 6u] * c.z) * up.one) + un_pose[tb + 7u],
        (((un_pose[tb + 8u] * c.x) * up.one + (un_pose[tb + 9u] * c.y) * up.one) + (un_pose[tb + 10u] * c.z) * up.one) + un_pose[tb + 11u]);
    let out = select(vec3<f32>(0.0), r, ok);
    un_points[e * 3u] = out.x;
    un_points[e * 3u + 1u] = out.y;
    un_points[e * 3u + 2u] = out.z;
    un_valid[e] = select(0u, 1u, ok);
}
