// ---- weight gradient ------------------------------------------------------
// dW[o, k] = sum over images and output pixels of dy[n, o, p] * im2col(x)[n, k, p],
// k = (c, ky, kx): the same shifted copies of x as the forward pass, and dy
// copied to rows of `pitch4` vec4s with zeros past w_out (the copies' extra
// columns then meet zeros). Each invocation: RM output channels (uniform) x
// CN taps, vec4 partial sums reduced at the end; the reduction over pixels
// runs in a fixed order (deterministic).
struct GradParams {
    c_in: u32,
    h_p: u32,
    pitch4: u32,
    c_out: u32,
    h_out: u32,
    kh: u32,
    kw: u32,
    stride_y: u32,
    dil_y: u32,
    cin_per_group: u32,
    cout_per_group: u32,
    k_total: u32,
    batch: u32,
    copy_stride4: u32,
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> gq: GradParams;
@group(0) @binding(1) var<storage, read> gx4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> gdy4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> gdw: array<f32>;
