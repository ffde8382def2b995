// Pooling over NCHW planes: max_pool2d (with the argmax of each window),
// avg_pool2d, and their backward passes as gathers (each input pixel sums the
// windows that contain it, in a fixed order: deterministic, no atomics).
// 8 x 8 workgroups over (columns, rows), z over N * C planes.
//!include common

struct Params {
    h: u32,
    w: u32,
    h_out: u32,
    w_out: u32,
    kh: u32,
    kw: u32,
    stride_y: u32,
    stride_x: u32,
    pad_y: u32,
    pad_x: u32,
    dil_y: u32,
    dil_x: u32,
    count_include_pad: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

@group(0) @binding(1) var<storage, read> mp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mp_y: array<f32>;
@group(0) @binding(3) var<storage, read_write> mp_idx: array<u32>;

// The first maximum of each window in row-major order; NaN counts as the maximum.
@compute @workgroup_size(8, 8)
fn max_pool2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ox = wid.x * 8u + lid.x;
    let oy = wid.y * 8u + lid.y;
    if ((ox >= p.w_out) | (oy >= p.h_out)) { return; }
    let plane = wid.z;
    let base = plane * p.h * p.w;
    var best = bitcast<f32>(0xff800000u);
    var best_i = 0xffffffffu;
    for (var ky = 0u; ky < p.kh; ky = ky + 1u) {
        let iy = i32(oy * p.stride_y + ky * p.dil_y) - i32(p.pad_y);
        for (var kx = 0u; kx < p.kw; kx = kx + 1u) {
            let ix = i32(ox * p.stride_x + kx * p.dil_x) - i32(p.pad_x);
            let inside = (iy >= 0) & (iy < i32(p.h)) & (ix >= 0) & (ix < i32(p.w));
            let at = u32(clamp(iy, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix, 0, i32(p.w) - 1));
            let v = mp_x[base + at];
            let better = select(v > best, !is_nan(best), is_nan(v)) | (best_i == 0xffffffffu);
            let take = inside & better;
            best = select(best, v, take);
            best_i = select(best_i, at, take);
        }
    }
    let o = (plane * p.h_out + oy) * p.w_out + ox;
    mp_y[o] = best;
    mp_idx[o] = best_i;
}

@group(0) @binding(1) var<storage, read> ap_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> ap_y: array<f32>;

// The window's divisor: kh * kw with count_include_pad, else its in-bounds taps.
fn avg_divisor(oy: u32, ox: u32) -> f32 {
    if (p.count_include_pad == 1u) { return f32(p.kh * p.kw); }
    let y0 = i32(oy * p.stride_y) - i32(p.pad_y);
    let x0 = i32(ox * p.stride_x) - i32(p.pad_x);
    let y1 = min(y0 + i32(p.kh), i32(p.h));
    let x1 = min(x0 + i32(p.kw), i32(p.w));
    return f32((y1 - max(y0, 0)) * (x1 - max(x0, 0)));
}

@compute @workgroup_size(8, 8)
fn avg_pool2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ox = wid.x * 8u + lid.x;
    let oy = wid.y * 8u + lid.y;
    if ((ox >= p.w_out) | (oy >= p.h_out)) { return; }
    let plane = wid.z;
    let base = plane * p.h * p.w;
    var s = 0.0;
    for (var ky = 0u; ky < p.kh; ky = ky + 1u) {
        let iy = i32(oy * p.stride_y + ky) - i32(p.pad_y);
        for (var kx = 0u; kx < p.kw; kx = kx + 1u) {
            let ix = i32(ox * p.stride_x + kx) - i32(p.pad_x);
            let inside = (iy >= 0) & (iy < i32(p.h)) & (ix >= 0) & (ix < i32(p.w));
            let at = u32(clamp(iy, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix, 0, i32(p.w) - 1));
            s = s + select(0.0, ap_x[base + at], inside);
        }
    }
    ap_y[(plane * p.h_out + oy) * p.w_out + ox] = s / avg_divisor(oy, ox);
}

// ---- backward: each input pixel gathers from the windows containing it ----
@group(0) @binding(1) var<storage, read> mb_idx: array<u32>;
@group(0) @binding(2) var<storage, read> mb_dy: array<f32>;
@group(0) @binding(3) var<storage, read_write> mb_dx: array<f32>;
@group(0) @binding(1) var<storage, read> ab_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> ab_dx: array<f32>;

// The output index along one axis whose window tap k covers input i, or -1.
fn window_of(i: u32, k: u32, stride: u32, pad: u32, dil: u32, n_out: u32) -> i32 {
    let r = i32(i) + i32(pad) - i32(k * dil);
    let o = r / i32(stride);
    let ok = (r >= 0) & (r % i32(stride) == 0) & (o < i32(n_out));
    return select(-1, o, ok);
}

@compute @workgroup_size(8, 8)
fn max_pool2d_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ix = wid.x * 8u + lid.x;
    let iy = wid.y * 8u + lid.y;
    if ((ix >= p.w) | (iy >= p.h)) { return; }
    let plane = wid.z;
    let me = iy * p.w + ix;
    var s = 0.0;
    for (var ky = 0u; ky < p.kh; ky = ky + 1u) {
        let oy = window_of(iy, ky, p.stride_y, p.pad_y, p.dil_y, p.h_out);
        for (var kx = 0u; kx < p.kw; kx = kx + 1u) {
            let ox = window_of(ix, kx, p.stride_x, p.pad_x, p.dil_x, p.w_out);
            let o = (plane * p.h_out + u32(max(oy, 0))) * p.w_out + u32(max(ox, 0));
            let hit = (oy >= 0) & (ox >= 0) & (mb_idx[o] == me);
            s = s + select(0.0, mb_dy[o], hit);
        }
    }
    mb_dx[(plane * p.h + iy) * p.w + ix] = s;
}

@compute @workgroup_size(8, 8)
fn avg_pool2d_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ix = wid.x * 8u + lid.x;
    let iy = wid.y * 8u + lid.y;
    if ((ix >= p.w) | (iy >= p.h)) { return; }
    let plane = wid.z;
    var s = 0.0;
    for (var ky = 0u; ky < p.kh; ky = ky + 1u) {
        let oy = window_of(iy, ky, p.stride_y, p.pad_y, 1u, p.h_out);
        for (var kx = 0u; kx < p.kw; kx = kx + 1u) {
            let ox = window_of(ix, kx, p.stride_x, p.pad_x, 1u, p.w_out);
            let hit = (oy >= 0) & (ox >= 0);
            let uy = u32(max(oy, 0));
            let ux = u32(max(ox, 0));
            let o = (plane * p.h_out + uy) * p.w_out + ux;
            s = s + select(0.0, ab_dy[o] / avg_divisor(uy, ux), hit);
        }
    }
    ab_dx[(plane * p.h + iy) * p.w + ix] = s;
}
