// softmax and log_softmax over one axis of x viewed as [outer, len, inner]:
// one invocation per row, three passes (max, sum of exp, write).
// Rows that contain NaN, or are all -inf, give NaN (as torch does).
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
    var nan = false;
    for (var j = 0u; j < p.len; j = j + 1u) {
        let v = x[base + j * p.inner];
        nan = nan | is_nan(v); // `|`, not `||`: short-circuit branches in a loop cost llvmpipe ~200x here
        m = max(m, v);
    }
    var s = 0.0;
    for (var j = 0u; j < p.len; j = j + 1u) {
        s = s + exp(x[base + j * p.inner] - m);
    }
    let qnan = bitcast<f32>(0x7fc00000u);
    let log_s = log(s);
    for (var j = 0u; j < p.len; j = j + 1u) {
        let d = x[base + j * p.inner] - m;
        var out = select(exp(d) / s, d - log_s, LOG);
        if (nan | (m == bitcast<f32>(0xff800000u))) { out = qnan; }
        y[base + j * p.inner] = out;
    }
}
