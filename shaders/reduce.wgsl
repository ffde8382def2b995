// Reductions over one axis of x viewed as [outer, len, inner]: sum, mean,
// max, min (NaN-propagating), argmax, argmin (first index of the extreme; NaN
// counts as the extreme). OP is a ReduceOp code (REDUCE_*, src/shader_codes.rs).
// Deterministic: fixed summation order, Kahan-compensated sums.
//!include common

struct Params {
    outer: u32,
    len: u32,
    inner: u32,
    n_out: u32,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
// f32 results are stored as their bits, so one binding serves both output dtypes.
@group(0) @binding(2) var<storage, read_write> y: array<u32>;

override OP: u32 = 0u;
const WG: u32 = 256u;
const WG_TREE: u32 = 64u;

// Running state of one reduction: value, Kahan compensation, index.
struct Acc {
    v: f32,
    c: f32,
    i: u32,
}

fn acc_init() -> Acc {
    switch OP {
        case REDUCE_MAX, REDUCE_ARGMAX: { return Acc(bitcast<f32>(0xff800000u), 0.0, 0xffffffffu); } // -inf
        case REDUCE_MIN, REDUCE_ARGMIN: { return Acc(bitcast<f32>(0x7f800000u), 0.0, 0xffffffffu); } // +inf
        case REDUCE_SUM, REDUCE_MEAN, default: { return Acc(0.0, 0.0, 0u); }
    }
}

// Does (v, i) beat the current extreme (av, ai)? NaN beats numbers; ties go to the lower index.
fn beats(v: f32, i: u32, av: f32, ai: u32, want_max: bool) -> bool {
    let vn = is_nan(v);
    let an = is_nan(av);
    if (vn | an) {
        return vn & (!an | (i < ai));
    }
    if (v == av) {
        return i < ai;
    }
    return select((v < av), (v > av), want_max);
}

fn acc_add(a: Acc, v: f32, i: u32) -> Acc {
    switch OP {
        case REDUCE_SUM, REDUCE_MEAN: {
            // Kahan: c carries the low bits lost by the last addition.
            let yv = v - a.c;
            let t = a.v + yv;
            return Acc(t, (t - a.v) - yv, 0u);
        }
        case REDUCE_MAX, REDUCE_ARGMAX: {
            if (beats(v, i, a.v, a.i, true)) { return Acc(v, 0.0, i); }
            return a;
        }
        case REDUCE_MIN, REDUCE_ARGMIN, default: {
            if (beats(v, i, a.v, a.i, false)) { return Acc(v, 0.0, i); }
            return a;
        }
    }
}

// Merges two partial states; index ties resolve by index, so merge order does not matter for arg ops.
fn acc_merge(a: Acc, b: Acc) -> Acc {
    switch OP {
        case REDUCE_SUM, REDUCE_MEAN: {
            let yv = b.v - a.c - b.c;
            let t = a.v + yv;
            return Acc(t, (t - a.v) - yv, 0u);
        }
        case REDUCE_MAX, REDUCE_MIN, REDUCE_ARGMAX, REDUCE_ARGMIN, default: {
            if (b.i == 0xffffffffu) { return a; }
            return acc_add(a, b.v, b.i);
        }
    }
}

fn store(o: u32, a: Acc) {
    switch OP {
        case REDUCE_SUM: { y[o] = bitcast<u32>(a.v); }
        case REDUCE_MEAN: { y[o] = bitcast<u32>(a.v / f32(p.len)); }
        case REDUCE_MAX, REDUCE_MIN: { y[o] = bitcast<u32>(a.v); }
        case REDUCE_ARGMAX, REDUCE_ARGMIN, default: { y[o] = a.i; }
    }
}

// One invocation per output: for many outputs (the usual case).
@compute @workgroup_size(WG)
fn reduce_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, WG);
    if (o >= p.n_out) { return; }
    let outer = o / p.inner;
    let inner = o % p.inner;
    let base = outer * p.len * p.inner + inner;
    var a = acc_init();
    for (var j = 0u; j < p.len; j = j + 1u) {
        a = acc_add(a, x[base + j * p.inner], j);
    }
    store(o, a);
}

var<workgroup> tree_v: array<f32, WG_TREE>;
var<workgroup> tree_c: array<f32, WG_TREE>;
var<workgroup> tree_i: array<u32, WG_TREE>;

// One workgroup per output: for few outputs over a long axis. Lane t takes a
// contiguous chunk of the axis, then a fixed-shape tree merges the chunks in order.
@compute @workgroup_size(WG_TREE)
fn reduce_tree(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = wid.x + wid.y * nwg.x;
    let t = lid.x;
    let valid = o < p.n_out;
    let oo = min(o, p.n_out - 1u);
    let outer = oo / p.inner;
    let inner = oo % p.inner;
    let base = outer * p.len * p.inner + inner;
    let chunk = (p.len + WG_TREE - 1u) / WG_TREE;
    let j0 = min(t * chunk, p.len);
    let j1 = min(j0 + chunk, p.len);
    var a = acc_init();
    for (var j = j0; j < j1; j = j + 1u) {
        a = acc_add(a, x[base + j * p.inner], j);
    }
    tree_v[t] = a.v;
    tree_c[t] = a.c;
    tree_i[t] = a.i;
    workgroupBarrier();
    for (var s = WG_TREE / 2u; s > 0u; s = s / 2u) {
        if (t < s) {
            let m = acc_merge(Acc(tree_v[t], tree_c[t], tree_i[t]), Acc(tree_v[t + s], tree_c[t + s], tree_i[t + s]));
            tree_v[t] = m.v;
            tree_c[t] = m.c;
            tree_i[t] = m.i;
        }
        workgroupBarrier();
    }
    if ((t == 0u) & valid) {
        store(o, Acc(tree_v[0], tree_c[0], tree_i[0]));
    }
}

// ---- backward of reduce_max / reduce_min --------------------------------
// dx[o, j, i] = dy[o, i] where j is the forward's argmax/argmin idx[o, i], else 0.
@group(0) @binding(1) var<storage, read> as_idx: array<u32>;
@group(0) @binding(2) var<storage, read> as_g: array<f32>;
@group(0) @binding(3) var<storage, read_write> as_dx: array<f32>;

struct ArgScatterParams {
    len: u32,
    inner: u32,
    n: u32,   // elements of dx
    _pad: u32,
}
@group(0) @binding(0) var<uniform> ap: ArgScatterParams;

@compute @workgroup_size(WG)
fn arg_scatter(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, WG);
    if (e >= ap.n) { return; }
    let inner = e % ap.inner;
    let j = (e / ap.inner) % ap.len;
    let outer = e / (ap.inner * ap.len);
    let r = outer * ap.inner + inner;
    as_dx[e] = select(0.0, as_g[r], as_idx[r] == j);
}

// ---- sum_to: x summed back to a shape it broadcasts from ------------------
// The kept dims and the summed dims of x, each merged to at most three, with
// their strides; an output element's summands are walked in row-major order
// of the summed dims. Two forms: one lane per output (few summands each) and
// one workgroup per output (lanes take every 64th summand, Kahan-compensated,
// then a fixed tree): deterministic either way.
struct SumToParams {
    outputs: u32,
    count: u32,          // summands per output
    _p0: u32,
    _p1: u32,
    kept: vec4<u32>,     // kept dims (innermost last), 1 where unused
    kept_stride: vec4<u32>,
    red: vec4<u32>,      // summed dims
    red_stride: vec4<u32>,
    div_k2: vec4<u32>,   // magic numbers: / kept.z, / kept.y
    div_k1: vec4<u32>,
    div_r2: vec4<u32>,   // / red.z, / red.y
    div_r1: vec4<u32>,
}
@group(0) @binding(0) var<uniform> sq: SumToParams;
@group(0) @binding(1) var<storage, read> st_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> st_out: array<f32>;

// Offset in x of output element o's first summand.
fn sum_to_base(o: u32) -> u32 {
    let q2 = udiv(o, sq.div_k2);
    let c2 = o - q2 * sq.kept.z;
    let c0 = udiv(q2, sq.div_k1);
    let c1 = q2 - c0 * sq.kept.y;
    return c0 * sq.kept_stride.x + c1 * sq.kept_stride.y + c2 * sq.kept_stride.z;
}

// 1 when the summands are one run of consecutive elements (set per
// pipeline): then the offset is r itself, without the two divisions.
override ST_CONTIGUOUS: u32 = 0u;

// Offset of summand r from the first one.
fn sum_to_offset(r: u32) -> u32 {
    if (ST_CONTIGUOUS == 1u) { return r; }
    let q2 = udiv(r, sq.div_r2);
    let c2 = r - q2 * sq.red.z;
    let c0 = udiv(q2, sq.div_r1);
    let c1 = q2 - c0 * sq.red.y;
    return c0 * sq.red_stride.x + c1 * sq.red_stride.y + c2 * sq.red_stride.z;
}

@compute @workgroup_size(64)
fn sum_to_lanes(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let o = linear_index(gid, nwg, 64u);
    if (o >= sq.outputs) { return; }
    let base = sum_to_base(o);
    var s = 0.0;
    var c = 0.0;
    for (var r = 0u; r < sq.count; r = r + 1u) {
        let y = st_in[base + sum_to_offset(r)] - c;
        let t = s + y;
        c = (t - s) - y;
        s = t;
    }
    st_out[o] = s;
}

var<workgroup> st_tree: array<f32, 64>;

@compute @workgroup_size(64)
fn sum_to_groups(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let o = min(wid.x + wid.y * nwg.x, sq.outputs - 1u);
    let base = sum_to_base(o);
    var s = 0.0;
    var c = 0.0;
    for (var r = lid.x; r < sq.count; r = r + 64u) {
        let y = st_in[base + sum_to_offset(r)] - c;
        let t = s + y;
        c = (t - s) - y;
        s = t;
    }
    st_tree[lid.x] = s;
    workgroupBarrier();
    for (var half = 32u; half > 0u; half = half / 2u) {
        if (lid.x < half) {
            st_tree[lid.x] = st_tree[lid.x] + st_tree[lid.x + half];
        }
        workgroupBarrier();
    }
    if ((lid.x == 0u) & (wid.x + wid.y * nwg.x < sq.outputs)) {
        st_out[o] = st_tree[0];
    }
}
