// ---- vec4 kernels -----------------------------------------------------------
// The input is first copied into kw shifted, strided, zero-padded planes
// (shift_copy below): copy kx holds xs[kx][n, c, y, xo] = x[n, c, y - pad_y,
// xo * stride_x + kx * dil_x - pad_x], rows padded to a multiple of 4. Then the
// pixels of tap (ky, kx) for 4 neighbouring outputs of a row are one aligned
// vec4, whatever the stride and dilation along x. Each invocation: RM output
// channels x CV groups of 4 pixels.

struct V4Params {
    c_in: u32,
    h_p: u32,           // rows of a copy (padded input height)
    pitch4: u32,        // vec4s per copy row
    c_out: u32,
    h_out: u32,
    w_out: u32,
    kh: u32,
    kw: u32,
    stride_y: u32,
    dil_y: u32,
    cin_per_group: u32,
    cout_per_group: u32,
    n_pix: u32,         // h_out * w_out
    k_total: u32,       // cin_per_group * kh * kw
    n_groups: u32,      // h_out * groups_per_row
    copy_stride4: u32,  // vec4s between copies kx and kx + 1
}
@group(0) @binding(0) var<uniform> q: V4Params;
@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
