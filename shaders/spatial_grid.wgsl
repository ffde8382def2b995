// Loops: llvmpipe ends all loops of an invocation after 65535 iterations in
// total (see src/shaders/gen_topk.rs), and a query's visits to cells and
// points grow with the data (a pile of identical points puts the whole cloud
// in one cell).
// So the query kernels are resumable: each dispatch runs at most `budget`
// iterations (one point or one step to the next cell each) and leaves a
// cursor and the list so far in buffers; the executor encodes enough
// dispatches for the worst case of a query (n points + 2 cap cells and rows,
// see neighbors.rs), and grid_check fails the run loudly (fault code 2) if
// any query is still unfinished after them. Before the search,
// grid_query_keys adds up the points in every query's own cell (a lower
// bound of the work: that cell is always scanned) and fails the run (fault
// code 1) when it exceeds the documented limit, before any search runs.
//
// A uniform grid over each cloud for exact kNN and ball query on large
// clouds. Per cloud: a box around its valid points (their bounding box cut
// to mean +- 4 standard deviations per axis, so that one far outlier does not
// make every cell huge) sets a cubic cell size for about eight points per
// cell (at most `cap` cells, at most 1024 per axis); points outside the box
// fall into the edge cells (clamping is a projection onto the box, which
// never increases distances, so the search bounds below stay valid); the
// points are sorted by cell (a radix sort, see sort.wgsl) and copied in that
// order with their indices; a query then visits only nearby cells. Results
// are exact and equal to the brute-force ones: candidates are ranked by
// (d2, index) whatever order the cells are visited in.
//!include common
//!include topk

struct Params {
    b: u32,          // batch
    n: u32,          // points per cloud
    m: u32,          // queries per cloud
    k: u32,          // neighbours
    radius2: f32,
    one: f32,
    has_count: u32,
    cap: u32,        // cells per cloud in the key space
    radius: f32,
    budget: u32,     // loop iterations per query and dispatch
    work_limit: u32, // most own-cell points of all queries, in units of 16
    cell_hint: u32,  // 1: grid word 4 of each cloud holds the cell size to use
    per_cell: u32,   // points per cell of the box the volume rule aims at
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

const INF: u32 = 0x7f800000u;
// Query cursor states.
const FRESH: u32 = 0u;
const ACTIVE: u32 = 1u;
const DONE: u32 = 2u;
// Fault codes (word 0 of the node's fault region).
const FAULT_WORK: u32 = 1u;
const FAULT_UNFINISHED: u32 = 2u;

fn d2(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = a - b;
    return ((d.x * d.x) * p.one + (d.y * d.y) * p.one) + (d.z * d.z) * p.one;
}

// The kNN ranking distance: NaN ranks as +inf (then by index).
fn rank_d2(a: vec3<f32>, b: vec3<f32>) -> f32 {
    let d = d2(a, b);
    return select(d, bitcast<f32>(INF), is_nan(d));
}

@group(0) @binding(1) var<storage, read> pts: array<f32>;
@group(0) @binding(2) var<storage, read> count: array<u32>;

fn point(b: u32, i: u32) -> vec3<f32> {
    let at = (b * p.n + i) * 3u;
    return vec3<f32>(pts[at], pts[at + 1u], pts[at + 2u]);
}

fn valid_count(b: u32) -> u32 {
    return select(p.n, min(count[b], p.n), p.has_count == 1u);
}

// One cloud's grid: its origin, 1 / h, the cell size h and the cells per axis.
struct Grid {
    mn: vec3<f32>,
    inv_h: f32,
    h: f32,
    g: vec3<i32>,
}

fn make_grid(w0: u32, w1: u32, w2: u32, w3: u32, w4: u32, w5: u32, w6: u32, w7: u32) -> Grid {
    return Grid(vec3<f32>(bitcast<f32>(w0), bitcast<f32>(w1), bitcast<f32>(w2)), bitcast<f32>(w3), bitcast<f32>(w4), vec3<i32>(i32(w5), i32(w6), i32(w7)));
}

// The cell of a position (clamped into the grid), per axis.
fn cell_in(gr: Grid, q: vec3<f32>) -> vec3<i32> {
    let f = (q - gr.mn) * gr.inv_h;
    // Compare in f32 before converting, so huge or NaN coordinates clamp too.
    let top = vec3<f32>(gr.g - vec3<i32>(1));
    let nan = vec3<bool>(is_nan(f.x), is_nan(f.y), is_nan(f.z));
    return vec3<i32>(clamp(select(f, vec3<f32>(0.0), nan), vec3<f32>(0.0), top));
}

fn key_in(gr: Grid, b: u32, c: vec3<i32>) -> u32 {
    return b * p.cap + u32((c.z * gr.g.y + c.y) * gr.g.x + c.x);
}

// ---- the grid of each cloud: grid[b * 8 ..] = min x, y, z, 1 / h, h, gx, gy, gz;
// after the b * 8 grid words the query cursors (8 words per query) ----
@group(0) @binding(3) var<storage, read_write> grid_out: array<u32>;
var<workgroup> lo_x: array<f32, 256>;
var<workgroup> lo_y: array<f32, 256>;
var<workgroup> lo_z: array<f32, 256>;
var<workgroup> hi_x: array<f32, 256>;
var<workgroup> hi_y: array<f32, 256>;
var<workgroup> hi_z: array<f32, 256>;
var<workgroup> sum_x: array<f32, 256>;
var<workgroup> sum_y: array<f32, 256>;
var<workgroup> sum_z: array<f32, 256>;
var<workgroup> finite_n: array<u32, 256>;

// Workgroup tree reductions over the 256 lanes (fixed order: deterministic).
fn reduce_box(t: u32) {
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            lo_x[t] = min(lo_x[t], lo_x[t + w]); lo_y[t] = min(lo_y[t], lo_y[t + w]); lo_z[t] = min(lo_z[t], lo_z[t + w]);
            hi_x[t] = max(hi_x[t], hi_x[t + w]); hi_y[t] = max(hi_y[t], hi_y[t + w]); hi_z[t] = max(hi_z[t], hi_z[t + w]);
            sum_x[t] = sum_x[t] + sum_x[t + w]; sum_y[t] = sum_y[t] + sum_y[t + w]; sum_z[t] = sum_z[t] + sum_z[t + w];
            finite_n[t] = finite_n[t] + finite_n[t + w];
        }
        workgroupBarrier();
    }
}

fn reduce_sums(t: u32) {
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            sum_x[t] = sum_x[t] + sum_x[t + w]; sum_y[t] = sum_y[t] + sum_y[t + w]; sum_z[t] = sum_z[t] + sum_z[t + w];
        }
        workgroupBarrier();
    }
}

// One workgroup per cloud; each lane loops over n / 256 points twice (the
// op refuses clouds whose loops would outrun the budget).
@compute @workgroup_size(256)
fn grid_bounds(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let nv = valid_count(b);
    var lo = vec3<f32>(bitcast<f32>(INF));
    var hi = vec3<f32>(-bitcast<f32>(INF));
    var sum = vec3<f32>(0.0);
    var cnt = 0u;
    for (var j = t; j < nv; j = j + 256u) {
        let q = point(b, j);
        // Non-finite points stay out of the box (they are clamped into edge cells).
        let ok = is_finite3(q);
        lo = select(lo, min(lo, q), ok);
        hi = select(hi, max(hi, q), ok);
        sum = select(sum, sum + q, ok);
        cnt = cnt + select(0u, 1u, ok);
    }
    lo_x[t] = lo.x; lo_y[t] = lo.y; lo_z[t] = lo.z;
    hi_x[t] = hi.x; hi_y[t] = hi.y; hi_z[t] = hi.z;
    sum_x[t] = sum.x; sum_y[t] = sum.y; sum_z[t] = sum.z;
    finite_n[t] = cnt;
    workgroupBarrier();
    reduce_box(t);
    let total = finite_n[0];
    let mean = vec3<f32>(sum_x[0], sum_y[0], sum_z[0]) / f32(max(total, 1u));
    workgroupBarrier();
    // The spread about the mean (a second pass: exact enough in f32).
    var sq = vec3<f32>(0.0);
    for (var j = t; j < nv; j = j + 256u) {
        let q = point(b, j);
        let d = q - mean;
        sq = select(sq, sq + d * d, is_finite3(q));
    }
    sum_x[t] = sq.x; sum_y[t] = sq.y; sum_z[t] = sq.z;
    workgroupBarrier();
    reduce_sums(t);
    if (t != 0u) { return; }
    let sigma = sqrt(vec3<f32>(sum_x[0], sum_y[0], sum_z[0]) / f32(max(total, 1u)));
    var bmin = vec3<f32>(lo_x[0], lo_y[0], lo_z[0]);
    var bmax = vec3<f32>(hi_x[0], hi_y[0], hi_z[0]);
    // Cut to mean +- 4 sigma where the spread is finite (never past the bounding box).
    let spread_ok = (sigma.x < 1e30) & (sigma.y < 1e30) & (sigma.z < 1e30) & (total > 0u);
    bmin = select(bmin, max(bmin, mean - 4.0 * sigma), spread_ok);
    bmax = select(bmax, min(bmax, mean + 4.0 * sigma), spread_ok);
    var mn = bmin;
    var ext = bmax - mn;
    // Empty clouds and non-finite boxes: one cell.
    let finite = (ext.x >= 0.0) & (ext.y >= 0.0) & (ext.z >= 0.0) & (ext.x < 1e30) & (ext.y < 1e30) & (ext.z < 1e30);
    mn = select(vec3<f32>(0.0), mn, finite);
    ext = select(vec3<f32>(0.0), ext, finite);
    let e = max(ext.x, max(ext.y, ext.z));
    let o = b * 8u;
    // A cell size the op wrote (pixel_knn: from the pixel spacing of its
    // maps, since surfaces put far more points in the cells they cross than
    // the volume rule assumes); read before the words are written below.
    let hint = bitcast<f32>(grid_out[o + 4u]);
    let hinted = (p.cell_hint == 1u) & is_finite(hint) & (hint > 0.0);
    var h = 1.0;
    var g = vec3<u32>(1u);
    if (e > 0.0) {
        // Flat axes count as a thousandth of the largest for the volume.
        let vol_ext = max(ext, vec3<f32>(e * 1e-3));
        let target_cells = f32(min(max(nv / max(p.per_cell, 1u), 1u), p.cap));
        h = select(pow(vol_ext.x * vol_ext.y * vol_ext.z / target_cells, 1.0 / 3.0), hint, hinted);
        h = max(h, e / 1024.0);
        for (var tries = 0u; tries < 64u; tries = tries + 1u) {
            g = vec3<u32>(clamp(ceil(ext / h), vec3<f32>(1.0), vec3<f32>(1024.0)));
            if (g.x * g.y * g.z <= p.cap) { break; }
            h = h * 1.25;
        }
    }
    grid_out[o] = bitcast<u32>(mn.x);
    grid_out[o + 1u] = bitcast<u32>(mn.y);
    grid_out[o + 2u] = bitcast<u32>(mn.z);
    grid_out[o + 3u] = bitcast<u32>(1.0 / h);
    grid_out[o + 4u] = bitcast<u32>(h);
    grid_out[o + 5u] = g.x;
    grid_out[o + 6u] = g.y;
    grid_out[o + 7u] = g.z;
}

@group(0) @binding(3) var<storage, read> grid: array<u32>;

fn load_grid(b: u32) -> Grid {
    let o = b * 8u;
    return make_grid(grid[o], grid[o + 1u], grid[o + 2u], grid[o + 3u], grid[o + 4u], grid[o + 5u], grid[o + 6u], grid[o + 7u]);
}

// ---- the cell key of every point (invalid points: b * cap, past every segment) ----
@group(0) @binding(4) var<storage, read_write> keys_out: array<u32>;

@compute @workgroup_size(256)
fn grid_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.b * p.n) { return; }
    let b = e / p.n;
    let i = e % p.n;
    let gr = load_grid(b);
    keys_out[e] = select(p.b * p.cap, key_in(gr, b, cell_in(gr, point(b, i))), i < valid_count(b));
}

// ---- the cell key of every query: queries are processed in cell order, so
// the 8 lanes of a SIMD group search the same cells (coherent loops and
// loads: 1.8x faster kNN on llvmpipe than in input order). Each query also
// adds the points of its own cell to the work estimate (fault word 1, in
// units of 16; a wrap of the sum counts as over the limit) ----
@group(0) @binding(1) var<storage, read> qk_queries: array<f32>;
@group(0) @binding(2) var<storage, read> qk_grid: array<u32>;
@group(0) @binding(3) var<storage, read_write> qk_out: array<u32>;
@group(0) @binding(4) var<storage, read> seg_start: array<u32>;
@group(0) @binding(5) var<storage, read> seg_end: array<u32>;
@group(0) @binding(6) var<storage, read_write> qk_fault: array<atomic<u32>>;

@compute @workgroup_size(256)
fn grid_query_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.m) { return; }
    let b = o / p.m;
    let at = o * 3u;
    let q = vec3<f32>(qk_queries[at], qk_queries[at + 1u], qk_queries[at + 2u]);
    let w = b * 8u;
    let gr = make_grid(qk_grid[w], qk_grid[w + 1u], qk_grid[w + 2u], qk_grid[w + 3u], qk_grid[w + 4u], qk_grid[w + 5u], qk_grid[w + 6u], qk_grid[w + 7u]);
    let key = key_in(gr, b, cell_in(gr, q));
    qk_out[o] = key;
    let units = (seg_end[key] - seg_start[key] + 15u) / 16u;
    if (units > 0u) {
        let before_add = atomicAdd(&qk_fault[1], units);
        let after_add = before_add + units;
        if ((after_add < before_add) | (after_add > p.work_limit)) {
            atomicMax(&qk_fault[0], FAULT_WORK);
        }
    }
}

// ---- the cursors start FRESH, or DONE when the work estimate failed the
// run (the searches then skip everything; the run returns an error) ----
@group(0) @binding(1) var<storage, read> ci_fault: array<u32>;
@group(0) @binding(2) var<storage, read_write> ci_cursor: array<u32>;

@compute @workgroup_size(256)
fn grid_cursor_init(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.m) { return; }
    ci_cursor[p.b * 8u + o * 8u + 6u] = select(FRESH, DONE, ci_fault[0] != 0u);
}

// ---- after the last search dispatch: a query that is not DONE would be a
// partial answer, so it fails the run ----
@group(0) @binding(1) var<storage, read_write> gc_fault: array<atomic<u32>>;
@group(0) @binding(2) var<storage, read> gc_cursor: array<u32>;

@compute @workgroup_size(256)
fn grid_check(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.m) { return; }
    if (gc_cursor[p.b * 8u + o * 8u + 6u] != DONE) {
        atomicMax(&gc_fault[0], FAULT_UNFINISHED);
    }
}

// ---- the points in cell order: (x, y, z, index within the cloud) ----
@group(0) @binding(2) var<storage, read> order: array<u32>;
@group(0) @binding(3) var<storage, read_write> sorted_out: array<vec4<f32>>;

@compute @workgroup_size(256)
fn grid_gather(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    if (s >= p.b * p.n) { return; }
    let e = order[s];
    let q = point(e / p.n, e % p.n);
    sorted_out[s] = vec4<f32>(q, bitcast<f32>(e % p.n));
}

// ---- queries: binding 3 is grid_out (the grid words, then the cursors) ----
@group(0) @binding(1) var<storage, read> queries: array<f32>;
@group(0) @binding(2) var<storage, read> sorted_pts: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> out_idx: array<u32>;
@group(0) @binding(7) var<storage, read_write> out_val: array<u32>;
@group(0) @binding(8) var<storage, read> query_order: array<u32>;
// knn_grid: the valid points per cloud (the points themselves when there is no count: then unread).
@group(0) @binding(9) var<storage, read> search_count: array<u32>;

fn query(b: u32, i: u32) -> vec3<f32> {
    let at = (b * p.m + i) * 3u;
    return vec3<f32>(queries[at], queries[at + 1u], queries[at + 2u]);
}

fn load_grid_rw(b: u32) -> Grid {
    let o = b * 8u;
    return make_grid(grid_out[o], grid_out[o + 1u], grid_out[o + 2u], grid_out[o + 3u], grid_out[o + 4u], grid_out[o + 5u], grid_out[o + 6u], grid_out[o + 7u]);
}

// Swaps axis 0 with axis a (1 or 2): an involution, so it maps both ways.
fn swap_axes(v: vec3<i32>, a: u32) -> vec3<i32> {
    return select(select(v, v.yxz, a == 1u), v.zyx, a == 2u);
}

// The list of an unfinished query: its entries so far (distances for kNN,
// 0 for ball query) from the outputs, their number from the cursor.
fn list_restore(o: u32, found: u32, with_d: bool) {
    for (var s = 0u; s < found; s = s + 1u) {
        var d = 0.0;
        if (with_d) { d = bitcast<f32>(out_val[o * p.k + s]); }
        topk_set(s, d, out_idx[o * p.k + s], p.k);
    }
    top_n = found;
}

fn cursor_save(cur: u32, r: i32, c: vec3<i32>, s: u32, e: u32) {
    grid_out[cur] = u32(r);
    grid_out[cur + 1u] = u32(c.x);
    grid_out[cur + 2u] = u32(c.y);
    grid_out[cur + 3u] = u32(c.z);
    grid_out[cur + 4u] = s;
    grid_out[cur + 5u] = e;
    grid_out[cur + 6u] = ACTIVE;
    grid_out[cur + 7u] = top_n;
}

// A lower bound on the distance from q (in cell c, original axes) to every
// point outside the block of shells 0..r: the nearest face of the block with
// cells behind it (at least r h away; points outside the box sit in edge
// cells, so faces at the grid's edge have nothing behind them). Less 0.01 h
// for the rounding of the cell assignment.
fn unvisited_bound(gr: Grid, q: vec3<f32>, c: vec3<i32>, r: i32) -> f32 {
    let far = vec3<f32>(bitcast<f32>(INF));
    let lo = gr.mn + vec3<f32>(c - vec3<i32>(r)) * gr.h;
    let hi = gr.mn + vec3<f32>(c + vec3<i32>(r + 1)) * gr.h;
    let d_lo = select(far, q - lo, c - vec3<i32>(r) > vec3<i32>(0));
    let d_hi = select(far, hi - q, c + vec3<i32>(r) < gr.g - vec3<i32>(1));
    let d = min(d_lo, d_hi);
    return min(d.x, min(d.y, d.z)) - 0.01 * gr.h;
}

// kNN by shells of cells at Chebyshev distance r = 0, 1, 2, ... around the
// query's cell. After shell r every point not yet visited lies beyond a
// face of the shells' block, at least r h away (also for queries and points
// outside the box: clamping is a projection), so the search stops once the
// k-th distance is below the nearest such face's (`unvisited_bound`).
// Unfilled slots repeat the last neighbour; an empty cloud gives index 0
// and distance +inf (as knn_brute).
//
// The walk runs in coordinates whose x axis is the grid's longest (u, v, w
// below): then the rows (v, w) of all shells number at most the cells, and
// a query's iterations stay under n + 2 cap (neighbors.rs sizes the chain).
// Each iteration inserts one point or steps to the next cell.
@compute @workgroup_size(64)
fn knn_grid(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let sorted_o = linear_index(gid, nwg, 64u);
    if (sorted_o >= p.b * p.m) { return; }
    let o = query_order[sorted_o];
    let cur = p.b * 8u + o * 8u;
    let state = grid_out[cur + 6u];
    if (state == DONE) { return; }
    let b = o / p.m;
    let q = query(b, o % p.m);
    if (!is_finite3(q)) {
        // Every distance from a non-finite query ranks as +inf, so its list
        // is the first k valid indices (ties go by index), without a walk.
        let nv = select(p.n, min(search_count[b], p.n), p.has_count == 1u);
        for (var j = 0u; j < p.k; j = j + 1u) {
            out_idx[o * p.k + j] = select(0u, min(j, nv - 1u), nv > 0u);
            out_val[o * p.k + j] = INF;
        }
        grid_out[cur + 6u] = DONE;
        return;
    }
    let gr = load_grid_rw(b);
    let a = select(select(0u, 1u, (gr.g.y > gr.g.x) & (gr.g.y >= gr.g.z)), 2u, (gr.g.z > gr.g.x) & (gr.g.z > gr.g.y));
    let c0 = cell_in(gr, q);
    let c = swap_axes(c0, a);
    let g = swap_axes(gr.g, a);
    let reach = max(max(c.x, g.x - 1 - c.x), max(max(c.y, g.y - 1 - c.y), max(c.z, g.z - 1 - c.z)));
    topk_clear();
    var r = 0;
    var at = c;
    var s = 0u;
    var e = 0u;
    if (state == FRESH) {
        let key = key_in(gr, b, swap_axes(c, a));
        s = seg_start[key];
        e = seg_end[key];
    } else {
        r = i32(grid_out[cur]);
        at = vec3<i32>(i32(grid_out[cur + 1u]), i32(grid_out[cur + 2u]), i32(grid_out[cur + 3u]));
        s = grid_out[cur + 4u];
        e = grid_out[cur + 5u];
        list_restore(o, grid_out[cur + 7u], true);
    }
    var done = false;
    for (var left = p.budget; left > 0u; left = left - 1u) {
        if (s < e) {
            let pt = sorted_pts[s];
            topk_insert(rank_d2(pt.xyz, q), bitcast<u32>(pt.w), p.k);
            s = s + 1u;
            continue;
        }
        // The next cell of this row: every x on the shell's faces, else the
        // two ends x = c.x -+ r. at.x = g.x marks a row with no cell.
        let face = (abs(at.z - c.z) == r) | (abs(at.y - c.y) == r);
        var nx = g.x;
        if (face) {
            if (at.x + 1 <= min(c.x + r, g.x - 1)) { nx = at.x + 1; }
        } else if ((at.x == c.x - r) & (c.x + r < g.x)) {
            nx = c.x + r;
        }
        if (nx < g.x) {
            at.x = nx;
        } else {
            // The next row (y, then z), or the first row of the next shell.
            at.y = at.y + 1;
            if (at.y > min(c.y + r, g.y - 1)) {
                at.z = at.z + 1;
                at.y = max(c.y - r, 0);
            }
            if (at.z > min(c.z + r, g.z - 1)) {
                // Shells 0..r are done: every other point lies beyond a face of their block.
                let bound = unvisited_bound(gr, q, c0, r);
                if ((r >= reach) | ((top_n >= p.k) & (bound > 0.0) & (top_wd < bound * bound))) {
                    done = true;
                    break;
                }
                r = r + 1;
                at.z = max(c.z - r, 0);
                at.y = max(c.y - r, 0);
            }
            let row_face = (abs(at.z - c.z) == r) | (abs(at.y - c.y) == r);
            at.x = select(select(g.x, c.x + r, c.x + r < g.x), max(c.x - r, 0), row_face | (c.x - r >= 0));
        }
        if (at.x < g.x) {
            let key = key_in(gr, b, swap_axes(at, a));
            s = seg_start[key];
            e = seg_end[key];
        } else {
            s = 0u;
            e = 0u;
        }
    }
    if (!done) {
        for (var j = 0u; j < top_n; j = j + 1u) {
            out_idx[o * p.k + j] = top_i_at(j);
            out_val[o * p.k + j] = bitcast<u32>(top_d_at(j));
        }
        cursor_save(cur, r, at, s, e);
        return;
    }
    grid_out[cur + 6u] = DONE;
    let found = top_n;
    let last = max(found, 1u) - 1u;
    for (var j = 0u; j < p.k; j = j + 1u) {
        let src_slot = min(j, last);
        out_idx[o * p.k + j] = select(0u, top_i_at(src_slot), found > 0u);
        out_val[o * p.k + j] = select(INF, bitcast<u32>(top_d_at(src_slot)), found > 0u);
    }
}

// Ball query: every cell the ball touches (widened by a thousandth of a cell
// for rounding); of all hits (d2 < r2) the k lowest indices, ascending. Each
// iteration tests one point or steps to the next cell of the ball's box.
@compute @workgroup_size(64)
fn ball_query_grid(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let sorted_o = linear_index(gid, nwg, 64u);
    if (sorted_o >= p.b * p.m) { return; }
    let o = query_order[sorted_o];
    let cur = p.b * 8u + o * 8u;
    let state = grid_out[cur + 6u];
    if (state == DONE) { return; }
    let b = o / p.m;
    let q = query(b, o % p.m);
    let gr = load_grid_rw(b);
    let f0 = (q - vec3<f32>(p.radius) - gr.mn) * gr.inv_h - vec3<f32>(1e-3);
    let f1 = (q + vec3<f32>(p.radius) - gr.mn) * gr.inv_h + vec3<f32>(1e-3);
    let top = vec3<f32>(gr.g - vec3<i32>(1));
    let c0 = vec3<i32>(clamp(floor(f0), vec3<f32>(0.0), top));
    // Both ends clamp into the grid: points outside the box live in its edge cells.
    let c1 = vec3<i32>(clamp(floor(f1), vec3<f32>(0.0), top));
    topk_clear();
    var at = c0;
    var s = 0u;
    var e = 0u;
    var done = false;
    if (state == FRESH) {
        let key = key_in(gr, b, c0);
        s = seg_start[key];
        e = seg_end[key];
    } else {
        at = vec3<i32>(i32(grid_out[cur + 1u]), i32(grid_out[cur + 2u]), i32(grid_out[cur + 3u]));
        s = grid_out[cur + 4u];
        e = grid_out[cur + 5u];
        list_restore(o, grid_out[cur + 7u], false);
    }
    for (var left = p.budget; left > 0u; left = left - 1u) {
        if (s < e) {
            let pt = sorted_pts[s];
            if (d2(pt.xyz, q) < p.radius2) {
                // Equal distances: the list keeps the k lowest indices, ascending.
                topk_insert(0.0, bitcast<u32>(pt.w), p.k);
            }
            s = s + 1u;
            continue;
        }
        at.x = at.x + 1;
        if (at.x > c1.x) {
            at.x = c0.x;
            at.y = at.y + 1;
            if (at.y > c1.y) {
                at.y = c0.y;
                at.z = at.z + 1;
                if (at.z > c1.z) {
                    done = true;
                    break;
                }
            }
        }
        let key = key_in(gr, b, at);
        s = seg_start[key];
        e = seg_end[key];
    }
    if (!done) {
        for (var j = 0u; j < top_n; j = j + 1u) {
            out_idx[o * p.k + j] = top_i_at(j);
        }
        cursor_save(cur, 0, at, s, e);
        return;
    }
    grid_out[cur + 6u] = DONE;
    for (var j = 0u; j < p.k; j = j + 1u) {
        out_idx[o * p.k + j] = select(select(top_i_at(0u), top_i_at(j), j < top_n), 0u, top_n == 0u);
    }
    out_val[o] = top_n;
}
