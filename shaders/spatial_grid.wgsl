// Loops: llvmpipe ends all loops of an invocation after 65535 iterations in
// total (see topk.wgsl); a query visits its cells and their points, so a
// query whose search region holds more than about 60k points (a pile of
// identical points) is cut short on llvmpipe. Real clouds are far below it.
//
// A uniform grid over each cloud for exact kNN and ball query on large
// clouds. Per cloud: the bounding box of its valid points sets a cubic cell
// size for about two points per cell (at most `cap` cells, at most 1024 per
// axis); the points are sorted by cell (a radix sort, see sort.wgsl) and
// copied in that order with their indices; a query then visits only nearby
// cells. Results are exact and equal to the brute-force ones: candidates are
// ranked by (d2, index) whatever order the cells are visited in.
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
    _p0: u32,
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

const INF: u32 = 0x7f800000u;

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

// ---- the grid of each cloud: grid[b * 8 ..] = min x, y, z, 1 / h, h, gx, gy, gz ----
@group(0) @binding(3) var<storage, read_write> grid_out: array<u32>;
var<workgroup> lo_x: array<f32, 256>;
var<workgroup> lo_y: array<f32, 256>;
var<workgroup> lo_z: array<f32, 256>;
var<workgroup> hi_x: array<f32, 256>;
var<workgroup> hi_y: array<f32, 256>;
var<workgroup> hi_z: array<f32, 256>;

@compute @workgroup_size(256)
fn grid_bounds(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let nv = valid_count(b);
    var lo = vec3<f32>(bitcast<f32>(INF));
    var hi = vec3<f32>(-bitcast<f32>(INF));
    for (var j = t; j < nv; j = j + 256u) {
        let q = point(b, j);
        // Non-finite points stay out of the box (they are clamped into edge cells).
        let ok = (abs(q.x) < 3e38) & (abs(q.y) < 3e38) & (abs(q.z) < 3e38);
        lo = select(lo, min(lo, q), ok);
        hi = select(hi, max(hi, q), ok);
    }
    lo_x[t] = lo.x; lo_y[t] = lo.y; lo_z[t] = lo.z;
    hi_x[t] = hi.x; hi_y[t] = hi.y; hi_z[t] = hi.z;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            lo_x[t] = min(lo_x[t], lo_x[t + w]); lo_y[t] = min(lo_y[t], lo_y[t + w]); lo_z[t] = min(lo_z[t], lo_z[t + w]);
            hi_x[t] = max(hi_x[t], hi_x[t + w]); hi_y[t] = max(hi_y[t], hi_y[t + w]); hi_z[t] = max(hi_z[t], hi_z[t + w]);
        }
        workgroupBarrier();
    }
    if (t != 0u) { return; }
    var mn = vec3<f32>(lo_x[0], lo_y[0], lo_z[0]);
    var ext = vec3<f32>(hi_x[0], hi_y[0], hi_z[0]) - mn;
    // Empty clouds and non-finite boxes: one cell.
    let finite = (ext.x >= 0.0) & (ext.y >= 0.0) & (ext.z >= 0.0) & (ext.x < 1e30) & (ext.y < 1e30) & (ext.z < 1e30);
    mn = select(vec3<f32>(0.0), mn, finite);
    ext = select(vec3<f32>(0.0), ext, finite);
    let e = max(ext.x, max(ext.y, ext.z));
    var h = 1.0;
    var g = vec3<u32>(1u);
    if (e > 0.0) {
        // Flat axes count as a thousandth of the largest for the volume.
        let vol_ext = max(ext, vec3<f32>(e * 1e-3));
        let target_cells = f32(min(max(nv / 8u, 1u), p.cap));
        h = pow(vol_ext.x * vol_ext.y * vol_ext.z / target_cells, 1.0 / 3.0);
        h = max(h, e / 1024.0);
        for (var tries = 0u; tries < 64u; tries = tries + 1u) {
            g = vec3<u32>(clamp(ceil(ext / h), vec3<f32>(1.0), vec3<f32>(1024.0)));
            if (g.x * g.y * g.z <= p.cap) { break; }
            h = h * 1.25;
        }
    }
    let o = b * 8u;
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

fn grid_min(b: u32) -> vec3<f32> {
    return vec3<f32>(bitcast<f32>(grid[b * 8u]), bitcast<f32>(grid[b * 8u + 1u]), bitcast<f32>(grid[b * 8u + 2u]));
}

fn grid_dims(b: u32) -> vec3<i32> {
    return vec3<i32>(i32(grid[b * 8u + 5u]), i32(grid[b * 8u + 6u]), i32(grid[b * 8u + 7u]));
}

// The cell of a position (clamped into the grid), per axis.
fn cell_of(b: u32, q: vec3<f32>) -> vec3<i32> {
    let f = (q - grid_min(b)) * bitcast<f32>(grid[b * 8u + 3u]);
    // Compare in f32 before converting, so huge or NaN coordinates clamp too.
    let top = vec3<f32>(grid_dims(b) - vec3<i32>(1));
    let nan = vec3<bool>(is_nan(f.x), is_nan(f.y), is_nan(f.z));
    return vec3<i32>(clamp(select(f, vec3<f32>(0.0), nan), vec3<f32>(0.0), top));
}

fn cell_key(b: u32, c: vec3<i32>) -> u32 {
    let g = grid_dims(b);
    return b * p.cap + u32((c.z * g.y + c.y) * g.x + c.x);
}

// ---- the cell key of every point (invalid points: b * cap, past every segment) ----
@group(0) @binding(4) var<storage, read_write> keys_out: array<u32>;

@compute @workgroup_size(256)
fn grid_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.b * p.n) { return; }
    let b = e / p.n;
    let i = e % p.n;
    keys_out[e] = select(p.b * p.cap, cell_key(b, cell_of(b, point(b, i))), i < valid_count(b));
}

// ---- the cell key of every query: queries are processed in cell order, so
// the 8 lanes of a SIMD group search the same cells (coherent loops and
// loads: 1.8x faster kNN on llvmpipe than in input order) ----
@group(0) @binding(1) var<storage, read> qk_queries: array<f32>;
@group(0) @binding(2) var<storage, read> qk_grid: array<u32>;
@group(0) @binding(3) var<storage, read_write> qk_out: array<u32>;

@compute @workgroup_size(256)
fn grid_query_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 256u);
    if (o >= p.b * p.m) { return; }
    let b = o / p.m;
    let at = o * 3u;
    let q = vec3<f32>(qk_queries[at], qk_queries[at + 1u], qk_queries[at + 2u]);
    let g = vec3<i32>(i32(qk_grid[b * 8u + 5u]), i32(qk_grid[b * 8u + 6u]), i32(qk_grid[b * 8u + 7u]));
    let mn = vec3<f32>(bitcast<f32>(qk_grid[b * 8u]), bitcast<f32>(qk_grid[b * 8u + 1u]), bitcast<f32>(qk_grid[b * 8u + 2u]));
    let f = (q - mn) * bitcast<f32>(qk_grid[b * 8u + 3u]);
    let nan = vec3<bool>(is_nan(f.x), is_nan(f.y), is_nan(f.z));
    let c = vec3<i32>(clamp(select(f, vec3<f32>(0.0), nan), vec3<f32>(0.0), vec3<f32>(g - vec3<i32>(1))));
    qk_out[o] = b * p.cap + u32((c.z * g.y + c.y) * g.x + c.x);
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

// ---- queries ----
@group(0) @binding(1) var<storage, read> queries: array<f32>;
@group(0) @binding(2) var<storage, read> sorted_pts: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> seg_start: array<u32>;
@group(0) @binding(5) var<storage, read> seg_end: array<u32>;
@group(0) @binding(6) var<storage, read_write> out_idx: array<u32>;
@group(0) @binding(7) var<storage, read_write> out_val: array<u32>;
@group(0) @binding(8) var<storage, read> query_order: array<u32>;

fn query(b: u32, i: u32) -> vec3<f32> {
    let at = (b * p.m + i) * 3u;
    return vec3<f32>(queries[at], queries[at + 1u], queries[at + 2u]);
}

fn knn_cell(key: u32, q: vec3<f32>) {
    for (var s = seg_start[key]; s < seg_end[key]; s = s + 1u) {
        let e = sorted_pts[s];
        topk_insert(rank_d2(e.xyz, q), bitcast<u32>(e.w), p.k);
    }
}

// Shells of cells at Chebyshev distance r = 0, 1, 2, ... around the query's
// cell. After shell r every point not yet visited is at least r h away (also
// for queries outside the grid), so the search stops once the k-th distance
// is below (r - 0.01)^2 h^2: the margin covers the rounding of the cell
// assignment. Unfilled slots repeat the last neighbour; an empty cloud
// gives index 0 and distance +inf (as knn_brute).
@compute @workgroup_size(64)
fn knn_grid(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let sorted_o = linear_index(gid, nwg, 64u);
    if (sorted_o >= p.b * p.m) { return; }
    let o = query_order[sorted_o];
    let b = o / p.m;
    let q = query(b, o % p.m);
    let c = cell_of(b, q);
    let g = grid_dims(b);
    let h = bitcast<f32>(grid[b * 8u + 4u]);
    let reach = max(max(c.x, g.x - 1 - c.x), max(max(c.y, g.y - 1 - c.y), max(c.z, g.z - 1 - c.z)));
    topk_clear();
    for (var r = 0; r <= reach; r = r + 1) {
        let z0 = max(c.z - r, 0);
        let z1 = min(c.z + r, g.z - 1);
        let y0 = max(c.y - r, 0);
        let y1 = min(c.y + r, g.y - 1);
        for (var z = z0; z <= z1; z = z + 1) {
            for (var y = y0; y <= y1; y = y + 1) {
                let face = (abs(z - c.z) == r) | (abs(y - c.y) == r);
                // Off the z/y faces only the two x ends belong to the shell.
                let x_step = select(max(2 * r, 1), 1, face);
                for (var x = c.x - r; x <= c.x + r; x = x + x_step) {
                    if ((x >= 0) & (x < g.x)) {
                        knn_cell(cell_key(b, vec3<i32>(x, y, z)), q);
                    }
                }
            }
        }
        // Shells 0..r are done: every other point is more than r h away.
        let bound = (f32(r) - 0.01) * h;
        if ((top_n >= p.k) & (r > 0)) {
            if (top_wd < bound * bound) { break; }
        }
    }
    let found = top_n;
    let last = max(found, 1u) - 1u;
    for (var s = 0u; s < p.k; s = s + 1u) {
        let src_slot = min(s, last);
        out_idx[o * p.k + s] = select(0u, top_i_at(src_slot), found > 0u);
        out_val[o * p.k + s] = select(INF, bitcast<u32>(top_d_at(src_slot)), found > 0u);
    }
}

// Ball query: every cell the ball touches (widened by a thousandth of a cell
// for rounding); of all hits (d2 < r2) the k lowest indices, ascending.
@compute @workgroup_size(64)
fn ball_query_grid(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let sorted_o = linear_index(gid, nwg, 64u);
    if (sorted_o >= p.b * p.m) { return; }
    let o = query_order[sorted_o];
    let b = o / p.m;
    let q = query(b, o % p.m);
    let g = grid_dims(b);
    let inv_h = bitcast<f32>(grid[b * 8u + 3u]);
    let f0 = (q - vec3<f32>(p.radius) - grid_min(b)) * inv_h - vec3<f32>(1e-3);
    let f1 = (q + vec3<f32>(p.radius) - grid_min(b)) * inv_h + vec3<f32>(1e-3);
    let top = vec3<f32>(g - vec3<i32>(1));
    let c0 = vec3<i32>(clamp(floor(f0), vec3<f32>(0.0), top));
    let c1 = vec3<i32>(clamp(floor(f1), vec3<f32>(-1.0), top));
    topk_clear();
    for (var z = c0.z; z <= c1.z; z = z + 1) {
        for (var y = c0.y; y <= c1.y; y = y + 1) {
            for (var x = c0.x; x <= c1.x; x = x + 1) {
                let key = cell_key(b, vec3<i32>(x, y, z));
                for (var s = seg_start[key]; s < seg_end[key]; s = s + 1u) {
                    let e = sorted_pts[s];
                    if (d2(e.xyz, q) < p.radius2) {
                        // Equal distances: the list keeps the k lowest indices, ascending.
                        topk_insert(0.0, bitcast<u32>(e.w), p.k);
                    }
                }
            }
        }
    }
    for (var s = 0u; s < p.k; s = s + 1u) {
        out_idx[o * p.k + s] = select(select(top_i_at(0u), top_i_at(s), s < top_n), 0u, top_n == 0u);
    }
    out_val[o] = top_n;
}
