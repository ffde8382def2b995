// Data movement: slice, permute, concat, reshape. Dtype-blind: 32-bit
// elements are moved as u32 words, f16 elements as half-words.
//
// copy_x32: for every index c of the iteration space `dims`,
//   dst[dst_base + sum c_k dst_strides_k] = src[src_base + sum c_k src_strides_k]
// copy_x16: for every 32-bit word of a contiguous destination of shape `dims`,
//   each of its two halves e takes src[src_base + sum c_k src_strides_k] (c the
//   index of e, with c[axis] shifted by -lo) when lo <= c[axis] < hi, and keeps
//   its old value otherwise. One invocation owns a whole word, so halves never race.
//!include common

struct Params {
    n: u32,          // copy_x32: iteration elements; copy_x16: destination words
    rank: u32,
    src_base: i32,
    dst_base: u32,
    axis: u32,       // copy_x16 only
    lo: u32,
    hi: u32,
    n_elems: u32,    // copy_x16: destination elements
    dims: array<vec4<u32>, 2>,
    src_strides: array<vec4<i32>, 2>,
    dst_strides: array<vec4<u32>, 2>,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;

const WG: u32 = 256u;

// copy_x32 over at most three dims laid onto the dispatch grid (x in WG
// chunks, y, z): no per-element index arithmetic, no loop (see elementwise.wgsl).
struct GridParams {
    d2: u32,
    d1: u32,
    d0: u32,
    src_base: i32,
    src_strides: vec4<i32>, // along (d2, d1, d0)
    dst_strides: vec4<u32>,
    dst_base: u32,
    _p0: u32,               // the struct rounds up to 16 bytes: spelt out, as in the Rust struct
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> g: GridParams;

@compute @workgroup_size(WG)
fn copy_x32_grid(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let c = wid.x * WG + lid.x;
    if (c >= g.d2) { return; }
    let s = g.src_base + i32(c) * g.src_strides.x + i32(wid.y) * g.src_strides.y + i32(wid.z) * g.src_strides.z;
    let d = g.dst_base + c * g.dst_strides.x + wid.y * g.dst_strides.y + wid.z * g.dst_strides.z;
    dst[d] = src[u32(s)];
}

fn src_stride(k: u32) -> i32 {
    return p.src_strides[k / 4u][k % 4u];
}

@compute @workgroup_size(WG)
fn copy_x32(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    var rem = i;
    var s = p.src_base;
    var d = p.dst_base;
    for (var k = p.rank; k > 0u; k = k - 1u) {
        let a = k - 1u;
        let n = p.dims[a / 4u][a % 4u];
        let c = rem % n;
        rem = rem / n;
        s = s + i32(c) * src_stride(a);
        d = d + c * p.dst_strides[a / 4u][a % 4u];
    }
    dst[d] = src[u32(s)];
}

// The source half-word for destination element e, or 0x10000 when e is outside [lo, hi) on `axis`.
fn half_for(e: u32) -> u32 {
    var rem = e;
    var s = p.src_base;
    for (var k = p.rank; k > 0u; k = k - 1u) {
        let a = k - 1u;
        let n = p.dims[a / 4u][a % 4u];
        var c = rem % n;
        rem = rem / n;
        if (a == p.axis) {
            if ((c < p.lo) | (c >= p.hi)) { return 0x10000u; }
            c = c - p.lo;
        }
        s = s + i32(c) * src_stride(a);
    }
    let si = u32(s);
    return (src[si / 2u] >> (16u * (si % 2u))) & 0xffffu;
}

@compute @workgroup_size(WG)
fn copy_x16(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = linear_index(gid, nwg, WG);
    if (w >= p.n) { return; }
    let old = dst[w];
    var lo = half_for(2u * w);
    var hi = 0x10000u;
    if (2u * w + 1u < p.n_elems) {
        hi = half_for(2u * w + 1u);
    }
    if (lo == 0x10000u) { lo = old & 0xffffu; }
    if (hi == 0x10000u) { hi = old >> 16u; }
    dst[w] = lo | (hi << 16u);
}
