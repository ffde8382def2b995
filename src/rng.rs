//! Philox4x32-10 (Salmon et al., SC'11), the one source of randomness in percept.
//!
//! Counter-based: the numbers for element `i` of a draw depend only on
//! (seed, stream, offset, i), so a GPU kernel and this CPU code produce the same
//! stream in any order. `shaders/philox.wgsl` is the WGSL twin of this file and
//! must stay identical to it operation for operation.
//!
//! Layout: key = (seed low 32 bits, seed high 32 bits); counter = (i / 4, stream,
//! offset low, offset high); element i takes word i % 4 of that block.
//!
//! Uniform floats are (word >> 8) * 2^-24, in [0, 1). Normals use Box-Muller on
//! the word pairs (0, 1) and (2, 3) of a block. To make normals bit-identical on
//! every adapter, the transcendental functions are our own polynomials built
//! from +, - and * only (all correctly rounded in WGSL), no division, no builtin
//! log/sqrt/cos. A GPU compiler may fuse `a * b + c` into one FMA; every product
//! that feeds an addition is therefore multiplied by `one`, a 1.0 the shader reads
//! from its uniforms and cannot fold, so a fused `fma(a*b, one, c)` rounds
//! exactly like the unfused sum. (llvmpipe was measured not to fuse at all.)

const M0: u32 = 0xD251_1F53;
const M1: u32 = 0xCD9E_8D57;
const W0: u32 = 0x9E37_79B9;
const W1: u32 = 0xBB67_AE85;

/// One Philox4x32 block with `rounds` rounds (10 is the standard).
pub fn philox4x32(rounds: u32, ctr: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let (mut c, mut k) = (ctr, key);
    for r in 0..rounds {
        if r > 0 {
            k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
        }
        let p0 = (M0 as u64) * (c[0] as u64);
        let p1 = (M1 as u64) * (c[2] as u64);
        let (hi0, lo0) = ((p0 >> 32) as u32, p0 as u32);
        let (hi1, lo1) = ((p1 >> 32) as u32, p1 as u32);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
    }
    c
}

/// Philox4x32-10.
pub fn philox4x32_10(ctr: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    philox4x32(10, ctr, key)
}

/// Where a draw sits in the space of Philox streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct RngStream {
    pub seed: u64,
    /// Separates independent uses within one graph (one per op instance).
    pub stream: u32,
    /// Advances between runs (training steps) without recompiling.
    pub offset: u64,
}

impl RngStream {
    pub fn new(seed: u64, stream: u32) -> RngStream {
        RngStream { seed, stream, offset: 0 }
    }
    fn key(&self) -> [u32; 2] {
        [self.seed as u32, (self.seed >> 32) as u32]
    }
    /// The four words of block `b`.
    pub fn block(&self, b: u32) -> [u32; 4] {
        philox4x32_10([b, self.stream, self.offset as u32, (self.offset >> 32) as u32], self.key())
    }
    /// The raw 32-bit word for element `i`.
    pub fn word(&self, i: u64) -> u32 {
        self.block((i / 4) as u32)[(i % 4) as usize]
    }
    /// `n` uniform floats in [0, 1).
    pub fn uniform(&self, n: usize) -> Vec<f32> {
        (0..n as u64).map(|i| uniform_f32(self.word(i))).collect()
    }
    /// `n` standard normal floats.
    pub fn normal(&self, n: usize) -> Vec<f32> {
        (0..n as u64)
            .map(|i| {
                let w = self.block((i / 4) as u32);
                let lane = (i % 4) as usize;
                let (z0, z1) = box_muller(w[lane & 2], w[(lane & 2) + 1]);
                if lane & 1 == 0 { z0 } else { z1 }
            })
            .collect()
    }
}

/// A word mapped to [0, 1): the top 24 bits times 2^-24 (exact).
pub fn uniform_f32(w: u32) -> f32 {
    (w >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Two standard normals from two words: sqrt(-2 ln u) (cos 2 pi v, sin 2 pi v),
/// u in (0, 1] so that ln u is finite, v in [0, 1).
pub fn box_muller(w0: u32, w1: u32) -> (f32, f32) {
    let u = ((w0 >> 8) + 1) as f32 * (1.0 / 16_777_216.0);
    let v = uniform_f32(w1);
    let r = portable_sqrt(-2.0 * portable_ln(u));
    let (s, c) = portable_sincos_2pi(v);
    (r * c, r * s)
}

// `one` in the shader; here a plain 1.0 (Rust never fuses).
#[inline(always)]
fn x(p: f32) -> f32 {
    p * 1.0
}

/// Coefficients of g in ln(1 + f) = f g(f), f in [sqrt(1/2) - 1, sqrt(2) - 1],
/// from tools/fit_log_poly.py (max abs error 5e-8 in f32).
const LN_G: [f32; 12] = [
    1.0,
    -0.5,
    0.333_333_3,
    -0.249_999_33,
    0.200_001_09,
    -0.166_704_83,
    0.142_856_5,
    -0.124_106_22,
    0.110_193_51,
    -0.108_794_4,
    0.107_418_02,
    -0.059_970_003,
];
// ln 2 split so that e * LN2_HI is exact for every exponent (Cody-Waite).
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;

/// Natural log of a positive normal float, from +, - and * only.
pub fn portable_ln(a: f32) -> f32 {
    let bits = a.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000); // [1, 2)
    if m > std::f32::consts::SQRT_2 {
        m = f32::from_bits(m.to_bits() - (1 << 23)); // m / 2, exact
        e += 1;
    }
    let f = m - 1.0; // exact (Sterbenz)
    let mut g = LN_G[11];
    for k in (0..11).rev() {
        g = x(g * f) + LN_G[k];
    }
    x(e as f32 * LN2_HI) + (x(e as f32 * LN2_LO) + x(f * g))
}

/// sqrt of a non-negative float via three Newton steps on 1/sqrt.
pub fn portable_sqrt(a: f32) -> f32 {
    if a <= 0.0 {
        return 0.0;
    }
    let mut y = f32::from_bits(0x5f37_59df - (a.to_bits() >> 1));
    for _ in 0..3 {
        let h = x(0.5 * a * y * y); // a y^2 / 2, evaluated left to right
        y *= 1.5 - h;
    }
    a * y
}

/// (sin 2 pi v, cos 2 pi v) for v in [0, 1) with 24 fractional bits.
pub fn portable_sincos_2pi(v: f32) -> (f32, f32) {
    let q4 = v * 4.0; // exact
    let q = q4 as u32 & 3; // quadrant (q4 < 4)
    let t = q4 - (q4 as u32) as f32; // [0, 1), exact
    let t2 = x(t * t);
    // sin(pi/2 t) = t S(t^2), cos(pi/2 t) = C(t^2): Taylor, |error| < 1e-9.
    #[allow(clippy::approx_constant)] // a fitted polynomial coefficient, not pi / 2
    const S: [f32; 7] =
        [1.570_796_3, -0.645_964_1, 0.079_692_63, -0.004_681_754, 0.000_160_441_2, -3.598_843e-6, 5.692_173e-8];
    const C: [f32; 8] =
        [1.0, -1.233_700_6, 0.253_669_5, -0.020_863_48, 0.000_919_260_3, -2.520_204e-5, 4.710_874e-7, -6.386_603e-9];
    let mut s = S[6];
    for k in (0..6).rev() {
        s = x(s * t2) + S[k];
    }
    let s = t * s;
    let mut c = C[7];
    for k in (0..7).rev() {
        c = x(c * t2) + C[k];
    }
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}
