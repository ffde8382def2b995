// Scalar weight gradient (when the shifted copies would not fit a binding):
// reads the zero-padded x directly, one pixel at a time.
struct GradScalarParams {
    c_in: u32,
    h_p: u32,
    w_p: u32,
    c_out: u32,
    h_out: u32,
    w_out: u32,
    kh: u32,
    kw: u32,
    stride_y: u32,
    stride_x: u32,
    dil_y: u32,
    dil_x: u32,
    cin_per_group: u32,
    cout_per_group: u32,
    k_total: u32,
    batch: u32,
}
@group(0) @binding(0) var<uniform> gs: GradScalarParams;
@group(0) @binding(1) var<storage, read> gs_x: array<f32>;
@group(0) @binding(2) var<storage, read> gs_dy: array<f32>;
