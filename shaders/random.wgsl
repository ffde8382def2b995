// Random fills from Philox4x32-10 (see src/rng.rs for the stream layout):
// element i takes word i % 4 of block i / 4 of counter (i / 4, stream, offset).
// Each invocation computes one block and writes its four elements.
//!include common
//!include philox

struct Params {
    n: u32,
    stream: u32,
    seed_lo: u32,
    seed_hi: u32,
    offset_lo: u32,
    offset_hi: u32,
    a: f32,     // uniform: low; normal: mean
    b: f32,     // uniform: high - low; normal: std
    one: f32,
    has_offset_input: u32,
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(1) var<storage, read> offset_in: array<u32>;
@group(0) @binding(2) var<storage, read_write> out2: array<f32>;

const WG: u32 = 64u;
override NORMAL: bool = false;

fn block_values(b: u32, off: vec2<u32>) -> vec4<f32> {
    let w = philox4x32_10(vec4<u32>(b, p.stream, off.x, off.y), vec2<u32>(p.seed_lo, p.seed_hi));
    if (NORMAL) {
        let z01 = philox_box_muller(w.x, w.y, p.one);
        let z23 = philox_box_muller(w.z, w.w, p.one);
        return vec4<f32>(z01.x, z01.y, z23.x, z23.y);
    }
    return vec4<f32>(philox_uniform(w.x), philox_uniform(w.y), philox_uniform(w.z), philox_uniform(w.w));
}

fn scale(z: f32) -> f32 {
    return p.a + (p.b * z) * p.one;
}

// Counter offset from the attribute.
@compute @workgroup_size(WG)
fn random_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = linear_index(gid, nwg, WG);
    if (4u * b >= p.n) { return; }
    let v = block_values(b, vec2<u32>(p.offset_lo, p.offset_hi));
    for (var j = 0u; j < 4u; j = j + 1u) {
        if (4u * b + j < p.n) { out[4u * b + j] = scale(v[j]); }
    }
}

// Counter offset from a u32[2] input added to the attribute (advances per run).
@compute @workgroup_size(WG)
fn random_offset_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = linear_index(gid, nwg, WG);
    if (4u * b >= p.n) { return; }
    let lo = p.offset_lo + offset_in[0];
    let carry = select(0u, 1u, lo < p.offset_lo);
    let hi = p.offset_hi + offset_in[1] + carry;
    let v = block_values(b, vec2<u32>(lo, hi));
    for (var j = 0u; j < 4u; j = j + 1u) {
        if (4u * b + j < p.n) { out2[4u * b + j] = scale(v[j]); }
    }
}
