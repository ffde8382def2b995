//! 2-D convolutions, NCHW: `conv2d` (stride, padding, dilation, groups,
//! optional bias) and `conv_transpose2d`. Kernels: the generated conv family
//! (src/shaders/gen_conv.rs writes one kernel per entry of the tile tables in
//! `tiles.rs`).
//!
//! conv2d is a direct implicit-GEMM kernel over a zero-padded copy of the
//! input (the padding is a scratch buffer, so the inner loop has no bounds
//! checks): each invocation keeps RM output channels x CN output pixels in
//! registers. Weights are PyTorch's: [O, C / groups, kh, kw].
//!
//! Files: `conv2d.rs`, `weight_grad.rs` and `transpose.rs` (one op each, with
//! its reference, encoding and backward), `tiles.rs` (the tile tables and how
//! a shape picks one), `samples.rs` (the family's conformance samples); the
//! shared geometry, attribute parsing and graph builders stay here. The
//! submodules see this module's imports through `use super::*`.

mod conv2d;
mod samples;
mod tiles;
mod transpose;
mod weight_grad;

pub use conv2d::*;
pub use samples::*;
pub use tiles::*;
pub use transpose::*;
pub use weight_grad::*;

use super::conv_direct::{self, Direct};
use super::kernel::u32_of;
use super::testdata::normal;
use super::uniforms::{
    ConvBiasParams, ConvDilateParams, ConvFlipParams, ConvGradParams, ConvGradScalarParams, ConvPadParams, ConvParams,
    ConvShiftParams, ConvShuffleParams, ConvV4Params,
};
use super::{AttrSpec, Attrs, Caps, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Geometry shared by the convolution ops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    pub stride: [usize; 2],
    pub padding: [usize; 2],
    pub dilation: [usize; 2],
    pub groups: usize,
}

impl std::fmt::Display for ConvGeom {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [sh, sw] = self.stride;
        let [ph, pw] = self.padding;
        let [dh, dw] = self.dilation;
        write!(f, "stride={sh},{sw} padding={ph},{pw} dilation={dh},{dw} groups={}", self.groups)
    }
}

impl Default for ConvGeom {
    fn default() -> ConvGeom {
        ConvGeom { stride: [1, 1], padding: [0, 0], dilation: [1, 1], groups: 1 }
    }
}

impl ConvGeom {
    /// Output size of a convolution along one axis, or None when the kernel does not fit.
    pub fn out_len(&self, axis: usize, len: usize, k: usize) -> Option<usize> {
        let span = self.dilation[axis] * (k - 1) + 1;
        let padded = len + 2 * self.padding[axis];
        (padded >= span && self.stride[axis] > 0).then(|| (padded - span) / self.stride[axis] + 1)
    }

    fn check(&self, op: &str) -> Result<()> {
        if self.stride.contains(&0) || self.dilation.contains(&0) || self.groups == 0 {
            return Err(shape_err!("{op}: stride, dilation and groups must be positive, got {self}"));
        }
        Ok(())
    }
}

/// The shapes of one conv2d.
#[derive(Clone, Copy, Debug)]
struct ConvDims {
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    kh: usize,
    kw: usize,
    ho: usize,
    wo: usize,
}

impl ConvDims {
    /// Columns of a shifted copy (output width rounded up to vec4s).
    fn pitch(&self) -> usize {
        self.wo.div_ceil(4) * 4
    }
    /// Elements of the kw shifted copies of the vec4 path.
    fn shifted_elems(&self, g: &ConvGeom) -> usize {
        self.kw * self.n * self.c * (self.h + 2 * g.padding[0]) * self.pitch()
    }
    /// The vec4 path is used whenever its copies fit one binding and the
    /// copy's grid (rows, kw x planes) fits WebGPU's minimum grid limit.
    fn vec4_path(&self, g: &ConvGeom) -> bool {
        let rows = self.h + 2 * g.padding[0];
        self.shifted_elems(g) * 4 <= MIN_BINDING_BYTES && rows <= 65535 && self.kw * self.n * self.c <= 65535
    }
}

impl Graph {
    /// conv2d(x, weight [, bias]).
    pub fn conv2d(&mut self, x: ValueId, weight: ValueId, bias: Option<ValueId>, geom: ConvGeom) -> Result<ValueId> {
        let ins: Vec<ValueId> = [x, weight].into_iter().chain(bias).collect();
        self.apply1(Arc::new(Conv2d { geom, force: None }), &ins)
    }
    /// conv_transpose2d(x, weight [, bias]).
    pub fn conv_transpose2d(
        &mut self,
        x: ValueId,
        weight: ValueId,
        bias: Option<ValueId>,
        geom: ConvGeom,
        output_padding: [usize; 2],
    ) -> Result<ValueId> {
        let ins: Vec<ValueId> = [x, weight].into_iter().chain(bias).collect();
        self.apply1(Arc::new(ConvTranspose2d { geom, output_padding }), &ins)
    }
}

fn pair(a: &Attrs, name: &str, default: usize) -> Result<[usize; 2]> {
    let v = a.ints(name, &[default as i64, default as i64])?;
    let v: Vec<usize> = v
        .into_iter()
        .map(|x| usize::try_from(x).map_err(|_| Error::Attr(format!("{name} must be non-negative"))))
        .collect::<Result<_>>()?;
    match v.as_slice() {
        [s] => Ok([*s, *s]),
        [a, b] => Ok([*a, *b]),
        _ => Err(Error::Attr(format!("{name} takes one or two values, got {}", v.len()))),
    }
}

fn geom_attrs(a: &Attrs) -> Result<ConvGeom> {
    Ok(ConvGeom {
        stride: pair(a, "stride", 1)?,
        padding: pair(a, "padding", 0)?,
        dilation: pair(a, "dilation", 1)?,
        groups: a.usize("groups", 1)?,
    })
}

const CONV_ATTRS: &[AttrSpec] = &[
    AttrSpec { name: "stride", doc: "pair = 1,1" },
    AttrSpec { name: "padding", doc: "pair = 0,0 (zeros)" },
    AttrSpec { name: "dilation", doc: "pair = 1,1" },
    AttrSpec { name: "groups", doc: "integer = 1 (= channels: depthwise)" },
];

const TRANSPOSE_ATTRS: &[AttrSpec] = &[
    AttrSpec { name: "stride", doc: "pair = 1,1" },
    AttrSpec { name: "padding", doc: "pair = 0,0" },
    AttrSpec { name: "output_padding", doc: "pair = 0,0 (each < stride or dilation)" },
    AttrSpec { name: "dilation", doc: "pair = 1,1" },
    AttrSpec { name: "groups", doc: "integer = 1" },
];

const WGRAD_ATTRS: &[AttrSpec] = &[
    AttrSpec { name: "kernel", doc: "pair (required): kh,kw" },
    AttrSpec { name: "bias", doc: "bool = false (also output the bias gradient, dy summed over N, H, W)" },
    AttrSpec { name: "stride", doc: "pair = 1,1" },
    AttrSpec { name: "padding", doc: "pair = 0,0" },
    AttrSpec { name: "dilation", doc: "pair = 1,1" },
    AttrSpec { name: "groups", doc: "integer = 1" },
];

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "conv2d",
            summary: "2-D convolution, NCHW, weight [O, C/groups, kh, kw]",
            inputs: &["x", "weight", "bias?"],
            outputs: &["y"],
            attrs: CONV_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Conv2d { geom: geom_attrs(a)?, force: None })) },
        },
        OpSpec {
            name: "conv_transpose2d",
            summary: "transposed 2-D convolution, NCHW, weight [Cin, Cout/groups, kh, kw]",
            inputs: &["x", "weight", "bias?"],
            outputs: &["y"],
            attrs: TRANSPOSE_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(ConvTranspose2d { geom: geom_attrs(a)?, output_padding: pair(a, "output_padding", 0)? }))
            },
        },
        OpSpec {
            name: "conv2d_weight_grad",
            summary: "gradient of a conv2d's weight from x and dy",
            inputs: &["x", "dy"],
            outputs: &["dweight"],
            attrs: WGRAD_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> {
                let kernel = pair(a, "kernel", 0)?;
                if kernel.contains(&0) {
                    return Err(Error::Attr("conv2d_weight_grad: attribute 'kernel' (kh,kw) is required".into()));
                }
                Ok(Arc::new(Conv2dWeightGrad {
                    geom: geom_attrs(a)?,
                    kernel,
                    bias: a.bool("bias", false)?,
                    force: None,
                }))
            },
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_reach_every_conv_tile() {
        let mut used = std::collections::BTreeSet::new();
        for s in samples() {
            let ins: Vec<TensorInfo> = s.inputs.iter().map(|t| t.info()).collect();
            let outs = s.op.infer(&ins).unwrap();
            for d in
                s.op.encode(&EncodeCtx { inputs: &ins, outputs: &outs, caps: crate::ops::Caps::default() }).unwrap()
            {
                used.insert(d.entry);
            }
        }
        let all = CONV_TILES
            .iter()
            .chain(&CONV_V4_TILES)
            .chain(&CONV_V4_K3_TILES)
            .chain(&CONV_V4_K5_TILES)
            .chain(&WGRAD_TILES)
            .chain(&WGRAD_S_TILES);
        let mut missing: Vec<&str> = all.map(|t| t.2).filter(|e| !used.contains(e)).collect();
        for e in
            ["bias_add_inplace", "zero_fill", "pad2d", "shift_copy", "pixel_shuffle", "zero_insert", "flip_weights"]
        {
            if !used.contains(e) {
                missing.push(e);
            }
        }
        assert!(missing.is_empty(), "no sample reaches {missing:?}");
    }
}
