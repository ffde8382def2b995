// Per-view XYZ maps (SyMFM6D's multi-directional fusion, src/ops/xyz_maps.rs):
// xyz_resize, and the steps of pixel_knn around the spatial grid's kNN:
// the valid pixels of each scene (every coordinate finite) as a padded cloud
// with its count, the grid's cell size from the maps' pixel spacing, and the
// remap of the cloud's indices to global pixel indices. One element per lane
// but for pixel_spacing, whose lanes loop over pixels / 256 (the op checks
// that against the loop budget).
//!include common

struct Params {
    h: u32,
    w: u32,
    h_out: u32,
    w_out: u32,
    stride: u32,
    scenes: u32,  // B
    pixels: u32,  // pixels per scene: V h w
    slots: u32,   // remap: index slots per scene (N k)
    cell_scale: f32, // pixel_spacing: grid cell size / pixel spacing
    _p0: u32,
    _p1: u32,
    _p2: u32,
}
@group(0) @binding(0) var<uniform> p: Params;

// ---- xyz_resize: out[plane, i, j] = x[plane, i s, j s], copied as bits (NaN
// payloads and -0 as they are). 8 x 8 workgroups over (j, i), z over planes ----
@group(0) @binding(1) var<storage, read> xr_x: array<u32>;
@group(0) @binding(2) var<storage, read_write> xr_y: array<u32>;

@compute @workgroup_size(8, 8)
fn xyz_resize(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let j = wid.x * 8u + lid.x;
    let i = wid.y * 8u + lid.y;
    if ((j >= p.w_out) | (i >= p.h_out)) { return; }
    let plane = wid.z;
    xr_y[(plane * p.h_out + i) * p.w_out + j] = xr_x[(plane * p.h + i * p.stride) * p.w + j * p.stride];
}

// Pixel e of all B V h w (its global index) in maps [B V, 3, h, w].
@group(0) @binding(1) var<storage, read> maps: array<f32>;

fn pixel(e: u32) -> vec3<f32> {
    let hw = p.h * p.w;
    let at = (e / hw) * 3u * hw + e % hw;
    return vec3<f32>(maps[at], maps[at + hw], maps[at + 2u * hw]);
}

// ---- the sort key of every pixel: 2 b + 1 when a coordinate is not finite,
// so a stable sort puts each scene's valid pixels first, in index order ----
@group(0) @binding(2) var<storage, read_write> pk_keys: array<u32>;

@compute @workgroup_size(256)
fn pixel_keys(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.scenes * p.pixels) { return; }
    pk_keys[e] = 2u * (e / p.pixels) + select(1u, 0u, is_finite3(pixel(e)));
}

// ---- the cloud in sorted order: slot s of scene b holds pixel order[s]
// (its global index); count[b] = the scene's valid pixels, written by the
// one slot where they end (slot 0 of a scene with none) ----
@group(0) @binding(2) var<storage, read> pc_keys: array<u32>;
@group(0) @binding(3) var<storage, read> pc_order: array<u32>;
@group(0) @binding(4) var<storage, read_write> pc_cloud: array<f32>;
@group(0) @binding(5) var<storage, read_write> pc_count: array<u32>;

@compute @workgroup_size(256)
fn pixel_cloud(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_index(gid, nwg, 256u);
    let total = p.scenes * p.pixels;
    if (s >= total) { return; }
    let q = pixel(pc_order[s]);
    pc_cloud[s * 3u] = q.x;
    pc_cloud[s * 3u + 1u] = q.y;
    pc_cloud[s * 3u + 2u] = q.z;
    let i = s % p.pixels;
    let valid = (pc_keys[s] & 1u) == 0u;
    let last = i + 1u == p.pixels;
    let next_invalid = (pc_keys[min(s + 1u, total - 1u)] & 1u) == 1u;
    if (valid & (last | next_invalid)) {
        pc_count[s / p.pixels] = i + 1u;
    }
    if (!valid & (i == 0u)) {
        pc_count[s / p.pixels] = 0u;
    }
}

// ---- the kNN's cloud indices (slots of scene b) to global pixel indices;
// an empty scene's index 0 becomes its first pixel, as slot 0 holds it ----
@group(0) @binding(1) var<storage, read> pr_order: array<u32>;
@group(0) @binding(2) var<storage, read_write> pr_idx: array<u32>;

@compute @workgroup_size(256)
fn pixel_remap(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = linear_index(gid, nwg, 256u);
    if (e >= p.scenes * p.slots) { return; }
    pr_idx[e] = pr_order[(e / p.slots) * p.pixels + pr_idx[e]];
}

// ---- the grid cell size of each scene, written into word 4 of its grid
// words (neighbors::GridCells): cell_scale times the maps' pixel spacing,
// the geometric mean distance of horizontally adjacent valid pixels (the
// geometric mean shrugs off the few pairs across depth edges); 0 (the
// volume rule) without such pairs. The cell size changes the search's cost,
// never its result. One workgroup per scene; fixed-order sums ----
@group(0) @binding(2) var<storage, read_write> ps_grid: array<u32>;
var<workgroup> ps_sum: array<f32, 256>;
var<workgroup> ps_pairs: array<u32, 256>;

@compute @workgroup_size(256)
fn pixel_spacing(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let t = lid.x;
    let last = p.scenes * p.pixels - 1u;
    var sum = 0.0;
    var pairs = 0u;
    for (var i = t; i < p.pixels; i = i + 256u) {
        let e = b * p.pixels + i;
        let d = pixel(e) - pixel(min(e + 1u, last));
        let d2 = dot(d, d);
        // Non-finite pixels give a non-finite d2; identical neighbours have no spacing.
        let ok = (i % p.w + 1u < p.w) & is_finite(d2) & (d2 > 0.0);
        sum = sum + select(0.0, log2(select(1.0, d2, ok)), ok);
        pairs = pairs + select(0u, 1u, ok);
    }
    ps_sum[t] = sum;
    ps_pairs[t] = pairs;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (t < w) {
            ps_sum[t] = ps_sum[t] + ps_sum[t + w];
            ps_pairs[t] = ps_pairs[t] + ps_pairs[t + w];
        }
        workgroupBarrier();
    }
    if (t == 0u) {
        let n = ps_pairs[0];
        let h = exp2(0.5 * ps_sum[0] / f32(max(n, 1u))) * p.cell_scale;
        ps_grid[b * 8u + 4u] = bitcast<u32>(select(0.0, h, n > 0u));
    }
}
