// Helpers of the fused elementwise kernels. src/ops/fused.rs generates one
// kernel per chain structure: this file, then the bindings, the index
// arithmetic and one call of an elementwise_math function per fused node.
//!include common
//!include elementwise_math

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
