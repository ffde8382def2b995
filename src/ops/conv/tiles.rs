//! The tile tables of the generated conv kernels and how a convolution picks
//! one. These tables are the single source of the kernels: src/shaders/gen_conv.rs
//! writes one entry point per row, named by its entry.

/// (rows = output channels, columns = pixels, entry) per invocation, biggest first. These tables are the
/// single source of the conv kernels: src/shaders/gen_conv.rs writes one entry point per row, named by its entry.
pub const CONV_TILES: [(usize, usize, &str); 7] = [
    (16, 4, "conv2d_r16c4"),
    (8, 8, "conv2d_r8c8"),
    (8, 4, "conv2d_r8c4"),
    (4, 4, "conv2d_r4c4"),
    (1, 8, "conv2d_r1c8"),
    (1, 4, "conv2d_r1c4"),
    (1, 1, "conv2d_r1c1"),
];
pub(super) const CONV_WGX: usize = 16;

/// (rows, vec4 pixel groups, entry) of the vec4 kernels.
pub const CONV_V4_TILES: [(usize, usize, &str); 10] = [
    (32, 8, "conv2d_v4_r32c8"),
    (16, 8, "conv2d_v4_r16c8"),
    (16, 4, "conv2d_v4_r16c4"),
    (8, 4, "conv2d_v4_r8c4"),
    (4, 4, "conv2d_v4_r4c4"),
    (4, 2, "conv2d_v4_r4c2"),
    (1, 8, "conv2d_v4_r1c8"),
    (1, 4, "conv2d_v4_r1c4"),
    (1, 2, "conv2d_v4_r1c2"),
    (1, 1, "conv2d_v4_r1c1"),
];
/// The same tiles with the 3x3 taps unrolled (the loop runs over channels only).
pub const CONV_V4_K3_TILES: [(usize, usize, &str); 10] = [
    (32, 8, "conv2d_v4_k3x3_r32c8"),
    (16, 8, "conv2d_v4_k3x3_r16c8"),
    (16, 4, "conv2d_v4_k3x3_r16c4"),
    (8, 4, "conv2d_v4_k3x3_r8c4"),
    (4, 4, "conv2d_v4_k3x3_r4c4"),
    (4, 2, "conv2d_v4_k3x3_r4c2"),
    (1, 8, "conv2d_v4_k3x3_r1c8"),
    (1, 4, "conv2d_v4_k3x3_r1c4"),
    (1, 2, "conv2d_v4_k3x3_r1c2"),
    (1, 1, "conv2d_v4_k3x3_r1c1"),
];
/// The 5x5 unrolled tiles (depthwise convolutions, mostly).
pub const CONV_V4_K5_TILES: [(usize, usize, &str); 5] = [
    (4, 4, "conv2d_v4_k5x5_r4c4"),
    (1, 8, "conv2d_v4_k5x5_r1c8"),
    (1, 4, "conv2d_v4_k5x5_r1c4"),
    (1, 2, "conv2d_v4_k5x5_r1c2"),
    (1, 1, "conv2d_v4_k5x5_r1c1"),
];
/// Kernel sizes whose taps are unrolled (the loop then runs over channels only), with their tiles.
pub const CONV_V4_UNROLLED: [((usize, usize), &[(usize, usize, &str)]); 2] =
    [((3, 3), &CONV_V4_K3_TILES), ((5, 5), &CONV_V4_K5_TILES)];
pub(super) const CONV_V4_WGX: usize = 8;
/// The smallest max_storage_buffer_binding_size WebGPU allows: the shifted
/// copies of the vec4 path must fit it on every adapter.
pub(super) const MIN_BINDING_BYTES: usize = 128 << 20;

/// The vec4 tiles for a kernel size (unrolled taps for 3x3 and 5x5).
pub(super) fn v4_tiles(kernel: (usize, usize)) -> &'static [(usize, usize, &'static str)] {
    CONV_V4_UNROLLED.iter().find(|(k, _)| *k == kernel).map_or(&CONV_V4_TILES[..], |&(_, tiles)| tiles)
}

/// Like `choose_conv_tile`, for the vec4 kernels (the unrolled ones for 3x3 and 5x5 kernels).
pub(super) fn choose_v4_tile(
    o_per_group: usize,
    o: usize,
    groups: usize,
    batch: usize,
    kernel: (usize, usize),
) -> (usize, usize, &'static str) {
    let tiles = v4_tiles(kernel);
    for &(rows, cols, entry) in tiles {
        if !o_per_group.is_multiple_of(rows) {
            continue;
        }
        let (gx, gy) = (groups.div_ceil(cols * CONV_V4_WGX), o.div_ceil(rows));
        let waste = (gx * cols * CONV_V4_WGX * gy * rows) as f64 / (groups * o) as f64;
        if gx * gy * batch >= 16 && waste <= 1.3 {
            return (rows, cols, entry);
        }
    }
    tiles[tiles.len() - 1]
}

/// The biggest tile whose rows stay inside one group and which still gives
/// at least 16 workgroups with at most 30% padding waste.
pub(super) fn choose_conv_tile(
    o_per_group: usize,
    o: usize,
    pixels: usize,
    batch: usize,
) -> (usize, usize, &'static str) {
    for &(rows, cols, entry) in &CONV_TILES {
        if !o_per_group.is_multiple_of(rows) {
            continue;
        }
        let (gx, gy) = (pixels.div_ceil(cols * CONV_WGX), o.div_ceil(rows));
        let waste = (gx * cols * CONV_WGX * gy * rows) as f64 / (pixels * o) as f64;
        if gx * gy * batch >= 16 && waste <= 1.3 {
            return (rows, cols, entry);
        }
    }
    CONV_TILES[CONV_TILES.len() - 1]
}

/// (rows = output channels, taps, entry) per invocation of the weight-gradient kernels (shifted vec4 copies).
pub const WGRAD_TILES: [(usize, usize, &str); 5] = [
    (8, 4, "conv2d_wgrad_r8c4"),
    (4, 4, "conv2d_wgrad_r4c4"),
    (4, 2, "conv2d_wgrad_r4c2"),
    (1, 4, "conv2d_wgrad_r1c4"),
    (1, 1, "conv2d_wgrad_r1c1"),
];
/// The same tiles for the scalar weight gradient (zero-padded x read directly).
pub const WGRAD_S_TILES: [(usize, usize, &str); 5] = [
    (8, 4, "conv2d_wgrad_s_r8c4"),
    (4, 4, "conv2d_wgrad_s_r4c4"),
    (4, 2, "conv2d_wgrad_s_r4c2"),
    (1, 4, "conv2d_wgrad_s_r1c4"),
    (1, 1, "conv2d_wgrad_s_r1c1"),
];
pub(super) const WGRAD_WGX: usize = 8;

pub(super) fn choose_wgrad_tile(
    tiles: &[(usize, usize, &'static str)],
    o_per_group: usize,
    o: usize,
    k: usize,
) -> (usize, usize, &'static str) {
    for &(rows, cols, entry) in tiles {
        if !o_per_group.is_multiple_of(rows) {
            continue;
        }
        let (gx, gy) = (k.div_ceil(cols * WGRAD_WGX), o.div_ceil(rows));
        let waste = (gx * cols * WGRAD_WGX * gy * rows) as f64 / (k * o) as f64;
        if gx * gy >= 16 && waste <= 1.3 {
            return (rows, cols, entry);
        }
    }
    tiles[tiles.len() - 1]
}
