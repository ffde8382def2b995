// ---- transposed convolution as a convolution ----------------------------
// conv_transpose2d(x, W) = conv2d(zero-inserted x, flipped transposed W): the
// input gets stride - 1 zeros between pixels and d (k - 1) - p zeros around
// (a negative amount crops), the weight [Cin, Cout/g, kh, kw] becomes
// [Cout, Cin/g, kh, kw] flipped in space.
struct DilateParams {
    h: u32,
    w: u32,
    h_z: u32,
    w_z: u32,
    bias_y: u32,        // stride B - offset: yo + bias_y is never negative
    bias_x: u32,
    base_y: u32,        // B: (yo + bias_y) / stride - B is the input row
    base_x: u32,
}
@group(0) @binding(0) var<uniform> zp: DilateParams;
@group(0) @binding(1) var<storage, read> zi: array<f32>;
@group(0) @binding(2) var<storage, read_write> zo: array<f32>;
// The strides as pipeline constants, in unsigned arithmetic: llvmpipe turns
// a division by a known constant into a multiply, where a signed division
// by a uniform ran lane by lane (7.0 ms for a 48 x 16 x 35 x 35 image, at
// a tenth of the copy bandwidth).
override ZSY: u32 = 1u;
override ZSX: u32 = 1u;

// 8 x 8 workgroups over (columns, rows) of the zero-inserted image, z over planes.
@compute @workgroup_size(8, 8)
fn zero_insert(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let xo = wid.x * 8u + lid.x;
    let yo = wid.y * 8u + lid.y;
    if ((xo >= zp.w_z) | (yo >= zp.h_z)) { return; }
    let plane = wid.z;
    let ty = yo + zp.bias_y;
    let tx = xo + zp.bias_x;
    let qy = ty / ZSY;
    let qx = tx / ZSX;
    let on_grid = (ty == qy * ZSY) & (tx == qx * ZSX) & (qy >= zp.base_y) & (qx >= zp.base_x) & (qy - zp.base_y < zp.h) & (qx - zp.base_x < zp.w);
    let iy = min(qy - min(qy, zp.base_y), zp.h - 1u);
    let ix = min(qx - min(qx, zp.base_x), zp.w - 1u);
    zo[(plane * zp.h_z + yo) * zp.w_z + xo] = select(0.0, zi[(plane * zp.h + iy) * zp.w + ix], on_grid);
}

struct FlipParams {
    c_in: u32,          // the transposed convolution's input channels
    cout_per_group: u32,
    cin_per_group: u32,
    taps: u32,          // kh * kw
    n: u32,             // elements of the weight
    _p0: u32,
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> fp: FlipParams;
@group(0) @binding(1) var<storage, read> fw_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> fw_out: array<f32>;

// fw_out[co, ci_local, t] = fw_in[g * cin_per_group + ci_local, co_local, taps - 1 - t], g = co / cout_per_group.
@compute @workgroup_size(256)
fn flip_weights(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= fp.n) { return; }
    let t = i % fp.taps;
    let ci_local = (i / fp.taps) % fp.cin_per_group;
    let co = i / (fp.taps * fp.cin_per_group);
    let g = co / fp.cout_per_group;
    let co_local = co % fp.cout_per_group;
    let ci = g * fp.cin_per_group + ci_local;
    fw_out[i] = fw_in[(ci * fp.cout_per_group + co_local) * fp.taps + (fp.taps - 1u - t)];
}

// ---- the shifted copies of the vec4 kernels ----
// xs[((kx * planes + plane) * h_p + yo) * pitch + xo] = x[plane, yo - pad_y, xo * stride_x + kx * dil_x - pad_x] or 0.
struct ShiftParams {
    h: u32,
    w: u32,
    h_p: u32,
    pitch: u32,
    pad_y: u32,
    pad_x: u32,
    stride_x: u32,
    dil_x: u32,
    planes: u32,
    total: u32,         // elements of all copies
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> sp: ShiftParams;
@group(0) @binding(1) var<storage, read> shift_in: array<f32>;

// Each invocation writes one aligned vec4 of a copy row (4 columns). 8 x 8
// workgroups: x over vec4 columns, y over rows (narrow rows waste few lanes),
// z over kx * planes + plane. No division per element (a linear-index version
// spent 37 ms of a 113 ms 3x3 convolution here).
@group(0) @binding(2) var<storage, read_write> shift_out4: array<vec4<f32>>;

fn shift_at(plane: u32, yi: i32, xi: i32) -> f32 {
    let inside = (xi >= 0) & (xi < i32(sp.w)) & (yi >= 0) & (yi < i32(sp.h));
    let src = plane * sp.h * sp.w + u32(clamp(yi, 0, i32(sp.h) - 1)) * sp.w + u32(clamp(xi, 0, i32(sp.w) - 1));
    return select(0.0, shift_in[src], inside);
}

@compute @workgroup_size(8, 8)
fn shift_copy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let x4 = wid.x * 8u + lid.x;
    let yo = wid.y * 8u + lid.y;
    if ((x4 * 4u >= sp.pitch) | (yo >= sp.h_p)) { return; }
    let kx = wid.z / sp.planes;
    let plane = wid.z % sp.planes;
    let yi = i32(yo) - i32(sp.pad_y);
    let step = i32(sp.stride_x);
    let xi0 = i32(x4 * 4u * sp.stride_x + kx * sp.dil_x) - i32(sp.pad_x);
    let v = vec4<f32>(shift_at(plane, yi, xi0), shift_at(plane, yi, xi0 + step), shift_at(plane, yi, xi0 + 2 * step), shift_at(plane, yi, xi0 + 3 * step));
    shift_out4[(wid.z * sp.h_p + yo) * (sp.pitch / 4u) + x4] = v;
}

// ---- zero padding into scratch (scalar kernels): xp[plane, y, x] = x[plane, y - pad_y, x - pad_x] or 0 ----
struct PadParams {
    h: u32,
    w: u32,
    h_p: u32,
    w_p: u32,
    pad_y: u32,
    pad_x: u32,
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> pp: PadParams;
@group(0) @binding(1) var<storage, read> pad_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> pad_out: array<f32>;

// 8 x 8 workgroups over (columns, rows), z over planes: no division per element.
@compute @workgroup_size(8, 8)
fn pad2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let xo = wid.x * 8u + lid.x;
    let yo = wid.y * 8u + lid.y;
    if ((xo >= pp.w_p) | (yo >= pp.h_p)) { return; }
    let plane = wid.z;
    let xi = i32(xo) - i32(pp.pad_x);
    let yi = i32(yo) - i32(pp.pad_y);
    let inside = (xi >= 0) & (xi < i32(pp.w)) & (yi >= 0) & (yi < i32(pp.h));
    let src = plane * pp.h * pp.w + u32(clamp(yi, 0, i32(pp.h) - 1)) * pp.w + u32(clamp(xi, 0, i32(pp.w) - 1));
    pad_out[(plane * pp.h_p + yo) * pp.w_p + xo] = select(0.0, pad_in[src], inside);
}

// ---- the pixel shuffle of kernel == stride transposed convolutions ----
// out[n, co, i kh + ry, j kw + rx] = ysrc[n, (co kh + ry) kw + rx, i w + j] + bias[co]
struct ShuffleParams {
    h: u32,
    w: u32,
    kh: u32,
    kw: u32,
    c_out: u32,
    has_bias: u32,
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> shp: ShuffleParams;
@group(0) @binding(1) var<storage, read> sh_src: array<f32>;
@group(0) @binding(2) var<storage, read> sh_bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> sh_out: array<f32>;

// 8 x 8 workgroups over output (columns, rows); z over n * c_out (uniform channel, so the bias load is scalar).
@compute @workgroup_size(8, 8)
fn pixel_shuffle(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let x = wid.x * 8u + lid.x;
    let y = wid.y * 8u + lid.y;
    let wo = shp.w * shp.kw;
    let ho = shp.h * shp.kh;
    if ((x >= wo) | (y >= ho)) { return; }
    let nc = wid.z;
    let co = nc % shp.c_out;
    let n = nc / shp.c_out;
    let ch = (co * shp.kh + y % shp.kh) * shp.kw + x % shp.kw;
    let src = (n * shp.c_out * shp.kh * shp.kw + ch) * shp.h * shp.w + (y / shp.kh) * shp.w + x / shp.kw;
    let b = select(0.0, sh_bias[co], shp.has_bias == 1u);
    sh_out[(nc * ho + y) * wo + x] = sh_src[src] + b;
}

// ---- bias of the matmul route (1x1 convolutions): y[(n, o, p)] += bias[o] ----
struct BiasParams {
    n: u32,
    pixels: u32,
    c_out: u32,
    _p: u32,
}
@group(0) @binding(0) var<uniform> bp: BiasParams;
@group(0) @binding(1) var<storage, read> ba_bias: array<f32>;
@group(0) @binding(2) var<storage, read_write> ba_y: array<f32>;

// x over pixels (256-lane chunks), y and z over the N * O rows: the bias index is uniform per workgroup.
@compute @workgroup_size(256)
fn bias_add_inplace(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let px = wid.x * 256u + lid.x;
    let row = wid.y + wid.z * nwg.y;
    if ((px >= bp.pixels) | (row * bp.pixels >= bp.n)) { return; }
    let i = row * bp.pixels + px;
    ba_y[i] = ba_y[i] + ba_bias[row % bp.c_out];
}

// ---- zero bias for convolutions without one ----
@group(0) @binding(1) var<storage, read_write> zero_out: array<f32>;

@compute @workgroup_size(64)
fn zero_fill(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x < arrayLength(&zero_out)) { zero_out[gid.x] = 0.0; }
}
