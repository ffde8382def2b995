// adaptive_avg_pool2d and its backward over NCHW planes: PyTorch's adaptive
// windows, rows floor(o h / h_out) .. ceil((o + 1) h / h_out). The backward
// gathers: each input pixel sums dy / size over the windows holding it, in
// ascending order (deterministic, no atomics). 8 x 8 workgroups over
// (columns, rows), z over N * C planes. Sizes are checked against the loop
// budget on the Rust side (src/ops/adaptive_pool.rs).

struct Params {
    h: u32,
    w: u32,
    h_out: u32,
    w_out: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

fn win_start(o: u32, n: u32, n_out: u32) -> u32 {
    return (o * n) / n_out;
}

fn win_end(o: u32, n: u32, n_out: u32) -> u32 {
    return ((o + 1u) * n + n_out - 1u) / n_out;
}

@group(0) @binding(1) var<storage, read> aap_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> aap_y: array<f32>;

@compute @workgroup_size(8, 8)
fn adaptive_avg_pool2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ox = wid.x * 8u + lid.x;
    let oy = wid.y * 8u + lid.y;
    if ((ox >= p.w_out) | (oy >= p.h_out)) { return; }
    let plane = wid.z;
    let base = plane * p.h * p.w;
    let y0 = win_start(oy, p.h, p.h_out);
    let y1 = win_end(oy, p.h, p.h_out);
    let x0 = win_start(ox, p.w, p.w_out);
    let x1 = win_end(ox, p.w, p.w_out);
    var s = 0.0;
    for (var iy = y0; iy < y1; iy = iy + 1u) {
        for (var ix = x0; ix < x1; ix = ix + 1u) {
            s = s + aap_x[base + iy * p.w + ix];
        }
    }
    aap_y[(plane * p.h_out + oy) * p.w_out + ox] = s / f32((y1 - y0) * (x1 - x0));
}

@group(0) @binding(1) var<storage, read> aab_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> aab_dx: array<f32>;

@compute @workgroup_size(8, 8)
fn adaptive_avg_pool2d_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let ix = wid.x * 8u + lid.x;
    let iy = wid.y * 8u + lid.y;
    if ((ix >= p.w) | (iy >= p.h)) { return; }
    let plane = wid.z;
    var s = 0.0;
    // Windows holding row iy: from the first that can start at or before it to the last that does.
    for (var oy = (iy * p.h_out) / p.h; oy < p.h_out; oy = oy + 1u) {
        let y0 = win_start(oy, p.h, p.h_out);
        if (y0 > iy) { break; }
        let y1 = win_end(oy, p.h, p.h_out);
        if (iy >= y1) { continue; }
        for (var ox = (ix * p.w_out) / p.w; ox < p.w_out; ox = ox + 1u) {
            let x0 = win_start(ox, p.w, p.w_out);
            if (x0 > ix) { break; }
            let x1 = win_end(ox, p.w, p.w_out);
            if (ix < x1) {
                s = s + aab_dy[(plane * p.h_out + oy) * p.w_out + ox] / f32((y1 - y0) * (x1 - x0));
            }
        }
    }
    aab_dx[(plane * p.h + iy) * p.w + ix] = s;
}
