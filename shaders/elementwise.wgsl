// Elementwise ops: unary maps, binary maps with NumPy broadcasting, casts.
// The op is a pipeline constant (OP), so each op compiles to its own
// branch-free pipeline. The codes are named constants (UNARY_*, BINARY_*,
// DTYPE_*) that shaders::source prepends from UnaryCode, BinaryOp and
// DTypeCode (src/shader_codes.rs).
//!include common
//!include elementwise_math

struct Params {
    n: u32,        // output elements
    rank: u32,     // dims after coalescing (binary)
    alpha: f32,    // pow: the exponent
    _pad1: u32,
    out_shape: array<vec4<u32>, 2>,
    a_strides: array<vec4<u32>, 2>,
    b_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;

@group(0) @binding(1) var<storage, read> xf: array<f32>;
@group(0) @binding(2) var<storage, read_write> yf: array<f32>;
@group(0) @binding(1) var<storage, read> xi: array<i32>;
@group(0) @binding(2) var<storage, read_write> yi: array<i32>;

@group(0) @binding(1) var<storage, read> af: array<f32>;
@group(0) @binding(2) var<storage, read> bf: array<f32>;
@group(0) @binding(3) var<storage, read_write> outf: array<f32>;
@group(0) @binding(1) var<storage, read> ai: array<i32>;
@group(0) @binding(2) var<storage, read> bi: array<i32>;
@group(0) @binding(3) var<storage, read_write> oi: array<i32>;
@group(0) @binding(1) var<storage, read> au: array<u32>;
@group(0) @binding(2) var<storage, read> bu: array<u32>;
@group(0) @binding(3) var<storage, read_write> ou: array<u32>;

struct CastParams {
    n_words: u32,  // output 32-bit words
    n_elems: u32,  // output elements
}
@group(0) @binding(0) var<uniform> pc: CastParams;
@group(0) @binding(1) var<storage, read> cast_in: array<u32>;
@group(0) @binding(2) var<storage, read_write> cast_out: array<u32>;

override OP: u32 = 0u;
const WG: u32 = 256u;

// ---- unary -------------------------------------------------------------

fn unary_f32(x: f32) -> f32 {
    switch OP {
        case UNARY_NEG: { return ew_neg(x); }
        case UNARY_EXP: { return ew_exp(x); }
        case UNARY_LOG: { return ew_log(x); }
        case UNARY_SQRT: { return ew_sqrt(x); }
        case UNARY_ABS: { return ew_abs(x); }
        case UNARY_RELU: { return ew_relu(x); }
        case UNARY_SIGMOID: { return sigmoid(x); }
        case UNARY_TANH: { return tanh_stable(x); }
        case UNARY_SILU: { return ew_silu(x); }
        case UNARY_SOFTPLUS: { return ew_softplus(x); }
        case UNARY_POW: { return pow_signed(x, p.alpha); }
        default: { return x; }
    }
}

@compute @workgroup_size(WG)
fn unary_f32_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    yf[i] = unary_f32(xf[i]);
}

@compute @workgroup_size(WG)
fn unary_i32_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let x = xi[i];
    switch OP {
        case UNARY_NEG: { yi[i] = -x; }
        case UNARY_ABS: { yi[i] = select(x, -x, x < 0); }
        case UNARY_RELU: { yi[i] = select(x, 0, x < 0); }
        default: { yi[i] = x; }
    }
}

// ---- f16 storage ---------------------------------------------------------
// f16 tensors are packed two per word; these kernels compute in f32 and write
// one whole output word per invocation (two elements), so halves never race.
@group(0) @binding(1) var<storage, read> hx: array<u32>;
@group(0) @binding(2) var<storage, read_write> hy: array<u32>;
@group(0) @binding(1) var<storage, read> ha: array<u32>;
@group(0) @binding(2) var<storage, read> hb: array<u32>;
@group(0) @binding(3) var<storage, read_write> hout: array<u32>;

fn half_at(buf_word: u32, e: u32) -> f32 {
    return f16_bits_to_f32((buf_word >> (16u * (e % 2u))) & 0xffffu);
}

@compute @workgroup_size(WG)
fn unary_f16_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = linear_index(gid, nwg, WG);
    if (2u * w >= p.n) { return; }
    let word = hx[w];
    let lo = f32_to_f16_bits(unary_f32(half_at(word, 0u)));
    var hi = 0u;
    if (2u * w + 1u < p.n) { hi = f32_to_f16_bits(unary_f32(half_at(word, 1u))); }
    hy[w] = lo | (hi << 16u);
}

fn binary_f16_elem(e: u32) -> u32 {
    let o = broadcast_offsets(e);
    return f32_to_f16_bits(binary_f32(half_at(ha[o.x / 2u], o.x), half_at(hb[o.y / 2u], o.y)));
}

@compute @workgroup_size(WG)
fn binary_f16_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = linear_index(gid, nwg, WG);
    if (2u * w >= p.n) { return; }
    let lo = binary_f16_elem(2u * w);
    var hi = 0u;
    if (2u * w + 1u < p.n) { hi = binary_f16_elem(2u * w + 1u); }
    hout[w] = lo | (hi << 16u);
}

// ---- unary backward ------------------------------------------------------
// dx from x, y = f(x) and the output gradient g (codes as in unary_f32).
@group(0) @binding(1) var<storage, read> ub_x: array<f32>;
@group(0) @binding(2) var<storage, read> ub_y: array<f32>;
@group(0) @binding(3) var<storage, read> ub_g: array<f32>;
@group(0) @binding(4) var<storage, read_write> ub_dx: array<f32>;

fn unary_grad(x: f32, y: f32, g: f32) -> f32 {
    switch OP {
        case UNARY_NEG: { return ew_grad_neg(x, y, g); }
        case UNARY_EXP: { return ew_grad_exp(x, y, g); }
        case UNARY_LOG: { return ew_grad_log(x, y, g); }
        case UNARY_SQRT: { return ew_grad_sqrt(x, y, g); }
        case UNARY_ABS: { return ew_grad_abs(x, y, g); }
        case UNARY_RELU: { return ew_grad_relu(x, y, g); }
        case UNARY_SIGMOID: { return ew_grad_sigmoid(x, y, g); }
        case UNARY_TANH: { return ew_grad_tanh(x, y, g); }
        case UNARY_SILU: { return ew_grad_silu(x, y, g); }
        case UNARY_SOFTPLUS: { return ew_grad_softplus(x, y, g); }
        case UNARY_POW: { return ew_grad_pow(x, y, g, p.alpha); }
        default: { return g; }
    }
}

@compute @workgroup_size(WG)
fn unary_backward_f32(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    ub_dx[i] = unary_grad(ub_x[i], ub_y[i], ub_g[i]);
}

// ---- binary ------------------------------------------------------------
// Three kernels: `_flat` (both inputs have the output's shape), `_grid` (up to
// three dims after coalescing: the dims map onto the dispatch grid, so no
// index arithmetic at all) and `_main` (any rank: a linear index decomposed
// per element). On llvmpipe any loop or uniform branch before the loads made
// a kernel 2-5x slower, which is why `_grid` exists.

struct GridParams {
    d2: u32,       // innermost dim (x, in WG chunks)
    d1: u32,       // middle dim (y)
    d0: u32,       // outer dim (z)
    _pad: u32,
    a_strides: vec4<u32>, // strides of a along (d2, d1, d0)
    b_strides: vec4<u32>,
}
@group(0) @binding(0) var<uniform> g: GridParams;

fn grid_offsets(wid: vec3<u32>, lid: vec3<u32>) -> vec4<u32> {
    let c = wid.x * WG + lid.x;
    let o = (wid.z * g.d1 + wid.y) * g.d2 + c;
    let oa = c * g.a_strides.x + wid.y * g.a_strides.y + wid.z * g.a_strides.z;
    let ob = c * g.b_strides.x + wid.y * g.b_strides.y + wid.z * g.b_strides.z;
    return vec4<u32>(o, oa, ob, c);
}

// Offsets into a and b of output element i under broadcasting.
fn broadcast_offsets(i: u32) -> vec2<u32> {
    var rem = i;
    var oa = 0u;
    var ob = 0u;
    for (var d = p.rank; d > 0u; d = d - 1u) {
        let k = d - 1u;
        let s = p.out_shape[k / 4u][k % 4u];
        let c = rem % s;
        rem = rem / s;
        oa = oa + c * p.a_strides[k / 4u][k % 4u];
        ob = ob + c * p.b_strides[k / 4u][k % 4u];
    }
    return vec2<u32>(oa, ob);
}

fn binary_f32(a: f32, b: f32) -> f32 {
    switch OP {
        case BINARY_ADD: { return ew_add(a, b); }
        case BINARY_SUB: { return ew_sub(a, b); }
        case BINARY_MUL: { return ew_mul(a, b); }
        case BINARY_DIV: { return ew_div(a, b); }
        case BINARY_MAX: { return ew_max(a, b); }
        case BINARY_MIN: { return ew_min(a, b); }
        default: { return a; }
    }
}

// WGSL integer semantics: wrapping +, -, *; x / 0 = x and MIN / -1 = MIN.
fn binary_i32(a: i32, b: i32) -> i32 {
    switch OP {
        case BINARY_ADD: { return a + b; }
        case BINARY_SUB: { return a - b; }
        case BINARY_MUL: { return a * b; }
        case BINARY_DIV: {
            if ((b == 0) | ((a == i32(-2147483648)) & (b == -1))) { return a; }
            return a / b;
        }
        case BINARY_MAX: { return select(a, b, b > a); }
        case BINARY_MIN: { return select(a, b, b < a); }
        default: { return a; }
    }
}

fn binary_u32(a: u32, b: u32) -> u32 {
    switch OP {
        case BINARY_ADD: { return a + b; }
        case BINARY_SUB: { return a - b; }
        case BINARY_MUL: { return a * b; }
        case BINARY_DIV: {
            if (b == 0u) { return a; }
            return a / b;
        }
        case BINARY_MAX: { return select(a, b, b > a); }
        case BINARY_MIN: { return select(a, b, b < a); }
        default: { return a; }
    }
}

@compute @workgroup_size(WG)
fn binary_f32_grid(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = grid_offsets(wid, lid);
    if (q.w >= g.d2) { return; }
    outf[q.x] = binary_f32(af[q.y], bf[q.z]);
}

@compute @workgroup_size(WG)
fn binary_f32_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let o = broadcast_offsets(i);
    outf[i] = binary_f32(af[o.x], bf[o.y]);
}

// Both inputs have the output's shape: no index arithmetic.
@compute @workgroup_size(WG)
fn binary_f32_flat(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    outf[i] = binary_f32(af[i], bf[i]);
}

@compute @workgroup_size(WG)
fn binary_i32_grid(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = grid_offsets(wid, lid);
    if (q.w >= g.d2) { return; }
    oi[q.x] = binary_i32(ai[q.y], bi[q.z]);
}

@compute @workgroup_size(WG)
fn binary_i32_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let o = broadcast_offsets(i);
    oi[i] = binary_i32(ai[o.x], bi[o.y]);
}

@compute @workgroup_size(WG)
fn binary_u32_grid(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = grid_offsets(wid, lid);
    if (q.w >= g.d2) { return; }
    ou[q.x] = binary_u32(au[q.y], bu[q.z]);
}

@compute @workgroup_size(WG)
fn binary_u32_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let o = broadcast_offsets(i);
    ou[i] = binary_u32(au[o.x], bu[o.y]);
}

// ---- max/min backward --------------------------------------------------
// The output gradient goes to the operand the forward picked (a on ties and
// NaN, b when strictly better), in the output's shape; the host sums it back
// to each operand's shape.
@group(0) @binding(1) var<storage, read> mb_a: array<f32>;
@group(0) @binding(2) var<storage, read> mb_b: array<f32>;
@group(0) @binding(3) var<storage, read> mb_g: array<f32>;
@group(0) @binding(4) var<storage, read_write> mb_da: array<f32>;
@group(0) @binding(5) var<storage, read_write> mb_db: array<f32>;

@compute @workgroup_size(WG)
fn maxmin_backward_f32(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let o = broadcast_offsets(i);
    let a = mb_a[o.x];
    let b = mb_b[o.y];
    // OP is BINARY_MAX or BINARY_MIN.
    var pick_b = select((b < a), (b > a), OP == BINARY_MAX);
    pick_b = pick_b & !(is_nan(a) | is_nan(b));
    let g = mb_g[i];
    mb_da[i] = select(g, 0.0, pick_b);
    mb_db[i] = select(0.0, g, pick_b);
}

// ---- cast --------------------------------------------------------------
// SRC, DST: DTYPE_* codes (DTypeCode). Every element goes through
// f32 or stays integral; float -> int truncates toward zero and saturates,
// NaN -> 0 (Rust's `as`); i32 <-> u32 keeps the bits.
override SRC: u32 = 0u;
override DST: u32 = 0u;

fn load_src(j: u32) -> u32 {
    if (SRC == DTYPE_F16) {
        return (cast_in[j / 2u] >> (16u * (j % 2u))) & 0xffffu;
    }
    return cast_in[j];
}

fn to_f32(bits: u32) -> f32 {
    switch SRC {
        case DTYPE_F32: { return bitcast<f32>(bits); }
        case DTYPE_F16: { return f16_bits_to_f32(bits); }
        case DTYPE_U32: { return f32(bits); }
        case DTYPE_I32, default: { return f32(bitcast<i32>(bits)); }
    }
}

fn f32_to_i32_sat(x: f32) -> i32 {
    if (is_nan(x)) { return 0; }
    if (x >= 2147483648.0) { return i32(2147483647); }
    if (x <= -2147483648.0) { return i32(-2147483648); }
    return i32(x);
}

fn f32_to_u32_sat(x: f32) -> u32 {
    if (is_nan(x) | (x <= 0.0)) { return 0u; }
    if (x >= 4294967296.0) { return 4294967295u; }
    return u32(x);
}

// One source element converted to the 32-bit destination dtype.
fn convert32(bits: u32) -> u32 {
    let int_src = (SRC == DTYPE_U32) | (SRC == DTYPE_I32);
    if (DST == DTYPE_F32) { return bitcast<u32>(to_f32(bits)); }
    if (int_src) {
        return bits; // i32 <-> u32 (and identity): two's complement bits
    }
    if (DST == DTYPE_U32) { return f32_to_u32_sat(to_f32(bits)); }
    return bitcast<u32>(f32_to_i32_sat(to_f32(bits)));
}

fn convert16(bits: u32) -> u32 {
    if (SRC == DTYPE_F16) { return bits; }
    return f32_to_f16_bits(to_f32(bits));
}

// Each invocation writes one output word: one element, or two f16 elements.
@compute @workgroup_size(WG)
fn cast_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = linear_index(gid, nwg, WG);
    if (w >= pc.n_words) { return; }
    if (DST == DTYPE_F16) {
        let lo = convert16(load_src(2u * w));
        var hi = 0u;
        if (2u * w + 1u < pc.n_elems) {
            hi = convert16(load_src(2u * w + 1u));
        }
        cast_out[w] = lo | (hi << 16u);
    } else {
        cast_out[w] = convert32(load_src(w));
    }
}
