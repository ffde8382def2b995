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

// ---- the first non-finite coordinate among the valid points (ops that
// refuse them): fault word 0 = 1, word 1 = the largest ~(b * n + i), so the
// lowest flat index wins whatever order the lanes run in, word 2 = n ----
@group(0) @binding(3) var<storage, read_write> nf_fault: array<atomic<u32>>;

@compute @workgroup_size(256)
fn points_finite(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.b * p.n) { return; }
    let b = e / p.n;
    let q = point(b, e % p.n);
    if (!is_finite3(q) & (e % p.n < valid_count(b))) {
        atomicMax(&nf_fault[0], 1u);
        atomicMax(&nf_fault[1], ~e);
        atomicMax(&nf_fault[2], p.n);
    }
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

// ---- farthest point sampling for large clouds: buckets with bounds ----
// The points of a cloud in Morton order, cut into buckets of 32 (8 vec4s)
// and groups of 8 buckets, each with its box and the farthest of its points
// from the chosen set (distance, then lowest index). A new point q lowers the
// distance of a point p only when d2(p, q) < d(p), and d2(p, q) computed in
// f32 is never below the box bound computed the same way (every step rounds
// monotonically), so a bucket or group whose bound is >= its farthest
// distance keeps all its distances and its maximum exactly: the result is
// bit for bit the brute-force scan's. Buckets with a non-finite coordinate
// are always rescanned. Late steps touch a few buckets near q instead of
// every point.
const FB_POINTS: u32 = 32u;
const FB_VEC4S: u32 = 8u;
const FB_GROUP: u32 = 8u;

// The bound of a box (lo, hi) from q: d2 to its nearest point, rounded as d2 is.
fn box_bound(lo: vec3<f32>, hi: vec3<f32>, q: vec3<f32>) -> f32 {
    let g = max(max(lo - q, q - hi), vec3<f32>(0.0));
    return ((g.x * g.x) * p.one + (g.y * g.y) * p.one) + (g.z * g.z) * p.one;
}

// (distance, index) pairs: the larger distance, ties to the lower index.
fn farther(d: f32, i: u32, than_d: f32, than_i: u32) -> bool {
    return (d > than_d) | ((d == than_d) & (i < than_i));
}

// Per cloud the box of its finite valid points (lo, hi), one workgroup each.
@group(0) @binding(3) var<storage, read_write> fb_bounds: array<vec4<f32>>;
var<workgroup> red_lo: array<vec3<f32>, 256>;
var<workgroup> red_hi: array<vec3<f32>, 256>;

@compute @workgroup_size(256)
fn fps_bounds(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let nv = valid_count(b);
    var lo = vec3<f32>(bitcast<f32>(0x7f800000u));
    var hi = -lo;
    for (var i = t; i < nv; i = i + 256u) {
        let q = point(b, i);
        if (is_finite3(q)) {
            lo = min(lo, q);
            hi = max(hi, q);
        }
    }
    red_lo[t] = lo;
    red_hi[t] = hi;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            red_lo[t] = min(red_lo[t], red_lo[t + w]);
            red_hi[t] = max(red_hi[t], red_hi[t + w]);
        }
        workgroupBarrier();
    }
    if (t == 0u) {
        fb_bounds[2u * b] = vec4<f32>(red_lo[0], 0.0);
        fb_bounds[2u * b + 1u] = vec4<f32>(red_hi[0], 0.0);
    }
}

// 10 bits per axis interleaved (x lowest); invalid slots sort last.
@group(0) @binding(3) var<storage, read> fk_bounds: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> fk_keys: array<u32>;

fn spread10(v: u32) -> u32 {
    var x = v & 0x3ffu;
    x = (x | (x << 16u)) & 0x030000ffu;
    x = (x | (x << 8u)) & 0x0300f00fu;
    x = (x | (x << 4u)) & 0x030c30c3u;
    x = (x | (x << 2u)) & 0x09249249u;
    return x;
}

@compute @workgroup_size(256)
fn fps_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 256u);
    if (i >= p.b * p.n) { return; }
    let b = i / p.n;
    let j = i - b * p.n;
    var key = 0xffffffffu;
    if (j < valid_count(b)) {
        let q = point(b, j);
        let lo = fk_bounds[2u * b].xyz;
        let span = max(fk_bounds[2u * b + 1u].xyz - lo, vec3<f32>(1e-30));
        // Non-finite points: the last valid key (their buckets are rescanned anyway).
        var c = vec3<u32>(1023u);
        if (is_finite3(q)) {
            c = vec3<u32>(clamp((q - lo) / span * 1023.0, vec3<f32>(0.0), vec3<f32>(1023.0)));
        }
        key = spread10(c.x) | (spread10(c.y) << 1u) | (spread10(c.z) << 2u);
    }
    fk_keys[i] = key;
}

// Lays out one group of buckets per lane: coordinates and distances in
// fps_soa's [x | y | z | d] vec4 form in sorted order, the original indices,
// per bucket and group the box (w of lo: 1 when a coordinate is not finite)
// and the farthest point (every valid distance starts at +inf: the lowest
// index). Padding slots have distance -1 and index NONE_IDX, empty buckets
// an empty box: never chosen, never rescanned.
@group(0) @binding(3) var<storage, read> fp_order: array<u32>;
@group(0) @binding(4) var<storage, read_write> fp_soa: array<f32>;
@group(0) @binding(5) var<storage, read_write> fp_idx: array<u32>;
@group(0) @binding(6) var<storage, read_write> fp_box: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> fp_stat: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read_write> fp_gbox: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> fp_gstat: array<vec2<u32>>;

@compute @workgroup_size(64)
fn fps_prepare(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    let nb = p.k; // buckets per cloud, a multiple of FB_GROUP
    let ng = nb / FB_GROUP;
    if (o >= p.b * ng) { return; }
    let b = o / ng;
    let g = o - b * ng;
    let nv = valid_count(b);
    let n4 = nb * FB_VEC4S;
    let xs = 16u * b * n4; // in floats: [x | y | z | d] of 4 n4 floats each
    let inf = bitcast<f32>(0x7f800000u);
    var glo = vec3<f32>(inf);
    var ghi = -glo;
    var gbad = 0.0;
    var gfirst = NONE_IDX;
    for (var k = g * FB_GROUP; k < (g + 1u) * FB_GROUP; k = k + 1u) {
        var lo = vec3<f32>(inf);
        var hi = -lo;
        var bad = 0.0;
        var first = NONE_IDX;
        for (var e = k * FB_POINTS; e < (k + 1u) * FB_POINTS; e = e + 1u) {
            var q = vec3<f32>(0.0);
            var d = -1.0;
            var idx = NONE_IDX;
            if (e < nv) {
                idx = fp_order[b * p.n + e];
                q = point(b, idx);
                d = inf;
                lo = min(lo, q);
                hi = max(hi, q);
                bad = select(bad, 1.0, !is_finite3(q));
                first = min(first, idx);
            }
            fp_soa[xs + e] = q.x;
            fp_soa[xs + 4u * n4 + e] = q.y;
            fp_soa[xs + 8u * n4 + e] = q.z;
            fp_soa[xs + 12u * n4 + e] = d;
            fp_idx[4u * b * n4 + e] = idx;
        }
        let at = b * nb + k;
        fp_box[2u * at] = vec4<f32>(lo, bad);
        fp_box[2u * at + 1u] = vec4<f32>(hi, 0.0);
        fp_stat[at] = vec2<u32>(bitcast<u32>(select(-1.0, inf, first != NONE_IDX)), first);
        glo = min(glo, lo);
        ghi = max(ghi, hi);
        gbad = max(gbad, bad);
        gfirst = min(gfirst, first);
    }
    fp_gbox[2u * o] = vec4<f32>(glo, gbad);
    fp_gbox[2u * o + 1u] = vec4<f32>(ghi, 0.0);
    fp_gstat[o] = vec2<u32>(bitcast<u32>(select(-1.0, inf, gfirst != NONE_IDX)), gfirst);
}

@group(0) @binding(5) var<storage, read> fb_idx: array<vec4<u32>>;
@group(0) @binding(6) var<storage, read> fb_box: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> fb_stat: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read> fb_gbox: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> fb_gstat: array<vec2<u32>>;

// One bucket against q: rescanned when its bound is below its farthest
// distance (or a coordinate is not finite); its (distance bits, index).
fn fps_bucket(b: u32, n4: u32, at: u32, k: u32, q: vec3<f32>, rescan_all: bool) -> vec2<u32> {
    let lo = fb_box[2u * at];
    var st = fb_stat[at];
    if (!(box_bound(lo.xyz, fb_box[2u * at + 1u].xyz, q) >= bitcast<f32>(st.x)) | (lo.w != 0.0) | rescan_all) {
        let xs = b * 4u * n4;
        var m4 = vec4<f32>(-1.0);
        var i4 = vec4<u32>(NONE_IDX);
        for (var e = k * FB_VEC4S; e < (k + 1u) * FB_VEC4S; e = e + 1u) {
            let dx = fps_soa[xs + e] - vec4<f32>(q.x);
            let dy = fps_soa[xs + n4 + e] - vec4<f32>(q.y);
            let dz = fps_soa[xs + 2u * n4 + e] - vec4<f32>(q.z);
            let d = min(fps_soa[xs + 3u * n4 + e], ((dx * dx) * p.one + (dy * dy) * p.one) + (dz * dz) * p.one);
            fps_soa[xs + 3u * n4 + e] = d;
            let oi = fb_idx[b * n4 + e];
            let better = (d > m4) | ((d == m4) & (oi < i4));
            m4 = select(m4, d, better);
            i4 = select(i4, oi, better);
        }
        var bm = m4.x;
        var bi = i4.x;
        for (var c = 1u; c < 4u; c = c + 1u) {
            let better = farther(m4[c], i4[c], bm, bi);
            bm = select(bm, m4[c], better);
            bi = select(bi, i4[c], better);
        }
        st = vec2<u32>(bitcast<u32>(bm), bi);
        fb_stat[at] = st;
    }
    return st;
}

// The steps j0..j1 of one cloud per workgroup (p.k buckets per cloud). One
// subgroup's worth of lanes: llvmpipe's barriers cost more than the bound
// tests a wider workgroup would share.
const FB_WG: u32 = 8u;
var<workgroup> fb_red_d: array<f32, FB_WG>;
var<workgroup> fb_red_i: array<u32, FB_WG>;

@compute @workgroup_size(FB_WG)
fn fps_buckets(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let nv = valid_count(b);
    let nb = p.k;
    let ngv = (nv + FB_POINTS * FB_GROUP - 1u) / (FB_POINTS * FB_GROUP);
    let n4 = nb * FB_VEC4S;
    let gb = b * (nb / FB_GROUP);
    if ((p.first == 1u) & (t == 0u)) { fps_out[b * p.m] = 0u; }
    var sel = select(fps_out[b * p.m + max(p.j0, 1u) - 1u], 0u, p.first == 1u);
    let steps = min(p.j1, nv);
    for (var s = max(p.j0, 1u); s < steps; s = s + 1u) {
        let q = point(b, sel);
        let rescan_all = !is_finite3(q);
        var best = -1.0;
        var best_i = NONE_IDX;
        for (var g = t; g < ngv; g = g + FB_WG) {
            let lo = fb_gbox[2u * (gb + g)];
            var gs = fb_gstat[gb + g];
            if (!(box_bound(lo.xyz, fb_gbox[2u * (gb + g) + 1u].xyz, q) >= bitcast<f32>(gs.x)) | (lo.w != 0.0) | rescan_all) {
                var gm = -1.0;
                var gi = NONE_IDX;
                for (var k = g * FB_GROUP; k < (g + 1u) * FB_GROUP; k = k + 1u) {
                    let st = fps_bucket(b, n4, b * nb + k, k, q, rescan_all);
                    let better = farther(bitcast<f32>(st.x), st.y, gm, gi);
                    gm = select(gm, bitcast<f32>(st.x), better);
                    gi = select(gi, st.y, better);
                }
                gs = vec2<u32>(bitcast<u32>(gm), gi);
                fb_gstat[gb + g] = gs;
            }
            let better = farther(bitcast<f32>(gs.x), gs.y, best, best_i);
            best = select(best, bitcast<f32>(gs.x), better);
            best_i = select(best_i, gs.y, better);
        }
        fb_red_d[t] = best;
        fb_red_i[t] = best_i;
        workgroupBarrier();
        for (var w = FB_WG / 2u; w > 0u; w = w / 2u) {
            if (t < w) {
                let od = fb_red_d[t + w];
                let oi = fb_red_i[t + w];
                if (farther(od, oi, fb_red_d[t], fb_red_i[t])) {
                    fb_red_d[t] = od;
                    fb_red_i[t] = oi;
                }
            }
            workgroupBarrier();
        }
        sel = fb_red_i[0];
        if (t == 0u) { fps_out[b * p.m + s] = sel; }
        workgroupBarrier();
    }
    if (p.j1 == p.m) {
        for (var s = max(nv, 1u) + t; s < p.m; s = s + FB_WG) {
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
    // Every distance from a non-finite query ranks as +inf: only the first k
    // points of a chunk can enter its list (ties go by index).
    let end = select(min(p.j1, nv), min(min(p.j1, nv), p.j0 + p.k), !is_finite3(q));
    for (var j = p.j0; j < end; j = j + 1u) {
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
