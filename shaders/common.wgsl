// Helpers shared by several shader families; pulled in with `//!include common`.
//
// House rules for kernels, measured on llvmpipe:
// - No `||` / `&&`: they compile to branches, and a branch inside a loop made
//   a softmax over [8, 10] take 4.7 ms instead of 25 us. Use `|` / `&` on bools.
// - No loops or uniform branches before the main loads of an elementwise
//   kernel where the grid can do the indexing (see elementwise.wgsl).

// Uniform dims arrays are `array<vec4<u32>, 2>` (up to 8 dims); kernels index
// them in place as `p.dims[k / 4u][k % 4u]`: passing the array to a helper
// function copies it to private memory per lane, which llvmpipe turned into a
// 13x slowdown of broadcasting adds.

// The linear invocation index of a 1-D kernel whose grid may be folded into y
// (see EncodeCtx::grid on the host).
fn linear_index(gid: vec3<u32>, nwg: vec3<u32>, wg: u32) -> u32 {
    return gid.x + gid.y * nwg.x * wg;
}

// NaN test on the bit pattern: immune to compilers that assume no NaNs.
fn is_nan(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u;
}

// Neither NaN nor infinite, on the bit pattern (exponent not all ones).
fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn is_finite3(v: vec3<f32>) -> bool {
    let e = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return all(e != vec3<u32>(0x7f800000u));
}

// IEEE binary16 bits -> f32, exact (subnormals included).
fn f16_bits_to_f32(h: u32) -> f32 {
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1fu;
    let m = h & 0x3ffu;
    if (e == 0x1fu) {
        return bitcast<f32>(sign | 0x7f800000u | (m << 13u));
    }
    if (e == 0u) {
        // m * 2^-24: exact, and a normal f32.
        let mag = f32(m) * 5.9604644775390625e-8;
        return bitcast<f32>(bitcast<u32>(mag) | sign);
    }
    return bitcast<f32>(sign | ((e + 112u) << 23u) | (m << 13u));
}

// f32 -> IEEE binary16 bits, round to nearest even, overflow to infinity,
// NaN stays NaN (the same integer algorithm as tensor::f32_to_f16_bits).
fn f32_to_f16_bits(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    let sign = (b >> 16u) & 0x8000u;
    let e = (b >> 23u) & 0xffu;
    let m = b & 0x7fffffu;
    if (e == 0xffu) {
        var nan_bit = 0u;
        if (m != 0u) { nan_bit = 0x200u; }
        return sign | 0x7c00u | nan_bit | (m >> 13u);
    }
    let he = i32(e) - 127 + 15;
    if (he >= 31) {
        return sign | 0x7c00u;
    }
    if (he <= 0) {
        if (14 - he > 24) {
            return sign;
        }
        let mm = m | 0x800000u;
        let shift = u32(14 - he);
        var hm = mm >> shift;
        let round_bit = 1u << (shift - 1u);
        if (((mm & round_bit) != 0u) & ((mm & (3u * round_bit - 1u)) != 0u)) {
            hm = hm + 1u;
        }
        return sign | hm;
    }
    let base = sign | (u32(he) << 10u) | (m >> 13u);
    if (((m & 0x1000u) != 0u) & ((m & 0x2fffu) != 0u)) {
        return base + 1u;
    }
    return base;
}

// High 32 bits of the 64-bit product a * b, from 16-bit halves (WGSL has no
// 64-bit integers).
fn mulhi(a: u32, b: u32) -> u32 {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let lo = a0 * b0;
    let m1 = a1 * b0;
    let m2 = a0 * b1;
    let mid = (lo >> 16u) + (m1 & 0xffffu) + (m2 & 0xffffu);
    return a1 * b1 + (m1 >> 16u) + (m2 >> 16u) + (mid >> 16u);
}

// n / d, exact for every u32 n, with d's magic numbers q = (d, m, s1, s2)
// from the host (Granlund-Montgomery, libdivide's branch-free form):
// llvmpipe has no vector integer division and splits `n / d` into one
// scalar division per lane, ~10x the cost of these multiplies.
fn udiv(n: u32, q: vec4<u32>) -> u32 {
    let t = mulhi(q.y, n);
    return (t + ((n - t) >> q.z)) >> q.w;
}
