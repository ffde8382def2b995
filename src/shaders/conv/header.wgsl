//
// Direct convolution of a pre-padded input, im2col never materialised. Each
// invocation: RM output channels (uniform per workgroup, so weight loads are
// scalar) x CN output pixels (its own). Out-of-range pixels and channels are
// clamped on load and skipped on store.

struct Params {
    c_in: u32,          // input channels (whole tensor)
    h_p: u32,           // padded input height
    w_p: u32,           // padded input width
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
    n_pix: u32,         // h_out * w_out
    k_total: u32,       // cin_per_group * kh * kw
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> xp: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

override WGX: u32 = 16u;
