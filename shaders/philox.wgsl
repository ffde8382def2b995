// Philox4x32-10 and the portable transforms to uniform and normal floats.
// The WGSL twin of src/rng.rs: every operation here has its counterpart
// there, in the same order, so both produce identical bits. Pulled in with
// `//!include philox`.
//
// `one` must be a 1.0 read from a uniform buffer: every product that feeds an
// addition is multiplied by it, so a compiler that fuses a*b+c into an FMA
// fuses (a*b)*one + c instead, which rounds exactly like the unfused sum.

const PHILOX_M0: u32 = 0xD2511F53u;
const PHILOX_M1: u32 = 0xCD9E8D57u;
const PHILOX_W0: u32 = 0x9E3779B9u;
const PHILOX_W1: u32 = 0xBB67AE85u;

// (high, low) words of the 64-bit product a * b, from 16-bit limbs.
fn mulhilo(a: u32, b: u32) -> vec2<u32> {
    let al = a & 0xffffu;
    let ah = a >> 16u;
    let bl = b & 0xffffu;
    let bh = b >> 16u;
    let ll = al * bl;
    let lh = al * bh;
    let hl = ah * bl;
    let hh = ah * bh;
    let mid = (ll >> 16u) + (lh & 0xffffu) + (hl & 0xffffu);
    let hi = hh + (lh >> 16u) + (hl >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

fn philox4x32_10(ctr: vec4<u32>, key: vec2<u32>) -> vec4<u32> {
    var c = ctr;
    var k = key;
    for (var r = 0u; r < 10u; r = r + 1u) {
        if (r > 0u) {
            k = vec2<u32>(k.x + PHILOX_W0, k.y + PHILOX_W1);
        }
        let p0 = mulhilo(PHILOX_M0, c.x);
        let p1 = mulhilo(PHILOX_M1, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
    }
    return c;
}

// The top 24 bits times 2^-24: [0, 1), exact.
fn philox_uniform(w: u32) -> f32 {
    return f32(w >> 8u) * (1.0 / 16777216.0);
}

const LN_G = array<f32, 12>(
    1.0, -0.5, 0.33333331, -0.24999933, 0.20000109, -0.16670483,
    0.14285649, -0.12410622, 0.11019351, -0.1087944, 0.10741802, -0.059970003);

fn portable_ln(a: f32, one: f32) -> f32 {
    let bits = bitcast<u32>(a);
    var e = i32((bits >> 23u) & 0xffu) - 127;
    var m = bitcast<f32>((bits & 0x007fffffu) | 0x3f800000u);
    if (m > 1.41421356) {
        m = bitcast<f32>(bitcast<u32>(m) - (1u << 23u));
        e = e + 1;
    }
    let f = m - 1.0;
    var g = LN_G[11];
    for (var k = 11; k > 0; k = k - 1) {
        g = (g * f) * one + LN_G[k - 1];
    }
    // ln 2 split so that e * hi is exact (Cody-Waite).
    return (f32(e) * 0.69314575) * one + ((f32(e) * 1.4286068e-6) * one + (f * g) * one);
}

fn portable_sqrt(a: f32, one: f32) -> f32 {
    if (a <= 0.0) {
        return 0.0;
    }
    var y = bitcast<f32>(0x5f3759dfu - (bitcast<u32>(a) >> 1u));
    for (var i = 0; i < 3; i = i + 1) {
        let h = (0.5 * a * y * y) * one;
        y = y * (1.5 - h);
    }
    return a * y;
}

const SIN_S = array<f32, 7>(1.5707963, -0.6459641, 0.07969263, -0.004681754, 0.0001604412, -3.598843e-6, 5.692173e-8);
const COS_C = array<f32, 8>(1.0, -1.2337006, 0.2536695, -0.02086348, 0.0009192603, -2.520204e-5, 4.710874e-7, -6.386603e-9);

// (sin 2 pi v, cos 2 pi v) for v in [0, 1) with 24 fractional bits.
fn portable_sincos_2pi(v: f32, one: f32) -> vec2<f32> {
    let q4 = v * 4.0;
    let qi = u32(q4);
    let q = qi & 3u;
    let t = q4 - f32(qi);
    let t2 = (t * t) * one;
    var s = SIN_S[6];
    for (var k = 6; k > 0; k = k - 1) {
        s = (s * t2) * one + SIN_S[k - 1];
    }
    s = t * s;
    var c = COS_C[7];
    for (var k = 7; k > 0; k = k - 1) {
        c = (c * t2) * one + COS_C[k - 1];
    }
    switch q {
        case 0u: { return vec2<f32>(s, c); }
        case 1u: { return vec2<f32>(c, -s); }
        case 2u: { return vec2<f32>(-s, -c); }
        default: { return vec2<f32>(-c, s); }
    }
}

// Two standard normals from two words (Box-Muller).
fn philox_box_muller(w0: u32, w1: u32, one: f32) -> vec2<f32> {
    let u = f32((w0 >> 8u) + 1u) * (1.0 / 16777216.0);
    let v = philox_uniform(w1);
    let r = portable_sqrt(-2.0 * portable_ln(u, one), one);
    let sc = portable_sincos_2pi(v, one);
    return vec2<f32>(r * sc.y, r * sc.x);
}
