// softmax and log_softmax over one axis of x viewed as [outer, len, inner]:
// one invocation per row, three passes (max, sum of exp, write).
// Rows that contain NaN, or are all -inf, give NaN (as torch does) with no
// test of their own: a NaN, or -inf - -inf, makes the sum NaN, and every
// output divides by it or subtracts its log. (An explicit NaN flag carried
// through the first loop made llvmpipe ~170x slower on small rows.)
//!include common

struct Params {
    len: u32,
    inner: u32,
    n_rows: u32,
    _pad: u32,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

override LOG: bool = false;
const WG: u32 = 256u;

@compute @workgroup_size(WG)
fn softmax_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.n_rows) { return; }
    let base = (r / p.inner) * p.len * p.inner + r % p.inner;
    var m = bitcast<f32>(0xff800000u);
    for (var j = 0u; j < p.len; j = j + 1u) {
        m = max(m, x[base + j * p.inner]);
    }
    var s = 0.0;
    for (var j = 0u; j < p.len; j = j + 1u) {
        s = s + exp(x[base + j * p.inner] - m);
    }
    let log_s = log(s);
    for (var j = 0u; j < p.len; j = j + 1u) {
        let d = x[base + j * p.inner] - m;
        y[base + j * p.inner] = select(exp(d) / s, d - log_s, LOG);
    }
}

// ---- backward -------------------------------------------------------------
// softmax:      dx = y (dy - sum(dy y))
// log_softmax:  dx = dy - exp(y) sum(dy)
@group(0) @binding(1) var<storage, read> sb_y: array<f32>;
@group(0) @binding(2) var<storage, read> sb_g: array<f32>;
@group(0) @binding(3) var<storage, read_write> sb_dx: array<f32>;

@compute @workgroup_size(WG)
fn softmax_backward_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_index(gid, nwg, WG);
    if (r >= p.n_rows) { return; }
    let base = (r / p.inner) * p.len * p.inner + r % p.inner;
    var s = 0.0;
    for (var j = 0u; j < p.len; j = j + 1u) {
        let at = base + j * p.inner;
        s = s + select(sb_g[at] * sb_y[at], sb_g[at], LOG);
    }
    for (var j = 0u; j < p.len; j = j + 1u) {
        let at = base + j * p.inner;
        let y = sb_y[at];
        sb_dx[at] = select(y * (sb_g[at] - s), sb_g[at] - exp(y) * s, LOG);
    }
}
