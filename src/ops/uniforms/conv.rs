//! The uniform blocks of the generated conv family.

use crate::uniform_block;

uniform_block! {
    /// The `Params` of the generated conv family.
    pub struct ConvParams: "Params" in "conv" {
        /// input channels (whole tensor)
        c_in: u32,
        /// padded input height
        h_p: u32,
        /// padded input width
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
        /// h_out * w_out
        n_pix: u32,
        /// cin_per_group * kh * kw
        k_total: u32,
    }
}

uniform_block! {
    /// The `V4Params` of the generated conv family.
    pub struct ConvV4Params: "V4Params" in "conv" {
        c_in: u32,
        /// rows of a copy (padded input height)
        h_p: u32,
        /// vec4s per copy row
        pitch4: u32,
        c_out: u32,
        h_out: u32,
        w_out: u32,
        kh: u32,
        kw: u32,
        stride_y: u32,
        dil_y: u32,
        cin_per_group: u32,
        cout_per_group: u32,
        /// h_out * w_out
        n_pix: u32,
        /// cin_per_group * kh * kw
        k_total: u32,
        /// h_out * groups_per_row
        n_groups: u32,
        /// vec4s between copies kx and kx + 1
        copy_stride4: u32,
    }
}

uniform_block! {
    /// The `GradParams` of the generated conv family.
    pub struct ConvGradParams: "GradParams" in "conv" {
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
}

uniform_block! {
    /// The `GradScalarParams` of the generated conv family.
    pub struct ConvGradScalarParams: "GradScalarParams" in "conv" {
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
}

uniform_block! {
    /// The `DilateParams` of the generated conv family.
    pub struct ConvDilateParams: "DilateParams" in "conv" {
        h: u32,
        w: u32,
        h_z: u32,
        w_z: u32,
        /// stride B - offset: yo + bias_y is never negative
        bias_y: u32,
        bias_x: u32,
        /// B: (yo + bias_y) / stride - B is the input row
        base_y: u32,
        base_x: u32,
    }
}

uniform_block! {
    /// The `FlipParams` of the generated conv family.
    pub struct ConvFlipParams: "FlipParams" in "conv" {
        /// the transposed convolution's input channels
        c_in: u32,
        cout_per_group: u32,
        cin_per_group: u32,
        /// kh * kw
        taps: u32,
        /// elements of the weight
        n: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

uniform_block! {
    /// The `ShiftParams` of the generated conv family.
    pub struct ConvShiftParams: "ShiftParams" in "conv" {
        h: u32,
        w: u32,
        h_p: u32,
        pitch: u32,
        pad_y: u32,
        pad_x: u32,
        stride_x: u32,
        dil_x: u32,
        planes: u32,
        /// elements of all copies
        total: u32,
        _p1: u32,
        _p2: u32,
    }
}

uniform_block! {
    /// The `PadParams` of the generated conv family.
    pub struct ConvPadParams: "PadParams" in "conv" {
        h: u32,
        w: u32,
        h_p: u32,
        w_p: u32,
        pad_y: u32,
        pad_x: u32,
        _p0: u32,
        _p1: u32,
    }
}

uniform_block! {
    /// The `ShuffleParams` of the generated conv family.
    pub struct ConvShuffleParams: "ShuffleParams" in "conv" {
        h: u32,
        w: u32,
        kh: u32,
        kw: u32,
        c_out: u32,
        has_bias: u32,
        _p0: u32,
        _p1: u32,
    }
}

uniform_block! {
    /// The `BiasParams` of the generated conv family.
    pub struct ConvBiasParams: "BiasParams" in "conv" {
        n: u32,
        pixels: u32,
        c_out: u32,
        _p: u32,
    }
}
