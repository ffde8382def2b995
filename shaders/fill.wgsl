// Tensors made from attributes alone: fill (a constant) and arange.
//!include common

struct Params {
    n_words: u32,   // 32-bit words to write
    n: u32,         // elements
    word: u32,      // fill: the bit pattern of one word (two halves for f16)
    start_bits: u32,// arange: start (bits of the output dtype; f32 for f16)
    step_bits: u32, // arange: step, likewise
}
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<u32>;

const WG: u32 = 256u;
// Output dtype: a DTypeCode (DTYPE_*, src/shader_codes.rs).
override DST: u32 = 0u;

@compute @workgroup_size(WG)
fn fill_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = linear_index(gid, nwg, WG);
    if (w >= p.n_words) { return; }
    out[w] = p.word;
}

fn arange_f32(i: u32) -> f32 {
    return bitcast<f32>(p.start_bits) + f32(i) * bitcast<f32>(p.step_bits);
}

@compute @workgroup_size(WG)
fn arange_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let w = linear_index(gid, nwg, WG);
    if (w >= p.n_words) { return; }
    switch DST {
        case DTYPE_F32: { out[w] = bitcast<u32>(arange_f32(w)); }
        case DTYPE_F16: {
            let lo = f32_to_f16_bits(arange_f32(2u * w));
            var hi = 0u;
            if (2u * w + 1u < p.n) { hi = f32_to_f16_bits(arange_f32(2u * w + 1u)); }
            out[w] = lo | (hi << 16u);
        }
        // Wrapping, the same bits for u32 and i32.
        case DTYPE_U32, DTYPE_I32, default: { out[w] = p.start_bits + w * p.step_bits; }
    }
}
