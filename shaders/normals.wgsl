// Surface normals of depth maps (MV6D's point features, sec. 4.4.1): one
// invocation per pixel, the cross product of central differences of the
// unprojected neighbours (one-sided where a neighbour has no depth), facing
// the camera. See src/ops/normals.rs for the pinned cases.
//!include common

struct NormalParams {
    v: u32,
    h: u32,
    w: u32,
    one: f32,
}
@group(0) @binding(0) var<uniform> np: NormalParams;
@group(0) @binding(1) var<storage, read> dn_depth: array<f32>;
@group(0) @binding(2) var<storage, read> dn_k: array<f32>;
@group(0) @binding(3) var<storage, read_write> dn_out: array<f32>;

fn has_depth(z: f32) -> bool {
    return (z > 0.0) & (z < 3e38);
}

// The camera-frame point of pixel (x, y) of view k at depth z (as unproject_depth).
fn point_at(k: u32, x: u32, y: u32, z: f32) -> vec3<f32> {
    let kb = k * 9u;
    let yn = (f32(y) - dn_k[kb + 5u]) / dn_k[kb + 4u];
    let xn = (f32(x) - dn_k[kb + 2u] - (dn_k[kb + 1u] * yn) * np.one) / dn_k[kb];
    return vec3<f32>(xn * z, yn * z, z);
}

// The difference along one axis: (next - previous), or one-sided, and whether there is one.
fn difference(p: vec3<f32>, prev: vec3<f32>, prev_ok: bool, next: vec3<f32>, next_ok: bool) -> vec4<f32> {
    let both = select(next - p, next - prev, prev_ok);
    let d = select(select(vec3<f32>(0.0), p - prev, prev_ok), both, next_ok);
    return vec4<f32>(d, select(0.0, 1.0, prev_ok | next_ok));
}

@compute @workgroup_size(256)
fn depth_normals(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= np.v * np.h * np.w) { return; }
    let k = e / (np.h * np.w);
    let x = e % np.w;
    let y = (e / np.w) % np.h;
    let z = dn_depth[e];
    if (!has_depth(z)) {
        dn_out[e * 3u] = 0.0;
        dn_out[e * 3u + 1u] = 0.0;
        dn_out[e * 3u + 2u] = 0.0;
        return;
    }
    let p = point_at(k, x, y, z);
    // Neighbour depths (a missing neighbour reads as no depth).
    let zl = select(0.0, dn_depth[e - select(0u, 1u, x > 0u)], x > 0u);
    let zr = select(0.0, dn_depth[min(e + 1u, np.v * np.h * np.w - 1u)], x + 1u < np.w);
    let zu = select(0.0, dn_depth[e - select(0u, np.w, y > 0u)], y > 0u);
    let zd = select(0.0, dn_depth[min(e + np.w, np.v * np.h * np.w - 1u)], y + 1u < np.h);
    let du = difference(p, point_at(k, x - select(0u, 1u, x > 0u), y, zl), has_depth(zl), point_at(k, x + 1u, y, zr), has_depth(zr));
    let dv = difference(p, point_at(k, x, y - select(0u, 1u, y > 0u), zu), has_depth(zu), point_at(k, x, y + 1u, zd), has_depth(zd));
    let c = vec3<f32>(
        (du.y * dv.z) * np.one - (du.z * dv.y) * np.one,
        (du.z * dv.x) * np.one - (du.x * dv.z) * np.one,
        (du.x * dv.y) * np.one - (du.y * dv.x) * np.one);
    let l2 = ((c.x * c.x) * np.one + (c.y * c.y) * np.one) + (c.z * c.z) * np.one;
    let pl2 = ((p.x * p.x) * np.one + (p.y * p.y) * np.one) + (p.z * p.z) * np.one;
    let usable = (du.w > 0.0) & (dv.w > 0.0) & (l2 > 0.0) & (l2 < 3e38);
    // No usable neighbours: the normal faces the camera along the ray.
    var n = select(-p / sqrt(pl2), c / sqrt(l2), usable);
    let facing = ((n.x * p.x) * np.one + (n.y * p.y) * np.one) + (n.z * p.z) * np.one;
    n = select(n, -n, facing > 0.0);
    dn_out[e * 3u] = n.x;
    dn_out[e * 3u + 1u] = n.y;
    dn_out[e * 3u + 2u] = n.z;
}
