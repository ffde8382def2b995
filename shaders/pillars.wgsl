// Pillars (PointPillars, dissertation ch. 3.3.1): points binned into vertical
// BEV columns, at most T points per pillar (a Philox-random subset when more),
// 9 features per point; and the scatter of per-point features into the BEV
// pseudo-image by a per-cell maximum. No padding to a maximum pillar count:
// the work grows with the points (a radix sort, see sort.wgsl); the BEV
// image itself is the only grid-sized thing.
//!include common
//!include philox

struct Params {
    n: u32,            // points
    nx: u32,
    ny: u32,
    t_max: u32,        // T: points kept per pillar
    lo: vec4<f32>,     // range min (x, y, z, -)
    hi: vec4<f32>,     // range max
    size: vec4<f32>,   // pillar size (dx, dy, 1/dx, 1/dy)
    seed_lo: u32,
    seed_hi: u32,
    stream: u32,
    one: f32,
}
@group(0) @binding(0) var<uniform> p: Params;

const NONE: u32 = 0xffffffffu;

fn n_cells() -> u32 {
    return p.nx * p.ny;
}

// ---- cell and random key of each point ----
@group(0) @binding(1) var<storage, read> pts: array<f32>;
@group(0) @binding(2) var<storage, read_write> cell_out: array<u32>;
@group(0) @binding(3) var<storage, read_write> rkey_out: array<u32>;

// Range is half-open [min, max) on x, y and z; NaN is out of range. Out of
// range points get the key n_cells (past every segment).
@compute @workgroup_size(256)
fn pillar_cells(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.n) { return; }
    let q = vec3<f32>(pts[e * 4u], pts[e * 4u + 1u], pts[e * 4u + 2u]);
    let inside = all(q >= p.lo.xyz) & all(q < p.hi.xyz);
    let fx = floor((q.x - p.lo.x) * p.size.z);
    let fy = floor((q.y - p.lo.y) * p.size.w);
    // Rounding can put x just below max into column nx: clamp.
    let ix = min(u32(max(fx, 0.0)), p.nx - 1u);
    let iy = min(u32(max(fy, 0.0)), p.ny - 1u);
    cell_out[e] = select(n_cells(), iy * p.nx + ix, inside);
    let w = philox4x32_10(vec4<u32>(e / 4u, p.stream, 0u, 0u), vec2<u32>(p.seed_lo, p.seed_hi));
    rkey_out[e] = w[e % 4u];
}

// ---- the cell of each sorted payload, as the key of the second sort ----
@group(0) @binding(1) var<storage, read> rk_cells: array<u32>;
@group(0) @binding(2) var<storage, read> rk_vals: array<u32>;
@group(0) @binding(3) var<storage, read_write> rk_out: array<u32>;

@compute @workgroup_size(256)
fn pillar_rekey(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    if (s >= p.n) { return; }
    rk_out[s] = rk_cells[rk_vals[s]];
}

// ---- keep the first T points of each pillar (sorted by random key) ----
@group(0) @binding(1) var<storage, read> as_keys: array<u32>;
@group(0) @binding(2) var<storage, read> as_vals: array<u32>;
@group(0) @binding(3) var<storage, read> as_start: array<u32>;
@group(0) @binding(4) var<storage, read_write> pillar_out: array<u32>;

@compute @workgroup_size(256)
fn pillar_assign(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    if (s >= p.n) { return; }
    let cell = as_keys[s];
    let valid = cell < n_cells();
    let rank = s - as_start[min(cell, n_cells() - 1u)];
    pillar_out[as_vals[s]] = select(NONE, cell, valid & (rank < p.t_max));
}

// ---- the mean of each pillar's kept points, at its first sorted position ----
@group(0) @binding(1) var<storage, read> m_pts: array<f32>;
@group(0) @binding(2) var<storage, read> m_keys: array<u32>;
@group(0) @binding(3) var<storage, read> m_vals: array<u32>;
@group(0) @binding(4) var<storage, read> m_end: array<u32>;
@group(0) @binding(5) var<storage, read_write> m_mean: array<f32>;

// One invocation per sorted position; the first of each pillar sums its kept
// points in sorted order (once per pillar, not once per point).
@compute @workgroup_size(256)
fn pillar_means(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s0 = linear_index(gid, nwg, 256u);
    if (s0 >= p.n) { return; }
    let cell = m_keys[s0];
    if ((cell >= n_cells()) | ((s0 > 0u) && (m_keys[max(s0, 1u) - 1u] == cell))) { return; }
    let s1 = min(m_end[cell], s0 + p.t_max);
    var sum = vec3<f32>(0.0);
    for (var s = s0; s < s1; s = s + 1u) {
        let i = m_vals[s];
        sum = sum + vec3<f32>(m_pts[i * 4u], m_pts[i * 4u + 1u], m_pts[i * 4u + 2u]);
    }
    let mean = sum / f32(s1 - s0);
    m_mean[s0 * 3u] = mean.x;
    m_mean[s0 * 3u + 1u] = mean.y;
    m_mean[s0 * 3u + 2u] = mean.z;
}

// ---- the 9 features of each kept point ----
@group(0) @binding(1) var<storage, read> f_pts: array<f32>;
@group(0) @binding(2) var<storage, read> f_pillar: array<u32>;
@group(0) @binding(3) var<storage, read> f_mean: array<f32>;
@group(0) @binding(4) var<storage, read> f_start: array<u32>;
@group(0) @binding(5) var<storage, read_write> f_out: array<f32>;

// x, y, z, r, offsets to the mean of the pillar's kept points (summed in
// their sorted order by pillar_means), x/y offsets to the pillar centre.
// Points that are out of range or beyond the cap get zeros.
@compute @workgroup_size(256)
fn pillar_features(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.n) { return; }
    let cell = f_pillar[e];
    let o = e * 9u;
    if (cell == NONE) {
        for (var j = 0u; j < 9u; j = j + 1u) { f_out[o + j] = 0.0; }
        return;
    }
    let m = f_start[cell] * 3u;
    let mean = vec3<f32>(f_mean[m], f_mean[m + 1u], f_mean[m + 2u]);
    let q = vec4<f32>(f_pts[e * 4u], f_pts[e * 4u + 1u], f_pts[e * 4u + 2u], f_pts[e * 4u + 3u]);
    let cx = p.lo.x + ((f32(cell % p.nx) + 0.5) * p.size.x) * p.one;
    let cy = p.lo.y + ((f32(cell / p.nx) + 0.5) * p.size.y) * p.one;
    f_out[o] = q.x;
    f_out[o + 1u] = q.y;
    f_out[o + 2u] = q.z;
    f_out[o + 3u] = q.w;
    f_out[o + 4u] = q.x - mean.x;
    f_out[o + 5u] = q.y - mean.y;
    f_out[o + 6u] = q.z - mean.z;
    f_out[o + 7u] = q.x - cx;
    f_out[o + 8u] = q.y - cy;
}

// ---- pillar_scatter_max: bev[c, cell] = max over the cell's points ----
// Max is exact and order-free, so u32 atomics on order-preserving keys are
// deterministic. Key 0 marks an empty cell: no real value maps to it (NaN is
// made the positive quiet NaN, which propagates as the largest key).
struct ScatterParams {
    n: u32,        // points
    c: u32,        // channels
    cells: u32,    // nx * ny
    cf: u32,       // 1: features are [C, N] (channels first), 0: [N, C]
}
@group(0) @binding(0) var<uniform> sp: ScatterParams;

// The per-(point, channel) kernels run on a 2-D grid: x over points in
// 256-lane rows, y over channels (no division per element).
fn sp_point(wid: vec3<u32>, lid: vec3<u32>) -> u32 {
    return wid.x * 256u + lid.x;
}

// Index of (point e, channel c) in the features.
fn sp_feature(e: u32, c: u32) -> u32 {
    return select(e * sp.c + c, c * sp.n + e, sp.cf == 1u);
}

fn order_key(v: f32) -> u32 {
    let b = select(bitcast<u32>(v), 0x7fc00000u, is_nan(v));
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

fn from_order_key(k: u32) -> f32 {
    return bitcast<f32>(select(~k, k & 0x7fffffffu, (k & 0x80000000u) != 0u));
}

@group(0) @binding(1) var<storage, read_write> bev_clear: array<u32>;

@compute @workgroup_size(256)
fn scatter_max_clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 256u);
    if (i < sp.c * sp.cells) { bev_clear[i] = 0u; }
}

@group(0) @binding(1) var<storage, read> sm_feat: array<f32>;
@group(0) @binding(2) var<storage, read> sm_pillar: array<u32>;
@group(0) @binding(3) var<storage, read_write> bev_keys: array<atomic<u32>>;

// One invocation per (point, channel); points without a pillar are skipped.
@compute @workgroup_size(256)
fn scatter_max_points(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let e = sp_point(wid, lid);
    let c = wid.y;
    if (e >= sp.n) { return; }
    let cell = sm_pillar[e];
    if (cell >= sp.cells) { return; }
    atomicMax(&bev_keys[c * sp.cells + cell], order_key(sm_feat[sp_feature(e, c)]));
}

@group(0) @binding(1) var<storage, read_write> bev_final: array<u32>;

// Keys back to floats in place; empty cells exactly 0.
@compute @workgroup_size(256)
fn scatter_max_finish(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 256u);
    if (i >= sp.c * sp.cells) { return; }
    let k = bev_final[i];
    bev_final[i] = select(bitcast<u32>(from_order_key(k)), 0u, k == 0u);
}

// ---- backward: the gradient goes to the lowest-index point holding the max ----
@group(0) @binding(1) var<storage, read> bw_feat: array<f32>;
@group(0) @binding(2) var<storage, read> bw_pillar: array<u32>;
@group(0) @binding(3) var<storage, read> bw_bev: array<f32>;
@group(0) @binding(4) var<storage, read_write> bw_arg: array<atomic<u32>>;

fn same_value(a: f32, b: f32) -> bool {
    return (bitcast<u32>(a) == bitcast<u32>(b)) | (a == b) | (is_nan(a) & is_nan(b));
}

@compute @workgroup_size(256)
fn scatter_max_argmin(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let e = sp_point(wid, lid);
    let c = wid.y;
    if (e >= sp.n) { return; }
    let cell = bw_pillar[e];
    if (cell >= sp.cells) { return; }
    if (same_value(bw_feat[sp_feature(e, c)], bw_bev[c * sp.cells + cell])) {
        atomicMin(&bw_arg[c * sp.cells + cell], e);
    }
}

@group(0) @binding(1) var<storage, read_write> arg_clear: array<u32>;

@compute @workgroup_size(256)
fn scatter_max_arg_clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, 256u);
    if (i < sp.c * sp.cells) { arg_clear[i] = NONE; }
}

@group(0) @binding(1) var<storage, read> g_pillar: array<u32>;
@group(0) @binding(2) var<storage, read> g_arg: array<u32>;
@group(0) @binding(3) var<storage, read> g_dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> g_dx: array<f32>;

@compute @workgroup_size(256)
fn scatter_max_grad(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let e = sp_point(wid, lid);
    let c = wid.y;
    if (e >= sp.n) { return; }
    let cell = g_pillar[e];
    let at = c * sp.cells + min(cell, sp.cells - 1u);
    g_dx[sp_feature(e, c)] = select(0.0, g_dy[at], (cell < sp.cells) & (g_arg[at] == e));
}
