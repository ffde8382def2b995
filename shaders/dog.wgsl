// dog_extrema: SIFT's keypoint test on a DoG octave [B, S, H, W] (see
// src/ops/dog.rs for the pinned rules). One invocation per output element,
// 8 x 8 workgroups over (x, y), z over the B * S planes. Straight-line code:
// no loop, so llvmpipe's loop limiter cannot cut anything short, and no
// `||` / `&&` (branches). NaN is tested on the bit pattern (common.wgsl) so
// that a compiler assuming no NaNs cannot turn a NaN cube into a keypoint.
// Products are multiplied by a runtime 1.0 (`one`) so that no FMA
// contraction makes the Hessian test differ from the CPU reference.
//!include common

struct DogParams {
    s: u32,
    h: u32,
    w: u32,
    planes: u32,
    contrast: f32,
    edge: f32,
    edge_limit: f32,
    one: f32,
}
@group(0) @binding(0) var<uniform> p: DogParams;
@group(0) @binding(1) var<storage, read> dog_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> dog_out: array<u32>;

// The running test over neighbours: x = still a strict maximum, y = still a
// strict minimum, z = no NaN seen so far.
fn visit(c: f32, n: f32, acc: vec3<bool>) -> vec3<bool> {
    return vec3<bool>(acc.x & (c > n), acc.y & (c < n), acc.z & !is_nan(n));
}

// The three neighbours of row i - 1, i, i + 1 (one row of a cube).
fn visit_row(c: f32, i: u32, acc: vec3<bool>) -> vec3<bool> {
    let a = visit(c, dog_x[i - 1u], acc);
    let b = visit(c, dog_x[i], a);
    return visit(c, dog_x[i + 1u], b);
}

@compute @workgroup_size(8, 8)
fn dog_extrema(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let x = wid.x * 8u + lid.x;
    let y = wid.y * 8u + lid.y;
    if ((x >= p.w) | (y >= p.h)) { return; }
    let plane = wid.z;
    let s = plane % p.s;
    let i = (plane * p.h + y) * p.w + x;
    let interior = (s >= 1u) & (s + 1u < p.s) & (y >= 1u) & (y + 1u < p.h) & (x >= 1u) & (x + 1u < p.w);
    if (!interior) {
        dog_out[i] = 0u;
        return;
    }
    let c = dog_x[i];
    if (!(abs(c) > p.contrast) | is_nan(c)) {
        dog_out[i] = 0u;
        return;
    }
    let ps = p.h * p.w;
    let w = p.w;
    var acc = vec3<bool>(true, true, true);
    // The scales below and above: all nine each.
    acc = visit_row(c, i - ps - w, acc);
    acc = visit_row(c, i - ps, acc);
    acc = visit_row(c, i - ps + w, acc);
    acc = visit_row(c, i + ps - w, acc);
    acc = visit_row(c, i + ps, acc);
    acc = visit_row(c, i + ps + w, acc);
    // The own scale: the rows above and below, and the two sides.
    acc = visit_row(c, i - w, acc);
    acc = visit_row(c, i + w, acc);
    let l = dog_x[i - 1u];
    let r = dog_x[i + 1u];
    acc = visit(c, l, acc);
    acc = visit(c, r, acc);
    let u = dog_x[i - w];
    let d = dog_x[i + w];
    let dxx = (r + l) - (c + c);
    let dyy = (d + u) - (c + c);
    let dxy = ((dog_x[i + w + 1u] - dog_x[i + w - 1u]) - (dog_x[i - w + 1u] - dog_x[i - w - 1u])) * 0.25;
    let tr = dxx + dyy;
    let det = (dxx * dyy) * p.one - (dxy * dxy) * p.one;
    // Infinite neighbours can make the Hessian NaN (inf - inf); the comparisons must then fail, as on the CPU.
    let defined = !is_nan(det) & !is_nan(tr);
    let flat_enough = defined & (det > 0.0) & ((tr * tr) * p.edge < p.edge_limit * det);
    let keep = (acc.x | acc.y) & acc.z & flat_enough;
    dog_out[i] = select(0u, 1u, keep);
}
