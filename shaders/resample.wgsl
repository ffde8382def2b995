// Upsampling of NCHW planes: nearest and bilinear (align_corners true or
// false), and their backward passes as gathers (each input pixel sums the
// outputs that read it, in a fixed order). 8 x 8 workgroups over (columns,
// rows), z over N * C planes.
//!include common

struct Params {
    h: u32,
    w: u32,
    h_out: u32,
    w_out: u32,
    align_corners: u32,
    _p0: u32,
    scale_y: f32,   // source rows per output row (see src/ops/resample.rs)
    scale_x: f32,
}
@group(0) @binding(0) var<uniform> p: Params;

@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

// Nearest: source = floor(dst * in / out), in integers (exact).
fn nearest(o: u32, n_in: u32, n_out: u32) -> u32 {
    return min(o * n_in / n_out, n_in - 1u);
}

@compute @workgroup_size(8, 8)
fn upsample_nearest(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ox = wid.x * 8u + lid.x;
    let oy = wid.y * 8u + lid.y;
    if ((ox >= p.w_out) | (oy >= p.h_out)) { return; }
    let plane = wid.z;
    dst[(plane * p.h_out + oy) * p.w_out + ox] = src[(plane * p.h + nearest(oy, p.h, p.h_out)) * p.w + nearest(ox, p.w, p.w_out)];
}

// Bilinear source coordinate of output o: (lower index, upper index, weight of the upper).
fn linear_src(o: u32, n_in: u32, scale: f32) -> vec3<f32> {
    var s = 0.0;
    if (p.align_corners == 1u) {
        s = f32(o) * scale;
    } else {
        s = max((f32(o) + 0.5) * scale - 0.5, 0.0);
    }
    let i0 = min(u32(s), n_in - 1u);
    let i1 = min(i0 + 1u, n_in - 1u);
    return vec3<f32>(f32(i0), f32(i1), s - f32(i0));
}

@compute @workgroup_size(8, 8)
fn upsample_bilinear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ox = wid.x * 8u + lid.x;
    let oy = wid.y * 8u + lid.y;
    if ((ox >= p.w_out) | (oy >= p.h_out)) { return; }
    let plane = wid.z * p.h * p.w;
    let ys = linear_src(oy, p.h, p.scale_y);
    let xs = linear_src(ox, p.w, p.scale_x);
    let y0 = u32(ys.x) * p.w;
    let y1 = u32(ys.y) * p.w;
    let x0 = u32(xs.x);
    let x1 = u32(xs.y);
    let top = (1.0 - xs.z) * src[plane + y0 + x0] + xs.z * src[plane + y0 + x1];
    let bottom = (1.0 - xs.z) * src[plane + y1 + x0] + xs.z * src[plane + y1 + x1];
    dst[(wid.z * p.h_out + oy) * p.w_out + ox] = (1.0 - ys.z) * top + ys.z * bottom;
}

// ---- backward ----
@group(0) @binding(1) var<storage, read> g_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> g_dx: array<f32>;

@compute @workgroup_size(8, 8)
fn upsample_nearest_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ix = wid.x * 8u + lid.x;
    let iy = wid.y * 8u + lid.y;
    if ((ix >= p.w) | (iy >= p.h)) { return; }
    let plane = wid.z;
    // Outputs o with floor(o in / out) == i: o in [ceil(i out / in), ceil((i + 1) out / in)).
    let y0 = (iy * p.h_out + p.h - 1u) / p.h;
    let y1 = select(((iy + 1u) * p.h_out + p.h - 1u) / p.h, p.h_out, iy + 1u == p.h);
    let x0 = (ix * p.w_out + p.w - 1u) / p.w;
    let x1 = select(((ix + 1u) * p.w_out + p.w - 1u) / p.w, p.w_out, ix + 1u == p.w);
    var s = 0.0;
    for (var oy = y0; oy < y1; oy = oy + 1u) {
        for (var ox = x0; ox < x1; ox = ox + 1u) {
            s = s + g_dy[(plane * p.h_out + oy) * p.w_out + ox];
        }
    }
    g_dx[(plane * p.h + iy) * p.w + ix] = s;
}

// The weight output o gives input i along one axis (0 when it does not read it).
fn axis_weight(i: u32, o: u32, n_in: u32, scale: f32) -> f32 {
    let s = linear_src(o, n_in, scale);
    return select(0.0, 1.0 - s.z, u32(s.x) == i) + select(0.0, s.z, u32(s.y) == i);
}

// First output index whose bilinear source can reach input i (conservative).
fn first_reader(i: u32, n_out: u32, scale: f32) -> u32 {
    if (i == 0u) { return 0u; }
    let lo = (f32(i) - 1.0) / max(scale, 1e-20);
    return u32(max(lo - 2.0, 0.0));
}

@compute @workgroup_size(8, 8)
fn upsample_bilinear_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ix = wid.x * 8u + lid.x;
    let iy = wid.y * 8u + lid.y;
    if ((ix >= p.w) | (iy >= p.h)) { return; }
    let plane = wid.z;
    var s = 0.0;
    // Only outputs whose source lies within one pixel of i read it.
    for (var oy = first_reader(iy, p.h_out, p.scale_y); oy < p.h_out; oy = oy + 1u) {
        let sy = linear_src(oy, p.h, p.scale_y);
        if (sy.x > f32(iy)) { break; }
        let wy = axis_weight(iy, oy, p.h, p.scale_y);
        if (wy == 0.0) { continue; }
        for (var ox = first_reader(ix, p.w_out, p.scale_x); ox < p.w_out; ox = ox + 1u) {
            let sx = linear_src(ox, p.w, p.scale_x);
            if (sx.x > f32(ix)) { break; }
            let wx = axis_weight(ix, ox, p.w, p.scale_x);
            s = s + wy * wx * g_dy[(plane * p.h_out + oy) * p.w_out + ox];
        }
    }
    g_dx[(plane * p.h + iy) * p.w + ix] = s;
}
