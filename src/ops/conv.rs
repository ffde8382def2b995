//! 2-D convolutions, NCHW: `conv2d` (stride, padding, dilation, groups,
//! optional bias) and `conv_transpose2d`. Kernels: the generated conv family
//! (src/shaders/gen_conv.rs writes one kernel per entry of the tile tables below).
//!
//! conv2d is a direct implicit-GEMM kernel over a zero-padded copy of the
//! input (the padding is a scratch buffer, so the inner loop has no bounds
//! checks): each invocation keeps RM output channels x CN output pixels in
//! registers. Weights are PyTorch's: [O, C / groups, kh, kw].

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Conv2d {
    pub geom: ConvGeom,
    /// None: choose the kernel (matmul for pointwise convolutions, the vec4
    /// kernels when their copies fit, the scalar ones otherwise). Some(entry):
    /// run that kernel; conformance samples use it so that every kernel is tested.
    pub force: Option<&'static str>,
}

impl Conv2d {
    fn dims(&self, inputs: &[TensorInfo]) -> Result<ConvDims> {
        expect_inputs("conv2d", inputs, 2, 3)?;
        self.geom.check("conv2d")?;
        let (x, wt) = (&inputs[0], &inputs[1]);
        if x.dtype != DType::F32 || wt.dtype != DType::F32 || x.shape.rank() != 4 || wt.shape.rank() != 4 {
            return Err(shape_err!(
                "conv2d: x must be f32 [N, C, H, W] and weight f32 [O, C/groups, kh, kw], got {x} and {wt}"
            ));
        }
        let [n, c, h, w] = [x.shape.dims()[0], x.shape.dims()[1], x.shape.dims()[2], x.shape.dims()[3]];
        let [o, cg, kh, kw] = [wt.shape.dims()[0], wt.shape.dims()[1], wt.shape.dims()[2], wt.shape.dims()[3]];
        let g = self.geom.groups;
        if c % g != 0 || o % g != 0 || cg != c / g {
            return Err(shape_err!(
                "conv2d: with groups = {g}, x {} needs C divisible by groups and weight [O, C/groups = {}, kh, kw] \
                    with O divisible by groups; weight is {}",
                x.shape,
                c / g.max(1),
                wt.shape
            ));
        }
        if kh == 0 || kw == 0 {
            return Err(shape_err!("conv2d: empty kernel {}", wt.shape));
        }
        if let Some(b) = inputs.get(2)
            && (b.dtype != DType::F32 || b.shape.dims() != [o])
        {
            return Err(shape_err!("conv2d: bias is {b}, expected f32[{o}]"));
        }
        let (ho, wo) = match (self.geom.out_len(0, h, kh), self.geom.out_len(1, w, kw)) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                return Err(shape_err!(
                    "conv2d: kernel {kh}x{kw} (dilation {:?}) does not fit the padded input of x {}",
                    self.geom.dilation,
                    x.shape
                ));
            }
        };
        Ok(ConvDims { n, c, h, w, o, kh, kw, ho, wo })
    }
}

/// Reference convolution (also the backward references' building block): f64 sums.
pub fn conv2d_ref(x: &[f32], wt: &[f32], bias: Option<&[f32]>, d: [usize; 9], geom: &ConvGeom) -> Vec<f32> {
    let [n, c, h, w, o, kh, kw, ho, wo] = d;
    let (cg, og) = (c / geom.groups, o / geom.groups);
    let mut out = vec![0f32; n * o * ho * wo];
    for b in 0..n {
        for oc in 0..o {
            let grp = oc / og;
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = bias.map_or(0.0, |bv| bv[oc] as f64);
                    for ci in 0..cg {
                        let cc = grp * cg + ci;
                        for ky in 0..kh {
                            let iy = (oy * geom.stride[0] + ky * geom.dilation[0]) as isize - geom.padding[0] as isize;
                            if iy < 0 || iy >= h as isize {
                                continue;
                            }
                            for kx in 0..kw {
                                let ix =
                                    (ox * geom.stride[1] + kx * geom.dilation[1]) as isize - geom.padding[1] as isize;
                                if ix < 0 || ix >= w as isize {
                                    continue;
                                }
                                let xv = x[((b * c + cc) * h + iy as usize) * w + ix as usize] as f64;
                                let wv = wt[((oc * cg + ci) * kh + ky) * kw + kx] as f64;
                                acc += xv * wv;
                            }
                        }
                    }
                    out[((b * o + oc) * ho + oy) * wo + ox] = acc as f32;
                }
            }
        }
    }
    out
}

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
const CONV_WGX: usize = 16;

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
const CONV_V4_WGX: usize = 8;
/// The smallest max_storage_buffer_binding_size WebGPU allows: the shifted
/// copies of the vec4 path must fit it on every adapter.
const MIN_BINDING_BYTES: usize = 128 << 20;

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

/// The vec4 tiles for a kernel size (unrolled taps for 3x3 and 5x5).
fn v4_tiles(kernel: (usize, usize)) -> &'static [(usize, usize, &'static str)] {
    CONV_V4_UNROLLED.iter().find(|(k, _)| *k == kernel).map_or(&CONV_V4_TILES[..], |&(_, tiles)| tiles)
}

/// Like `choose_conv_tile`, for the vec4 kernels (the unrolled ones for 3x3 and 5x5 kernels).
fn choose_v4_tile(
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
fn choose_conv_tile(o_per_group: usize, o: usize, pixels: usize, batch: usize) -> (usize, usize, &'static str) {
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

impl Op for Conv2d {
    fn name(&self) -> &'static str {
        "conv2d"
    }
    /// f16 storage (inference): all float inputs f16, computed in f32, output f16.
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let half = super::half::is_f16("conv2d", inputs)?;
        let d = self.dims(&super::half::as_f32(inputs))?;
        let out = vec![TensorInfo::new(DType::F32, [d.n, d.o, d.ho, d.wo])];
        Ok(if half { super::half::outputs_f16(out) } else { out })
    }
    /// Scratch 0: the padded input (scalar path) or the shifted copies (vec4
    /// path); scratch 1: a zero bias when none is given.
    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        if super::half::is_f16("conv2d", inputs).unwrap_or(false) {
            return super::half::scratch(self, inputs, outputs);
        }
        let Ok(d) = self.dims(inputs) else { return Vec::new() };
        if self.is_pointwise(&d) {
            // The matmul's own (split-K partial sums for C > 32768).
            let (mm, ab, out) = Self::pointwise_matmul(&d);
            return mm.scratch(&ab, std::slice::from_ref(&out));
        }
        if self.direct(&d).is_some() {
            return Vec::new();
        }
        let [py, px] = self.geom.padding;
        let first = if self.use_vec4(&d) {
            d.shifted_elems(&self.geom)
        } else if py + px > 0 {
            d.n * d.c * (d.h + 2 * py) * (d.w + 2 * px)
        } else {
            1
        };
        vec![TensorInfo::new(DType::F32, [first]), TensorInfo::new(DType::F32, [d.o])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        if super::half::is_f16("conv2d", &infos)? {
            return super::half::cpu(self, inputs);
        }
        let d = self.dims(&infos)?;
        let bias = match inputs.get(2) {
            Some(b) => Some(b.as_f32()?),
            None => None,
        };
        let out = conv2d_ref(
            inputs[0].as_f32()?,
            inputs[1].as_f32()?,
            bias,
            [d.n, d.c, d.h, d.w, d.o, d.kh, d.kw, d.ho, d.wo],
            &self.geom,
        );
        Ok(vec![Tensor::from_f32([d.n, d.o, d.ho, d.wo], out)?])
    }
    /// The direct kernels (f32, no dilation) apply an epilogue as they store.
    fn takes_epilogue(&self, inputs: &[TensorInfo]) -> bool {
        let f32_only = inputs.iter().all(|i| i.dtype == DType::F32);
        f32_only && self.dims(inputs).is_ok_and(|d| !self.is_pointwise(&d) && self.direct(&d).is_some())
    }
    fn encode_with_epilogue(&self, cx: &EncodeCtx, epilogue: &super::fused::Epilogue) -> Result<Vec<Dispatch>> {
        let d = self.dims(cx.inputs)?;
        let direct = self
            .direct(&d)
            .filter(|_| !self.is_pointwise(&d))
            .ok_or_else(|| shape_err!("conv2d: no direct kernel for these shapes, so no epilogue"))?;
        let bias = (cx.inputs.len() == 3).then_some(Slot::In(2));
        conv_direct::encode_forward(
            &direct,
            Slot::In(0),
            Slot::In(1),
            bias,
            Slot::Out(0),
            caps_for(self.force, cx.caps),
            Some(epilogue),
        )
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        if super::half::is_f16("conv2d", cx.inputs)? {
            return super::half::encode(self, cx);
        }
        let d = self.dims(cx.inputs)?;
        if self.is_pointwise(&d) {
            return self.encode_pointwise(cx, d);
        }
        if let Some(direct) = self.direct(&d) {
            let bias = (cx.inputs.len() == 3).then_some(Slot::In(2));
            return conv_direct::encode_forward(
                &direct,
                Slot::In(0),
                Slot::In(1),
                bias,
                Slot::Out(0),
                caps_for(self.force, cx.caps),
                None,
            );
        }
        if self.use_vec4(&d) {
            return self.encode_vec4(cx, d);
        }
        let g = self.geom;
        let (hp, wp) = (d.h + 2 * g.padding[0], d.w + 2 * g.padding[1]);
        let mut v = Vec::new();
        let mut x_slot = Slot::In(0);
        if g.padding[0] + g.padding[1] > 0 {
            let planes = d.n * d.c;
            if planes > cx.caps.max_workgroups_per_dim as usize {
                return Err(shape_err!("conv2d: {planes} images x channels exceed the dispatch grid"));
            }
            u32_of(planes * hp * wp, "padded elements")?;
            let pp = ConvPadParams {
                h: u32_of(d.h, "H")?,
                w: u32_of(d.w, "W")?,
                h_p: u32_of(hp, "H")?,
                w_p: u32_of(wp, "W")?,
                pad_y: g.padding[0] as u32,
                pad_x: g.padding[1] as u32,
                _p0: 0,
                _p1: 0,
            };
            let groups = [wp.div_ceil(8) as u32, hp.div_ceil(8) as u32, planes as u32];
            v.push(
                Dispatch::new("conv", "pad2d").uniforms(pp).read(Slot::In(0)).write(Slot::Scratch(0)).groups(groups),
            );
            x_slot = Slot::Scratch(0);
        }
        let bias_slot = self.bias_slot(cx, d.o, &mut v);
        let pixels = d.ho * d.wo;
        u32_of(d.n * d.c * hp * wp, "padded input elements")?;
        u32_of(d.n * d.o * pixels, "output elements")?;
        let (cg, og) = (d.c / g.groups, d.o / g.groups);
        let params = ConvParams {
            c_in: d.c as u32,
            h_p: hp as u32,
            w_p: wp as u32,
            c_out: d.o as u32,
            h_out: d.ho as u32,
            w_out: d.wo as u32,
            kh: d.kh as u32,
            kw: d.kw as u32,
            stride_y: g.stride[0] as u32,
            stride_x: g.stride[1] as u32,
            dil_y: g.dilation[0] as u32,
            dil_x: g.dilation[1] as u32,
            cin_per_group: cg as u32,
            cout_per_group: og as u32,
            n_pix: pixels as u32,
            k_total: (cg * d.kh * d.kw) as u32,
        };
        let (rows, cols, entry) = match self.forced(&CONV_TILES) {
            Some(t) => t,
            None if self.force.is_some() => {
                return Err(shape_err!("conv2d: unknown kernel '{}'", self.force.unwrap_or_default()));
            }
            None => choose_conv_tile(og, d.o, pixels, d.n),
        };
        if pixels == 0 || d.n == 0 {
            return Ok(v);
        }
        v.push(
            Dispatch::new("conv", entry)
                .constant("WGX", CONV_WGX as f64)
                .uniforms(params)
                .read(x_slot)
                .read(Slot::In(1))
                .read(bias_slot)
                .write(Slot::Out(0))
                .groups([pixels.div_ceil(cols * CONV_WGX) as u32, d.o.div_ceil(rows) as u32, u32_of(d.n, "batch")?]),
        );
        Ok(v)
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        self.dims(&super::half::as_f32(inputs))
            .map_or(0.0, |d| 2.0 * (d.n * d.o * d.ho * d.wo * (d.c / self.geom.groups) * d.kh * d.kw) as f64)
    }
    /// A pointwise convolution with a bias runs as the matmul and a separate
    /// bias add: as an elementwise node, the add fuses with what follows
    /// (the ReLU and sigmoid of a squeeze-excitation block).
    fn lower(&self, g: &mut Graph, inputs: &[ValueId]) -> Result<Option<Vec<ValueId>>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|&v| g.info(v).clone()).collect();
        let Ok(d) = self.dims(&infos) else { return Ok(None) };
        if inputs.len() != 3 || !self.is_pointwise(&d) || infos[0].dtype != DType::F32 {
            return Ok(None);
        }
        let y = g.apply1(Arc::new(*self), &inputs[..2])?;
        let b = g.reshape(inputs[2], &[1, d.o as i64, 1, 1])?;
        Ok(Some(vec![g.add(y, b)?]))
    }
    /// dx = conv_transpose2d(dy, W) (output_padding restores x's size),
    /// dW = conv2d_weight_grad(x, dy), db = dy summed over N, H, W.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None; inputs.len()]) };
        if g.dtype(inputs[0]) == DType::F16 {
            return Err(Error::Invalid("conv2d: f16 storage is for inference; train in f32".into()));
        }
        let (x, w) = (inputs[0], inputs[1]);
        let xs = g.shape(x).dims().to_vec();
        let ks = g.shape(w).dims().to_vec();
        let geo = self.geom;
        let op =
            |a: usize, len: usize, k: usize| (len + 2 * geo.padding[a] - geo.dilation[a] * (k - 1) - 1) % geo.stride[a];
        let t = ConvTranspose2d { geom: geo, output_padding: [op(0, xs[2], ks[2]), op(1, xs[3], ks[3])] };
        let dx = g.apply1(Arc::new(t), &[dy, w])?;
        let grads = g.apply(
            Arc::new(Conv2dWeightGrad { geom: geo, kernel: [ks[2], ks[3]], bias: inputs.len() == 3, force: None }),
            &[x, dy],
        )?;
        let mut out = vec![Some(dx), Some(grads[0])];
        if inputs.len() == 3 {
            out.push(Some(grads[1]));
        }
        Ok(out)
    }
}

/// The direct kernels' view of a convolution (src/ops/conv_direct.rs), when
/// they take it: kernels up to 7x7, strides up to 4, no dilation. A forced
/// kernel other than "direct" / "direct-plain" skips them.
fn direct_of(force: Option<&'static str>, geom: &ConvGeom, d: &ConvDims) -> Option<Direct> {
    if force.is_some_and(|f| !f.starts_with("direct")) || geom.dilation != [1, 1] {
        return None;
    }
    let direct = Direct::conv(d.n, d.c, d.h, d.w, d.o, d.kh, d.kw, d.ho, d.wo, geom.stride, geom.padding, geom.groups);
    direct.supported().then_some(direct)
}

/// The adapter's capabilities as a kernel sees them: "direct-plain" (samples
/// only) turns off the loads lanes share through subgroups.
fn caps_for(force: Option<&'static str>, caps: Caps) -> Caps {
    if force == Some("direct-plain") { Caps { subgroups: false, subgroup_min: 0, ..caps } } else { caps }
}

impl Conv2d {
    /// A 1x1, stride-1, unpadded, ungrouped convolution is a batched matmul
    /// W [O, C] @ x[n] [C, H W]: the matmul kernels run it with no copy.
    fn is_pointwise(&self, d: &ConvDims) -> bool {
        let g = &self.geom;
        self.force.is_none() && d.kh == 1 && d.kw == 1 && g.stride == [1, 1] && g.padding == [0, 0] && g.groups == 1
    }

    /// The direct kernel (src/ops/conv_direct.rs), when it takes this
    /// convolution: any kernel size up to 7x7 and stride up to 4, without
    /// dilation. `force: Some("direct")` pins it, any other forced kernel
    /// skips it.
    fn direct(&self, d: &ConvDims) -> Option<Direct> {
        direct_of(self.force, &self.geom, d)
    }

    fn use_vec4(&self, d: &ConvDims) -> bool {
        match self.force {
            None => d.vec4_path(&self.geom),
            Some(entry) => entry.starts_with("conv2d_v4"),
        }
    }

    /// The forced tile, if any, from the given table.
    fn forced(&self, tiles: &[(usize, usize, &'static str)]) -> Option<(usize, usize, &'static str)> {
        self.force.and_then(|f| tiles.iter().copied().find(|t| t.2 == f))
    }

    /// The matmul a pointwise convolution is, and the infos it sees: weight [O, C] @ x [N, C, H W].
    fn pointwise_matmul(d: &ConvDims) -> (super::matmul::Matmul, [TensorInfo; 2], TensorInfo) {
        let pixels = d.h * d.w;
        let a = TensorInfo::new(DType::F32, [d.o, d.c]);
        let b = TensorInfo::new(DType::F32, [d.n, d.c, pixels]);
        (super::matmul::Matmul::default(), [a, b], TensorInfo::new(DType::F32, [d.n, d.o, pixels]))
    }

    fn encode_pointwise(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
        let pixels = d.h * d.w;
        let (mm, ab, out) = Self::pointwise_matmul(&d);
        let inner = EncodeCtx { inputs: &ab, outputs: std::slice::from_ref(&out), caps: cx.caps };
        // The matmul's a is our weight (input 1) and its b our x (input 0).
        let swap = |s: Slot| match s {
            Slot::In(0) => Slot::In(1),
            Slot::In(1) => Slot::In(0),
            other => other,
        };
        let mut v: Vec<Dispatch> = mm
            .encode(&inner)?
            .into_iter()
            .map(|mut d| {
                for b in &mut d.bindings {
                    b.slot = swap(b.slot);
                }
                d
            })
            .collect();
        if cx.inputs.len() == 3 && !v.is_empty() {
            let n = d.n * d.o * pixels;
            let p = ConvBiasParams {
                n: u32_of(n, "output elements")?,
                pixels: u32_of(pixels.max(1), "pixels")?,
                c_out: d.o as u32,
                _p: 0,
            };
            let groups = super::elementwise::row_grid_3d(d.n * d.o, pixels, cx.caps.max_workgroups_per_dim)?;
            v.push(
                Dispatch::new("conv", "bias_add_inplace")
                    .uniforms(p)
                    .read(Slot::In(2))
                    .write(Slot::Out(0))
                    .groups(groups),
            );
        }
        Ok(v)
    }

    /// The bias binding: the given bias, or a zero-filled scratch (one more dispatch).
    fn bias_slot(&self, cx: &EncodeCtx, o: usize, v: &mut Vec<Dispatch>) -> Slot {
        if cx.inputs.len() == 3 {
            return Slot::In(2);
        }
        // zero_fill reads no uniforms.
        v.push(Dispatch::new("conv", "zero_fill").write(Slot::Scratch(1)).groups([o.div_ceil(64) as u32, 1, 1]));
        Slot::Scratch(1)
    }

    /// Shifted copies, then the vec4 kernel.
    fn encode_vec4(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
        let g = self.geom;
        let hp = d.h + 2 * g.padding[0];
        let pitch = d.pitch();
        let planes = d.n * d.c;
        let total = d.shifted_elems(&g);
        let mut v = Vec::new();
        let sp = ConvShiftParams {
            h: d.h as u32,
            w: d.w as u32,
            h_p: hp as u32,
            pitch: pitch as u32,
            pad_y: g.padding[0] as u32,
            pad_x: g.padding[1] as u32,
            stride_x: g.stride[1] as u32,
            dil_x: g.dilation[1] as u32,
            planes: planes as u32,
            total: total as u32,
            _p1: 0,
            _p2: 0,
        };
        let groups = [(pitch / 4).div_ceil(8) as u32, hp.div_ceil(8) as u32, (d.kw * planes) as u32];
        v.push(
            Dispatch::new("conv", "shift_copy").uniforms(sp).read(Slot::In(0)).write(Slot::Scratch(0)).groups(groups),
        );
        let bias = self.bias_slot(cx, d.o, &mut v);
        let pixels = d.ho * d.wo;
        if pixels == 0 || d.n == 0 {
            return Ok(v);
        }
        u32_of(d.n * d.o * pixels, "output elements")?;
        let (cg, og) = (d.c / g.groups, d.o / g.groups);
        let pitch4 = pitch / 4;
        let n_groups = d.ho * pitch4;
        let params = ConvV4Params {
            c_in: d.c as u32,
            h_p: hp as u32,
            pitch4: pitch4 as u32,
            c_out: d.o as u32,
            h_out: d.ho as u32,
            w_out: d.wo as u32,
            kh: d.kh as u32,
            kw: d.kw as u32,
            stride_y: g.stride[0] as u32,
            dil_y: g.dilation[0] as u32,
            cin_per_group: cg as u32,
            cout_per_group: og as u32,
            n_pix: pixels as u32,
            k_total: (cg * d.kh * d.kw) as u32,
            n_groups: n_groups as u32,
            copy_stride4: (planes * hp * pitch4) as u32,
        };
        // A forced kernel: the general ones take any size, the unrolled ones only theirs.
        let (rows, cols, entry) = match self.forced(&CONV_V4_TILES).or_else(|| self.forced(v4_tiles((d.kh, d.kw)))) {
            Some(t) => t,
            None if self.force.is_some() => {
                return Err(shape_err!(
                    "conv2d: kernel '{}' does not fit a {}x{} kernel",
                    self.force.unwrap_or_default(),
                    d.kh,
                    d.kw
                ));
            }
            None => choose_v4_tile(og, d.o, n_groups, d.n, (d.kh, d.kw)),
        };
        // Depthwise-like tiles (one channel per invocation) do little work per lane: wider workgroups amortise their
        // start-up.
        let wgx = if rows == 1 { 32 } else { CONV_V4_WGX };
        v.push(
            Dispatch::new("conv", entry)
                .constant("WGX", wgx as f64)
                .uniforms(params)
                .read(Slot::Scratch(0))
                .read(Slot::In(1))
                .read(bias)
                .write(Slot::Out(0))
                .groups([n_groups.div_ceil(cols * wgx) as u32, d.o.div_ceil(rows) as u32, u32_of(d.n, "batch")?]),
        );
        Ok(v)
    }
}

// ------------------------------------------------------ weight gradient --

/// The gradient of a conv2d's weight: dW[o, c, ky, kx] = sum over images and
/// output pixels of dy[n, o, oy, ox] x_pad[n, g(o) cg + c, oy sy + ky dy, ox sx + kx dx].
/// Inputs (x, dy); output [O, C / groups, kh, kw]. Deterministic: every
/// output element sums its pixels in a fixed order in one invocation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conv2dWeightGrad {
    pub geom: ConvGeom,
    pub kernel: [usize; 2],
    /// Also output the bias gradient (dy summed over N, H, W), from the same
    /// pass over dy where the direct kernel runs.
    pub bias: bool,
    /// None: choose the kernel; Some(entry): run that one (samples test every kernel).
    pub force: Option<&'static str>,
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
const WGRAD_WGX: usize = 8;

fn choose_wgrad_tile(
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

impl Conv2dWeightGrad {
    fn dims(&self, inputs: &[TensorInfo]) -> Result<ConvDims> {
        expect_inputs("conv2d_weight_grad", inputs, 2, 2)?;
        let (x, dy) = (&inputs[0], &inputs[1]);
        if x.dtype != DType::F32 || dy.dtype != DType::F32 || x.shape.rank() != 4 || dy.shape.rank() != 4 {
            return Err(shape_err!("conv2d_weight_grad: x and dy must be f32 NCHW, got {x} and {dy}"));
        }
        let (xd, yd) = (x.shape.dims(), dy.shape.dims());
        let o = yd[1];
        let c = xd[1];
        let g = self.geom.groups;
        if c % g != 0 || o % g != 0 || xd[0] != yd[0] {
            return Err(shape_err!(
                "conv2d_weight_grad: x {} and dy {} do not match with groups = {g}",
                x.shape,
                dy.shape
            ));
        }
        let fwd = Conv2d { geom: self.geom, force: None };
        let w = TensorInfo::new(DType::F32, [o, c / g, self.kernel[0], self.kernel[1]]);
        let d = fwd.dims(&[x.clone(), w])?;
        if [d.n, d.o, d.ho, d.wo] != [yd[0], yd[1], yd[2], yd[3]] {
            return Err(shape_err!(
                "conv2d_weight_grad: dy is {} but the convolution of x {} gives [{}, {}, {}, {}]",
                dy.shape,
                x.shape,
                d.n,
                d.o,
                d.ho,
                d.wo
            ));
        }
        Ok(d)
    }

    /// Elements of the column-padded copy of dy.
    fn dy_elems(d: &ConvDims) -> usize {
        d.n * d.o * d.ho * d.pitch()
    }

    /// The direct weight-gradient kernel, when it takes this convolution (see `Conv2d::direct`).
    fn direct(&self, d: &ConvDims) -> Option<Direct> {
        direct_of(self.force, &self.geom, d)
    }

    fn vec4_path(&self, d: &ConvDims) -> bool {
        match self.force {
            Some(entry) => !entry.starts_with("conv2d_wgrad_s_"),
            None => d.vec4_path(&self.geom) && Self::dy_elems(d) * 4 <= MIN_BINDING_BYTES && d.n * d.o <= 65535,
        }
    }
}

impl Conv2dWeightGrad {
    /// A pointwise convolution (1x1, stride 1, no padding, one group) with
    /// pixels: its weight gradient is a matmul, chosen here rather than in a
    /// plan lowering so that every plan of a graph gives the same bits.
    fn pointwise(&self, d: &ConvDims) -> bool {
        let g = self.geom;
        self.force.is_none()
            && self.kernel == [1, 1]
            && g.stride == [1, 1]
            && g.padding == [0, 0]
            && g.dilation == [1, 1]
            && g.groups == 1
            && d.n * d.h * d.w > 0
    }

    /// The matmul: dy [N, O, P] x x [N, C, P]^T -> [N, O, C] (summed over N after).
    fn pointwise_matmul(d: &ConvDims) -> (super::matmul::Matmul, [TensorInfo; 2], TensorInfo) {
        let pixels = d.h * d.w;
        let a = TensorInfo::new(DType::F32, [d.n, d.o, pixels]);
        let b = TensorInfo::new(DType::F32, [d.n, d.c, pixels]);
        (
            super::matmul::Matmul { transpose_a: false, transpose_b: true, plain: false },
            [a, b],
            TensorInfo::new(DType::F32, [d.n, d.o, d.c]),
        )
    }

    /// The tiled matmul's dispatches (the direct kernel gave every output
    /// element a serial loop over all N P pixels: MV6D's 640 x 256 gradient
    /// over 3072 points took 600 ms, the whole training step 3.24 -> 1.28 s),
    /// then the sum over images and the bias gradient.
    fn encode_pointwise(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
        let (mm, ab, out) = Self::pointwise_matmul(&d);
        let inner_scratch = mm.scratch(&ab, std::slice::from_ref(&out)).len();
        let product = if d.n > 1 { Slot::Scratch(inner_scratch) } else { Slot::Out(0) };
        // The matmul's a is dy (our input 1), its b is x (our input 0).
        let remap = |s: Slot| match s {
            Slot::In(0) => Slot::In(1),
            Slot::In(1) => Slot::In(0),
            Slot::Out(0) => product,
            other => other,
        };
        let inner = EncodeCtx { inputs: &ab, outputs: std::slice::from_ref(&out), caps: cx.caps };
        let mut v: Vec<Dispatch> = mm
            .encode(&inner)?
            .into_iter()
            .map(|mut dispatch| {
                for b in &mut dispatch.bindings {
                    b.slot = remap(b.slot);
                }
                dispatch
            })
            .collect();
        let sum_into = |x: TensorInfo,
                        to: [usize; 3],
                        out_shape: Vec<usize>,
                        src: Slot,
                        dst: Slot,
                        v: &mut Vec<Dispatch>|
         -> Result<()> {
            let sum = super::reduce::SumTo {
                shape: crate::tensor::Shape::new(to),
                out: crate::tensor::Shape::new(out_shape.clone()),
            };
            let ins = [x];
            let outs = [TensorInfo::new(DType::F32, out_shape)];
            for mut dispatch in sum.encode(&EncodeCtx { inputs: &ins, outputs: &outs, caps: cx.caps })? {
                for b in &mut dispatch.bindings {
                    b.slot = match b.slot {
                        Slot::In(0) => src,
                        Slot::Out(0) => dst,
                        other => other,
                    };
                }
                v.push(dispatch);
            }
            Ok(())
        };
        if d.n > 1 {
            sum_into(out.clone(), [1, d.o, d.c], vec![d.o, d.c, 1, 1], product, Slot::Out(0), &mut v)?;
        }
        if self.bias {
            sum_into(cx.inputs[1].clone(), [d.o, 1, 1], vec![d.o], Slot::In(1), Slot::Out(1), &mut v)?;
        }
        Ok(v)
    }

    /// dW by the shifted-copy (vec4) or the scalar kernels.
    fn encode_weights(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
        let g = self.geom;
        let (cg, og) = (d.c / g.groups, d.o / g.groups);
        let k_total = cg * d.kh * d.kw;
        let hp = d.h + 2 * g.padding[0];
        let mut v = Vec::new();
        if d.n * d.ho * d.wo == 0 {
            // No pixels: the gradient is zero (zero_fill reads no uniforms).
            v.push(Dispatch::new("conv", "zero_fill").write(Slot::Out(0)).groups([
                (d.o * k_total).div_ceil(64) as u32,
                1,
                1,
            ]));
            return Ok(v);
        }
        if self.vec4_path(&d) {
            let pitch = d.pitch();
            let planes = d.n * d.c;
            let copy = |src: Slot,
                        dst: Slot,
                        h: usize,
                        w: usize,
                        rows: usize,
                        pad: [usize; 2],
                        sx: usize,
                        dx: usize,
                        kw: usize,
                        planes: usize| {
                let p = ConvShiftParams {
                    h: h as u32,
                    w: w as u32,
                    h_p: rows as u32,
                    pitch: pitch as u32,
                    pad_y: pad[0] as u32,
                    pad_x: pad[1] as u32,
                    stride_x: sx as u32,
                    dil_x: dx as u32,
                    planes: planes as u32,
                    total: 0,
                    _p1: 0,
                    _p2: 0,
                };
                Dispatch::new("conv", "shift_copy").uniforms(p).read(src).write(dst).groups([
                    (pitch / 4).div_ceil(8) as u32,
                    rows.div_ceil(8) as u32,
                    (kw * planes) as u32,
                ])
            };
            v.push(copy(
                Slot::In(0),
                Slot::Scratch(0),
                d.h,
                d.w,
                hp,
                g.padding,
                g.stride[1],
                g.dilation[1],
                d.kw,
                planes,
            ));
            // dy with its rows padded to whole vec4s (a shifted copy with one tap, no shift).
            v.push(copy(Slot::In(1), Slot::Scratch(1), d.ho, d.wo, d.ho, [0, 0], 1, 0, 1, d.n * d.o));
            let pitch4 = pitch / 4;
            let params = ConvGradParams {
                c_in: d.c as u32,
                h_p: hp as u32,
                pitch4: pitch4 as u32,
                c_out: d.o as u32,
                h_out: d.ho as u32,
                kh: d.kh as u32,
                kw: d.kw as u32,
                stride_y: g.stride[0] as u32,
                dil_y: g.dilation[0] as u32,
                cin_per_group: cg as u32,
                cout_per_group: og as u32,
                k_total: u32_of(k_total, "weight elements")?,
                batch: d.n as u32,
                copy_stride4: u32_of(planes * hp * pitch4, "copy size")?,
                _p0: 0,
                _p1: 0,
            };
            let (rows, cols, entry) = match self.force {
                Some(f) => WGRAD_TILES
                    .iter()
                    .copied()
                    .find(|t| t.2 == f)
                    .ok_or_else(|| shape_err!("conv2d_weight_grad: unknown kernel {f}"))?,
                None => choose_wgrad_tile(&WGRAD_TILES, og, d.o, k_total),
            };
            v.push(
                Dispatch::new("conv", entry)
                    .constant("WGX", WGRAD_WGX as f64)
                    .uniforms(params)
                    .read(Slot::Scratch(0))
                    .read(Slot::Scratch(1))
                    .write(Slot::Out(0))
                    .groups([k_total.div_ceil(cols * WGRAD_WGX) as u32, d.o.div_ceil(rows) as u32, 1]),
            );
            return Ok(v);
        }
        // Scalar path: pad x, read dy directly.
        let wp = d.w + 2 * g.padding[1];
        let planes = d.n * d.c;
        if planes > cx.caps.max_workgroups_per_dim as usize {
            return Err(shape_err!("conv2d_weight_grad: {planes} images x channels exceed the dispatch grid"));
        }
        u32_of(planes * hp * wp, "padded elements")?;
        let pp = ConvPadParams {
            h: d.h as u32,
            w: d.w as u32,
            h_p: hp as u32,
            w_p: wp as u32,
            pad_y: g.padding[0] as u32,
            pad_x: g.padding[1] as u32,
            _p0: 0,
            _p1: 0,
        };
        v.push(Dispatch::new("conv", "pad2d").uniforms(pp).read(Slot::In(0)).write(Slot::Scratch(0)).groups([
            wp.div_ceil(8) as u32,
            hp.div_ceil(8) as u32,
            planes as u32,
        ]));
        let params = ConvGradScalarParams {
            c_in: d.c as u32,
            h_p: hp as u32,
            w_p: wp as u32,
            c_out: d.o as u32,
            h_out: d.ho as u32,
            w_out: d.wo as u32,
            kh: d.kh as u32,
            kw: d.kw as u32,
            stride_y: g.stride[0] as u32,
            stride_x: g.stride[1] as u32,
            dil_y: g.dilation[0] as u32,
            dil_x: g.dilation[1] as u32,
            cin_per_group: cg as u32,
            cout_per_group: og as u32,
            k_total: u32_of(k_total, "weight elements")?,
            batch: d.n as u32,
        };
        let (rows, cols, entry) = match self.force {
            Some(f) => WGRAD_S_TILES
                .iter()
                .copied()
                .find(|t| t.2 == f)
                .ok_or_else(|| shape_err!("conv2d_weight_grad: unknown kernel {f}"))?,
            None => choose_wgrad_tile(&WGRAD_S_TILES, og, d.o, k_total),
        };
        v.push(
            Dispatch::new("conv", entry)
                .constant("WGX", WGRAD_WGX as f64)
                .uniforms(params)
                .read(Slot::Scratch(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups([k_total.div_ceil(cols * WGRAD_WGX) as u32, d.o.div_ceil(rows) as u32, 1]),
        );
        Ok(v)
    }
}

impl Op for Conv2dWeightGrad {
    fn name(&self) -> &'static str {
        "conv2d_weight_grad"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let d = self.dims(inputs)?;
        let mut out = vec![TensorInfo::new(DType::F32, [d.o, d.c / self.geom.groups, d.kh, d.kw])];
        if self.bias {
            out.push(TensorInfo::new(DType::F32, [d.o]));
        }
        Ok(out)
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let Ok(d) = self.dims(inputs) else { return Vec::new() };
        let g = self.geom;
        if self.pointwise(&d) {
            let (mm, ab, out) = Self::pointwise_matmul(&d);
            let mut v = mm.scratch(&ab, std::slice::from_ref(&out));
            if d.n > 1 {
                v.push(out);
            }
            return v;
        }
        if let Some(direct) = self.direct(&d) {
            // The chunks' partial sums (when the pixels are split).
            return vec![TensorInfo::new(DType::F32, [conv_direct::wgrad_scratch(&direct, self.bias).max(1)])];
        }
        if self.vec4_path(&d) {
            vec![TensorInfo::new(DType::F32, [d.shifted_elems(&g)]), TensorInfo::new(DType::F32, [Self::dy_elems(&d)])]
        } else {
            vec![TensorInfo::new(DType::F32, [d.n * d.c * (d.h + 2 * g.padding[0]) * (d.w + 2 * g.padding[1])])]
        }
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let d = self.dims(&infos)?;
        let (x, dy) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let g = &self.geom;
        let (cg, og) = (d.c / g.groups, d.o / g.groups);
        let mut dw = vec![0f32; d.o * cg * d.kh * d.kw];
        for o in 0..d.o {
            let grp = o / og;
            for ci in 0..cg {
                for ky in 0..d.kh {
                    for kx in 0..d.kw {
                        let mut acc = 0f64;
                        for n in 0..d.n {
                            for oy in 0..d.ho {
                                let iy = (oy * g.stride[0] + ky * g.dilation[0]) as isize - g.padding[0] as isize;
                                if iy < 0 || iy >= d.h as isize {
                                    continue;
                                }
                                for ox in 0..d.wo {
                                    let ix = (ox * g.stride[1] + kx * g.dilation[1]) as isize - g.padding[1] as isize;
                                    if ix < 0 || ix >= d.w as isize {
                                        continue;
                                    }
                                    let xv =
                                        x[((n * d.c + grp * cg + ci) * d.h + iy as usize) * d.w + ix as usize] as f64;
                                    acc += xv * dy[((n * d.o + o) * d.ho + oy) * d.wo + ox] as f64;
                                }
                            }
                        }
                        dw[((o * cg + ci) * d.kh + ky) * d.kw + kx] = acc as f32;
                    }
                }
            }
        }
        let mut out = vec![Tensor::from_f32([d.o, cg, d.kh, d.kw], dw)?];
        if self.bias {
            let hw = d.ho * d.wo;
            let db = (0..d.o)
                .map(|o| {
                    (0..d.n).flat_map(|n| dy[(n * d.o + o) * hw..][..hw].iter()).map(|&v| v as f64).sum::<f64>() as f32
                })
                .collect();
            out.push(Tensor::from_f32([d.o], db)?);
        }
        Ok(out)
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims(cx.inputs)?;
        if self.pointwise(&d) {
            return self.encode_pointwise(cx, d);
        }
        if d.n * d.ho * d.wo > 0
            && let Some(direct) = self.direct(&d)
        {
            return conv_direct::encode_wgrad(
                &direct,
                Slot::In(0),
                Slot::In(1),
                Slot::Out(0),
                self.bias.then_some(Slot::Out(1)),
                Slot::Scratch(0),
                caps_for(self.force, cx.caps),
            );
        }
        let mut v = self.encode_weights(cx, d)?;
        if self.bias {
            // The other kernels leave the bias gradient to one sum_to pass over dy.
            let sum = super::reduce::SumTo {
                shape: crate::tensor::Shape::new([d.o, 1, 1]),
                out: crate::tensor::Shape::new([d.o]),
            };
            let dy = std::slice::from_ref(&cx.inputs[1]);
            let db = std::slice::from_ref(&cx.outputs[1]);
            for mut dispatch in sum.encode(&EncodeCtx { inputs: dy, outputs: db, caps: cx.caps })? {
                for b in &mut dispatch.bindings {
                    b.slot = match b.slot {
                        Slot::In(0) => Slot::In(1),
                        Slot::Out(0) => Slot::Out(1),
                        other => other,
                    };
                }
                v.push(dispatch);
            }
        }
        Ok(v)
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        self.dims(inputs)
            .map_or(0.0, |d| 2.0 * (d.n * d.o * d.ho * d.wo * (d.c / self.geom.groups) * d.kh * d.kw) as f64)
    }
}

// ------------------------------------------------------- conv_transpose2d --

/// torch.nn.functional.conv_transpose2d: x [N, Cin, H, W], weight
/// [Cin, Cout / groups, kh, kw], bias [Cout] optional; output height
/// (H - 1) s - 2 p + d (kh - 1) + output_padding + 1. Computed as a conv2d
/// (the fast kernels above) of the zero-inserted input with the flipped,
/// transposed weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConvTranspose2d {
    pub geom: ConvGeom,
    pub output_padding: [usize; 2],
}

/// The shapes of one conv_transpose2d and of the conv2d that computes it.
struct TransposeDims {
    n: usize,
    cin: usize,
    h: usize,
    w: usize,
    cout: usize,
    kh: usize,
    kw: usize,
    ho: usize,
    wo: usize,
    /// Zero-inserted input height and width, and the offsets of its first pixel.
    hz: usize,
    wz: usize,
    off: [i64; 2],
}

impl ConvTranspose2d {
    fn dims(&self, inputs: &[TensorInfo]) -> Result<TransposeDims> {
        expect_inputs("conv_transpose2d", inputs, 2, 3)?;
        self.geom.check("conv_transpose2d")?;
        let (x, wt) = (&inputs[0], &inputs[1]);
        if x.dtype != DType::F32 || wt.dtype != DType::F32 || x.shape.rank() != 4 || wt.shape.rank() != 4 {
            return Err(shape_err!(
                "conv_transpose2d: x must be f32 [N, Cin, H, W] and weight f32 [Cin, Cout/groups, kh, kw], got {x} and \
                    {wt}"
            ));
        }
        let [n, cin, h, w] = [x.shape.dims()[0], x.shape.dims()[1], x.shape.dims()[2], x.shape.dims()[3]];
        let [wc, cog, kh, kw] = [wt.shape.dims()[0], wt.shape.dims()[1], wt.shape.dims()[2], wt.shape.dims()[3]];
        let gr = self.geom.groups;
        if wc != cin || cin % gr != 0 || kh == 0 || kw == 0 {
            return Err(shape_err!(
                "conv_transpose2d: weight {} must be [Cin = {cin}, Cout/groups, kh, kw] with Cin divisible by groups = \
                    {gr}",
                wt.shape
            ));
        }
        let cout = cog * gr;
        if let Some(b) = inputs.get(2)
            && (b.dtype != DType::F32 || b.shape.dims() != [cout])
        {
            return Err(shape_err!("conv_transpose2d: bias is {b}, expected f32[{cout}]"));
        }
        let g = &self.geom;
        for a in 0..2 {
            if self.output_padding[a] >= g.stride[a].max(g.dilation[a]) {
                return Err(shape_err!(
                    "conv_transpose2d: output_padding {:?} must be smaller than stride or dilation",
                    self.output_padding
                ));
            }
        }
        let out = |a: usize, len: usize, k: usize| -> Option<usize> {
            let v = (len as i64 - 1) * g.stride[a] as i64 - 2 * g.padding[a] as i64
                + (g.dilation[a] * (k - 1)) as i64
                + self.output_padding[a] as i64
                + 1;
            (v > 0 && len > 0).then_some(v as usize)
        };
        let (ho, wo) = match (out(0, h, kh), out(1, w, kw)) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                return Err(shape_err!(
                    "conv_transpose2d: x {} with weight {} and {g:?} gives an empty output",
                    x.shape,
                    wt.shape
                ));
            }
        };
        let off = [
            (g.dilation[0] * (kh - 1)) as i64 - g.padding[0] as i64,
            (g.dilation[1] * (kw - 1)) as i64 - g.padding[1] as i64,
        ];
        Ok(TransposeDims {
            n,
            cin,
            h,
            w,
            cout,
            kh,
            kw,
            ho,
            wo,
            hz: ho + g.dilation[0] * (kh - 1),
            wz: wo + g.dilation[1] * (kw - 1),
            off,
        })
    }

    /// Kernel equal to stride, no padding or dilation, one group: every output
    /// pixel takes exactly one tap, so the transposed convolution is a matmul
    /// W^T [Cout kh kw, Cin] @ x [Cin, H W] followed by a pixel shuffle
    /// (PillarFlowNet's 2x2 stride-2 upsampling; 6x faster than zero insertion).
    fn is_shuffle(&self, d: &TransposeDims) -> bool {
        let g = &self.geom;
        g.stride == [d.kh, d.kw]
            && g.padding == [0, 0]
            && g.dilation == [1, 1]
            && g.groups == 1
            && self.output_padding == [0, 0]
    }

    /// The direct upsampling kernel for kernel = stride > 1 (1x1 kernels stay a
    /// plain matmul, which already writes the output's layout).
    fn upsample(&self, d: &TransposeDims) -> Option<conv_direct::Upsample> {
        if !self.is_shuffle(d) || d.kh != d.kw || d.kh < 2 {
            return None;
        }
        let up = conv_direct::Upsample { n: d.n, c_in: d.cin, h: d.h, w: d.w, c_out: d.cout, k: d.kh };
        up.supported().then_some(up)
    }

    /// The pixel shuffle of a 1x1 kernel without bias moves nothing.
    fn shuffle_is_identity(d: &TransposeDims, bias: bool) -> bool {
        d.kh * d.kw == 1 && !bias
    }

    /// The matmul of the pixel-shuffle path and the infos it sees: W^T [Cout kh kw, Cin] @ x [N, Cin, H W].
    fn shuffle_matmul(d: &TransposeDims) -> (super::matmul::Matmul, [TensorInfo; 2], TensorInfo) {
        let (kk, hw) = (d.kh * d.kw, d.h * d.w);
        let a = TensorInfo::new(DType::F32, [d.cin, d.cout * kk]);
        let b = TensorInfo::new(DType::F32, [d.n, d.cin, hw]);
        (
            super::matmul::Matmul { transpose_a: true, transpose_b: false, plain: false },
            [a, b],
            TensorInfo::new(DType::F32, [d.n, d.cout * kk, hw]),
        )
    }

    fn encode_shuffle(&self, cx: &EncodeCtx, d: &TransposeDims) -> Result<Vec<Dispatch>> {
        let (mm, ab, y) = Self::shuffle_matmul(d);
        let mut v = Vec::new();
        let inner = EncodeCtx { inputs: &ab, outputs: std::slice::from_ref(&y), caps: cx.caps };
        // A 1x1 kernel without bias: the product is already the output's layout.
        let direct = Self::shuffle_is_identity(d, cx.inputs.len() == 3);
        // The matmul's scratch follows the product's (see `scratch`).
        let own = usize::from(!direct);
        for mut dispatch in mm.encode(&inner)? {
            for bd in &mut dispatch.bindings {
                bd.slot = match bd.slot {
                    Slot::In(0) => Slot::In(1),
                    Slot::In(1) => Slot::In(0),
                    Slot::Out(0) if !direct => Slot::Scratch(0),
                    Slot::Scratch(i) => Slot::Scratch(own + i),
                    other => other,
                };
            }
            v.push(dispatch);
        }
        if direct {
            return Ok(v);
        }
        // [N, Cout, kh, kw, H, W] -> [N, Cout, H, kh, W, kw] (the output's layout), with the bias added.
        let nc = d.n * d.cout;
        if nc > cx.caps.max_workgroups_per_dim as usize {
            return Err(shape_err!("conv_transpose2d: {nc} images x channels exceed the dispatch grid"));
        }
        let has_bias = cx.inputs.len() == 3;
        let p = ConvShuffleParams {
            h: d.h as u32,
            w: d.w as u32,
            kh: d.kh as u32,
            kw: d.kw as u32,
            c_out: d.cout as u32,
            has_bias: has_bias as u32,
            _p0: 0,
            _p1: 0,
        };
        // Without a bias, the binding is the weight (any buffer; the kernel does not read it).
        let bias = if has_bias { Slot::In(2) } else { Slot::In(1) };
        v.push(
            Dispatch::new("conv", "pixel_shuffle")
                .uniforms(p)
                .read(Slot::Scratch(0))
                .read(bias)
                .write(Slot::Out(0))
                .groups([d.wo.div_ceil(8) as u32, d.ho.div_ceil(8) as u32, nc as u32]),
        );
        Ok(v)
    }

    /// The direct kernel for a stride-1 transposed convolution (no zero
    /// insertion, no flipped copy of the weight).
    fn direct(&self, d: &TransposeDims) -> Option<Direct> {
        let g = &self.geom;
        if g.dilation != [1, 1] {
            return None;
        }
        let direct =
            Direct::transposed(d.n, d.cin, d.h, d.w, d.cout, d.kh, d.kw, d.ho, d.wo, g.stride, g.padding, g.groups)?;
        direct.supported().then_some(direct)
    }

    /// The conv2d over the zero-inserted input, and the infos it sees.
    fn inner(&self, d: &TransposeDims, with_bias: bool) -> (Conv2d, Vec<TensorInfo>) {
        let conv = Conv2d {
            geom: ConvGeom { stride: [1, 1], padding: [0, 0], dilation: self.geom.dilation, groups: self.geom.groups },
            force: None,
        };
        let mut infos = vec![
            TensorInfo::new(DType::F32, [d.n, d.cin, d.hz, d.wz]),
            TensorInfo::new(DType::F32, [d.cout, d.cin / self.geom.groups, d.kh, d.kw]),
        ];
        if with_bias {
            infos.push(TensorInfo::new(DType::F32, [d.cout]));
        }
        (conv, infos)
    }
}

impl Op for ConvTranspose2d {
    fn name(&self) -> &'static str {
        "conv_transpose2d"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let d = self.dims(inputs)?;
        Ok(vec![TensorInfo::new(DType::F32, [d.n, d.cout, d.ho, d.wo])])
    }
    /// Scratch 0: the zero-inserted input; 1: the flipped weight; then the inner conv2d's.
    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let Ok(d) = self.dims(inputs) else { return Vec::new() };
        if self.upsample(&d).is_some() {
            return Vec::new();
        }
        if self.is_shuffle(&d) {
            // The product before the pixel shuffle (unless it already is the output), then the matmul's own.
            let (mm, ab, y) = Self::shuffle_matmul(&d);
            let mut v = if Self::shuffle_is_identity(&d, inputs.len() == 3) { Vec::new() } else { vec![y.clone()] };
            v.extend(mm.scratch(&ab, std::slice::from_ref(&y)));
            return v;
        }
        if self.direct(&d).is_some() {
            return Vec::new();
        }
        let (conv, infos) = self.inner(&d, inputs.len() == 3);
        let mut v = vec![infos[0].clone(), infos[1].clone()];
        v.extend(conv.scratch(&infos, outputs));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let d = self.dims(&infos)?;
        let (x, wt) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let g = &self.geom;
        let (cing, coutg) = (d.cin / g.groups, d.cout / g.groups);
        let mut out = vec![0f64; d.n * d.cout * d.ho * d.wo];
        for n in 0..d.n {
            for ci in 0..d.cin {
                let grp = ci / cing;
                for iy in 0..d.h {
                    for ix in 0..d.w {
                        let xv = x[((n * d.cin + ci) * d.h + iy) * d.w + ix] as f64;
                        for col in 0..coutg {
                            let co = grp * coutg + col;
                            for ky in 0..d.kh {
                                let y = (iy * g.stride[0] + ky * g.dilation[0]) as isize - g.padding[0] as isize;
                                if y < 0 || y >= d.ho as isize {
                                    continue;
                                }
                                for kx in 0..d.kw {
                                    let xo = (ix * g.stride[1] + kx * g.dilation[1]) as isize - g.padding[1] as isize;
                                    if xo < 0 || xo >= d.wo as isize {
                                        continue;
                                    }
                                    let wv = wt[((ci * coutg + col) * d.kh + ky) * d.kw + kx] as f64;
                                    out[((n * d.cout + co) * d.ho + y as usize) * d.wo + xo as usize] += xv * wv;
                                }
                            }
                        }
                    }
                }
            }
        }
        if let Some(b) = inputs.get(2) {
            let b = b.as_f32()?;
            for (i, v) in out.iter_mut().enumerate() {
                *v += b[(i / (d.ho * d.wo)) % d.cout] as f64;
            }
        }
        Ok(vec![Tensor::from_f32([d.n, d.cout, d.ho, d.wo], out.into_iter().map(|v| v as f32).collect())?])
    }
    /// The direct and upsampling kernels apply an epilogue as they store.
    fn takes_epilogue(&self, inputs: &[TensorInfo]) -> bool {
        self.dims(inputs)
            .is_ok_and(|d| self.upsample(&d).is_some() || (!self.is_shuffle(&d) && self.direct(&d).is_some()))
    }
    fn encode_with_epilogue(&self, cx: &EncodeCtx, epilogue: &super::fused::Epilogue) -> Result<Vec<Dispatch>> {
        let d = self.dims(cx.inputs)?;
        let bias = (cx.inputs.len() == 3).then_some(Slot::In(2));
        if let Some(up) = self.upsample(&d) {
            return conv_direct::encode_upsample(
                &up,
                Slot::In(0),
                Slot::In(1),
                bias,
                Slot::Out(0),
                cx.caps,
                Some(epilogue),
            );
        }
        match self.direct(&d).filter(|_| !self.is_shuffle(&d)) {
            Some(direct) => conv_direct::encode_forward(
                &direct,
                Slot::In(0),
                Slot::In(1),
                bias,
                Slot::Out(0),
                cx.caps,
                Some(epilogue),
            ),
            None => Err(shape_err!("conv_transpose2d: no direct kernel for these shapes, so no epilogue")),
        }
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims(cx.inputs)?;
        if let Some(up) = self.upsample(&d) {
            let bias = (cx.inputs.len() == 3).then_some(Slot::In(2));
            return conv_direct::encode_upsample(&up, Slot::In(0), Slot::In(1), bias, Slot::Out(0), cx.caps, None);
        }
        if self.is_shuffle(&d) {
            return self.encode_shuffle(cx, &d);
        }
        if let Some(direct) = self.direct(&d) {
            let bias = (cx.inputs.len() == 3).then_some(Slot::In(2));
            return conv_direct::encode_forward(&direct, Slot::In(0), Slot::In(1), bias, Slot::Out(0), cx.caps, None);
        }
        let g = self.geom;
        let planes = d.n * d.cin;
        if planes > cx.caps.max_workgroups_per_dim as usize {
            return Err(shape_err!("conv_transpose2d: {planes} images x channels exceed the dispatch grid"));
        }
        u32_of(planes * d.hz * d.wz, "zero-inserted input elements")?;
        // yo + bias is never negative: bias = stride B - offset, B = ceil(max(offset, 0) / stride).
        let (base_y, base_x) =
            ((d.off[0].max(0) as usize).div_ceil(g.stride[0]), (d.off[1].max(0) as usize).div_ceil(g.stride[1]));
        let (bias_y, bias_x) = ((g.stride[0] * base_y) as i64 - d.off[0], (g.stride[1] * base_x) as i64 - d.off[1]);
        let zp = ConvDilateParams {
            h: d.h as u32,
            w: d.w as u32,
            h_z: d.hz as u32,
            w_z: d.wz as u32,
            bias_y: bias_y as u32,
            bias_x: bias_x as u32,
            base_y: base_y as u32,
            base_x: base_x as u32,
        };
        let mut v = vec![
            Dispatch::new("conv", "zero_insert")
                .uniforms(zp)
                .constant("ZSY", g.stride[0] as f64)
                .constant("ZSX", g.stride[1] as f64)
                .read(Slot::In(0))
                .write(Slot::Scratch(0))
                .groups([d.wz.div_ceil(8) as u32, d.hz.div_ceil(8) as u32, planes as u32]),
        ];
        let taps = d.kh * d.kw;
        let nw = d.cout * (d.cin / g.groups) * taps;
        let fp = ConvFlipParams {
            c_in: d.cin as u32,
            cout_per_group: (d.cout / g.groups) as u32,
            cin_per_group: (d.cin / g.groups) as u32,
            taps: taps as u32,
            n: u32_of(nw, "weight elements")?,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        };
        v.push(
            Dispatch::new("conv", "flip_weights")
                .uniforms(fp)
                .read(Slot::In(1))
                .write(Slot::Scratch(1))
                .groups(cx.grid(nw, 256)),
        );
        let (conv, infos) = self.inner(&d, cx.inputs.len() == 3);
        let inner_cx = EncodeCtx { inputs: &infos, outputs: cx.outputs, caps: cx.caps };
        // The inner conv2d reads the zero-inserted input and flipped weight from our scratch.
        let remap = |s: Slot| match s {
            Slot::In(0) => Slot::Scratch(0),
            Slot::In(1) => Slot::Scratch(1),
            Slot::Scratch(i) => Slot::Scratch(2 + i),
            other => other,
        };
        for mut dispatch in conv.encode(&inner_cx)? {
            for b in &mut dispatch.bindings {
                b.slot = remap(b.slot);
            }
            v.push(dispatch);
        }
        Ok(v)
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        self.dims(inputs)
            .map_or(0.0, |d| 2.0 * (d.n * d.cin * d.h * d.w * (d.cout / self.geom.groups) * d.kh * d.kw) as f64)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None; inputs.len()]) };
        let (x, w) = (inputs[0], inputs[1]);
        let ks = g.shape(w).dims().to_vec();
        // The transposed convolution's adjoint is the convolution with the same weight.
        let dx = g.conv2d(dy, w, None, self.geom)?;
        let dw = g.apply1(
            Arc::new(Conv2dWeightGrad { geom: self.geom, kernel: [ks[2], ks[3]], bias: false, force: None }),
            &[dy, x],
        )?;
        let mut out = vec![Some(dx), Some(dw)];
        if inputs.len() == 3 {
            out.push(Some(channel_sum(g, dy)?));
        }
        Ok(out)
    }
}

/// The sum of an NCHW tensor over N, H and W: a bias gradient.
fn channel_sum(g: &mut Graph, dy: ValueId) -> Result<ValueId> {
    let s = g.shape(dy).dims().to_vec();
    // [C, 1, 1] (which NumPy aligns with C, H, W), then a view as [C].
    let per_channel = crate::tensor::Shape::new([s[1], 1, 1]);
    if super::reduce::SumTo::fits(g.shape(dy), &per_channel) {
        let op = super::reduce::SumTo { shape: per_channel, out: crate::tensor::Shape::new([s[1]]) };
        return g.apply1(Arc::new(op), &[dy]);
    }
    let flat = g.reshape(dy, &[s[0] as i64, s[1] as i64, (s[2] * s[3]) as i64])?;
    let per_image = g.sum(flat, 2, false)?;
    g.sum(per_image, 0, false)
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

/// (x shape, weight shape, geometry, bias) cases shared by the conv samples.
pub fn conv_cases() -> Vec<([usize; 4], [usize; 4], ConvGeom, bool)> {
    let g = |s: usize, p: usize, d: usize, groups: usize| ConvGeom {
        stride: [s, s],
        padding: [p, p],
        dilation: [d, d],
        groups,
    };
    vec![
        ([1, 1, 5, 5], [1, 1, 3, 3], g(1, 0, 1, 1), false),
        ([1, 3, 7, 9], [4, 3, 3, 3], g(1, 1, 1, 1), true),
        ([2, 4, 11, 6], [8, 4, 3, 3], g(2, 1, 1, 1), true),
        ([1, 6, 9, 9], [6, 2, 3, 3], g(1, 2, 2, 3), true),
        ([2, 8, 8, 7], [8, 1, 5, 5], g(1, 2, 1, 8), false),
        ([1, 16, 13, 17], [32, 16, 1, 1], g(1, 0, 1, 1), true),
        ([1, 5, 10, 10], [7, 5, 2, 3], ConvGeom { stride: [2, 1], padding: [1, 0], dilation: [1, 2], groups: 1 }, true),
        ([3, 2, 4, 4], [2, 2, 4, 4], g(1, 0, 1, 1), true),
        ([1, 64, 20, 18], [64, 64, 3, 3], g(1, 1, 1, 1), true),
        ([1, 32, 9, 9], [16, 32, 3, 3], g(1, 1, 1, 1), false),
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    for (k, (xs, ws, geom, bias)) in conv_cases().into_iter().enumerate() {
        let mut inputs = vec![normal(xs, 800 + k as u64), normal(ws, 810 + k as u64)];
        if bias {
            inputs.push(normal([ws[0]], 820 + k as u64));
        }
        let taps = (ws[1] * ws[2] * ws[3]) as f64;
        // Each case on the automatic choice and on both general kernels.
        for force in [None, Some("conv2d_r1c4"), Some("conv2d_v4_r1c4")] {
            v.push(Sample {
                name: format!("conv2d x{xs:?} w{ws:?} {geom:?} bias={bias} kernel={}", force.unwrap_or("auto")),
                op: Arc::new(Conv2d { geom, force }),
                inputs: inputs.clone(),
                tol: Tol::new(2e-6 * taps.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    for (k, (xs, ws, geom, _)) in conv_cases().into_iter().enumerate() {
        // The weight gradient of each conv case (x, dy of the conv's output shape).
        let d = Conv2d { geom, force: None }
            .infer(&[TensorInfo::new(DType::F32, xs), TensorInfo::new(DType::F32, ws)])
            .expect("valid case")
            .remove(0);
        let pixels = (d.shape.dims()[0] * d.shape.dims()[2] * d.shape.dims()[3]) as f64;
        for force in [None, Some("conv2d_wgrad_s_r1c1")] {
            let op = Conv2dWeightGrad { geom, kernel: [ws[2], ws[3]], bias: k % 2 == 1, force };
            v.push(Sample {
                name: format!("conv2d_weight_grad x{xs:?} w{ws:?} {geom:?} kernel={}", force.unwrap_or("auto")),
                op: Arc::new(op),
                inputs: vec![normal(xs, 830 + k as u64), normal(d.shape.clone(), 840 + k as u64)],
                tol: Tol::new(3e-6 * pixels.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    let transposes: [([usize; 4], [usize; 4], ConvGeom, [usize; 2], bool); 9] = [
        // Kernel = stride: the direct upsampling kernel (PillarFlowNet's 4x4 stride 4, FusionVAE's 2x2).
        ([2, 8, 5, 7], [8, 16, 4, 4], ConvGeom { stride: [4, 4], ..ConvGeom::default() }, [0, 0], true),
        ([1, 32, 3, 9], [32, 12, 2, 2], ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0], true),
        ([1, 2, 4, 4], [2, 3, 2, 2], ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0], false),
        ([2, 4, 5, 3], [4, 6, 3, 3], ConvGeom { stride: [2, 2], padding: [1, 1], ..ConvGeom::default() }, [1, 0], true),
        (
            [1, 6, 4, 7],
            [6, 2, 3, 3],
            ConvGeom { stride: [1, 2], padding: [1, 2], dilation: [2, 1], groups: 3 },
            [0, 1],
            false,
        ),
        ([1, 3, 6, 6], [3, 5, 1, 1], ConvGeom::default(), [0, 0], true),
        (
            [1, 4, 3, 5],
            [4, 4, 5, 5],
            ConvGeom { stride: [3, 3], padding: [4, 4], ..ConvGeom::default() },
            [2, 2],
            false,
        ),
        ([1, 8, 10, 9], [8, 1, 3, 3], ConvGeom { padding: [1, 1], groups: 8, ..ConvGeom::default() }, [0, 0], true),
        ([1, 16, 7, 6], [16, 16, 2, 2], ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0], true),
    ];
    for (k, (xs, ws, geom, op, bias)) in transposes.into_iter().enumerate() {
        let mut inputs = vec![normal(xs, 870 + k as u64), normal(ws, 880 + k as u64)];
        if bias {
            inputs.push(normal([ws[1] * geom.groups], 890 + k as u64));
        }
        v.push(Sample {
            name: format!("conv_transpose2d x{xs:?} w{ws:?} {geom:?} output_padding={op:?} bias={bias}"),
            op: Arc::new(ConvTranspose2d { geom, output_padding: op }),
            inputs,
            tol: Tol::new(2e-6 * ((ws[0] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // The direct kernels on the shapes they were made for (FusionVAE's cells,
    // depthwise 5x5, strided, 7x7 narrower than a pixel group, grouped, 64
    // channels), with loads shared through subgroups and without.
    let g = |s: usize, p: usize, groups: usize| ConvGeom { stride: [s, s], padding: [p, p], dilation: [1, 1], groups };
    let direct_cases: [([usize; 4], [usize; 4], ConvGeom, bool); 8] = [
        ([3, 8, 32, 32], [8, 8, 3, 3], g(1, 1, 1), true),
        ([5, 16, 4, 4], [20, 16, 3, 3], g(1, 1, 1), true),
        ([4, 32, 8, 8], [32, 1, 5, 5], g(1, 2, 32), true),
        ([2, 8, 9, 7], [16, 8, 3, 3], g(2, 1, 1), false),
        ([1, 3, 5, 3], [4, 3, 7, 7], g(1, 3, 1), true),
        ([2, 12, 6, 5], [12, 4, 3, 3], g(1, 1, 3), false),
        ([1, 64, 11, 13], [64, 64, 3, 3], g(1, 1, 1), true),
        ([6, 8, 40, 36], [8, 8, 3, 3], g(1, 1, 1), false),
    ];
    for (k, (xs, ws, geom, bias)) in direct_cases.into_iter().enumerate() {
        let mut inputs = vec![normal(xs, 1400 + k as u64), normal(ws, 1410 + k as u64)];
        if bias {
            inputs.push(normal([ws[0]], 1420 + k as u64));
        }
        let d = Conv2d { geom, force: None }
            .infer(&[TensorInfo::new(DType::F32, xs), TensorInfo::new(DType::F32, ws)])
            .expect("valid case")
            .remove(0);
        let pixels = (d.shape.dims()[0] * d.shape.dims()[2] * d.shape.dims()[3]) as f64;
        for force in ["direct", "direct-plain"] {
            v.push(Sample {
                name: format!("conv2d {force} x{xs:?} w{ws:?} {geom:?} bias={bias}"),
                op: Arc::new(Conv2d { geom, force: Some(force) }),
                inputs: inputs.clone(),
                tol: Tol::new(2e-6 * ((ws[1] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
                edge_case: false,
            });
            v.push(Sample {
                name: format!("conv2d_weight_grad {force} x{xs:?} w{ws:?} {geom:?}"),
                op: Arc::new(Conv2dWeightGrad { geom, kernel: [ws[2], ws[3]], bias: k % 2 == 0, force: Some(force) }),
                inputs: vec![normal(xs, 1430 + k as u64), normal(d.shape.clone(), 1440 + k as u64)],
                tol: Tol::new(3e-6 * pixels.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    // Stride-1 transposed convolutions (the input gradients of those convs) take the direct kernel with a flipped
    // weight.
    for (k, (xs, ws, pad, groups)) in [
        ([2usize, 6, 7, 5], [6usize, 4, 3, 3], 1usize, 1usize),
        ([1, 8, 10, 9], [8, 1, 5, 5], 2, 8),
        ([1, 4, 5, 5], [4, 2, 3, 3], 0, 1),
        ([3, 20, 4, 4], [20, 16, 3, 3], 1, 1),
    ]
    .into_iter()
    .enumerate()
    {
        let geom = ConvGeom { padding: [pad, pad], groups, ..ConvGeom::default() };
        let inputs =
            vec![normal(xs, 1450 + k as u64), normal(ws, 1460 + k as u64), normal([ws[1] * groups], 1470 + k as u64)];
        v.push(Sample {
            name: format!("conv_transpose2d direct x{xs:?} w{ws:?} {geom:?}"),
            op: Arc::new(ConvTranspose2d { geom, output_padding: [0, 0] }),
            inputs,
            tol: Tol::new(2e-6 * ((ws[0] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // Strided transposed convolutions (the input gradients of strided convs)
    // take the direct kernel over the input dilated in place (no zero-inserted copy).
    for (k, (xs, ws, stride, pad, out_pad, groups)) in [
        ([3usize, 16, 8, 8], [16usize, 8, 3, 3], [2usize, 2], 1usize, [1usize, 1], 1usize),
        ([2, 6, 5, 7], [6, 4, 3, 3], [2, 3], 1, [0, 2], 2),
        ([1, 4, 4, 3], [4, 3, 5, 5], [3, 2], 2, [2, 1], 1),
        ([2, 8, 9, 9], [8, 1, 3, 3], [2, 2], 1, [1, 0], 8),
    ]
    .into_iter()
    .enumerate()
    {
        let geom = ConvGeom { stride, padding: [pad, pad], groups, ..ConvGeom::default() };
        let inputs =
            vec![normal(xs, 1480 + k as u64), normal(ws, 1490 + k as u64), normal([ws[1] * groups], 1500 + k as u64)];
        v.push(Sample {
            name: format!("conv_transpose2d direct dilated x{xs:?} w{ws:?} {geom:?} output_padding={out_pad:?}"),
            op: Arc::new(ConvTranspose2d { geom, output_padding: out_pad }),
            inputs,
            tol: Tol::new(2e-6 * ((ws[0] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // f16 storage (inference).
    for (k, (xs, ws, geom, bias)) in conv_cases().into_iter().enumerate().filter(|(k, _)| k % 3 == 1) {
        let half =
            |t: Tensor| super::half::cpu(&super::elementwise::Cast { to: DType::F16 }, &[&t]).expect("cast").remove(0);
        let mut inputs = vec![half(normal(xs, 1300 + k as u64)), half(normal(ws, 1310 + k as u64))];
        if bias {
            inputs.push(half(normal([ws[0]], 1320 + k as u64)));
        }
        let taps = (ws[1] * ws[2] * ws[3]) as f64;
        v.push(Sample {
            name: format!("conv2d f16 x{xs:?} w{ws:?} {geom:?}"),
            op: Arc::new(Conv2d { geom, force: None }),
            inputs,
            tol: Tol::new(1e-3 * taps.sqrt(), 2e-3),
            edge_case: false,
        });
    }
    // Every weight-gradient kernel once.
    for (k, &(rows, _, entry)) in WGRAD_TILES.iter().chain(&WGRAD_S_TILES).enumerate() {
        let o = rows.max(8) * 2;
        let geom = ConvGeom { stride: [1 + k % 2, 1], padding: [1, 1], dilation: [1, 1 + (k / 2) % 2], groups: 1 };
        let (xs, ws) = ([2usize, 5, 9, 10], [o, 5, 3, 3]);
        let d = Conv2d { geom, force: None }
            .infer(&[TensorInfo::new(DType::F32, xs), TensorInfo::new(DType::F32, ws)])
            .expect("valid case")
            .remove(0);
        v.push(Sample {
            name: format!("conv2d_weight_grad kernel {entry} {geom:?}"),
            op: Arc::new(Conv2dWeightGrad { geom, kernel: [3, 3], bias: false, force: Some(entry) }),
            inputs: vec![normal(xs, 900 + k as u64), normal(d.shape.clone(), 920 + k as u64)],
            tol: Tol::new(3e-6 * ((d.shape.numel() / o) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // Every tile kernel once, on a case its rows divide.
    let tables: [(&[(usize, usize, &'static str)], (usize, usize)); 4] =
        [(&CONV_TILES, (3, 3)), (&CONV_V4_TILES, (2, 3)), (&CONV_V4_K3_TILES, (3, 3)), (&CONV_V4_K5_TILES, (5, 5))];
    for (t, (tiles, (kh, kw))) in tables.into_iter().enumerate() {
        for (k, &(rows, _, entry)) in tiles.iter().enumerate() {
            let o = rows.max(16) * 2;
            let geom = ConvGeom { stride: [1 + k % 2, 1 + (k / 2) % 2], padding: [1, 2], dilation: [1, 1], groups: 1 };
            let seed = 850 + 20 * t as u64 + k as u64;
            v.push(Sample {
                name: format!("conv2d kernel {entry} w[{o}, 6, {kh}, {kw}] {geom:?}"),
                op: Arc::new(Conv2d { geom, force: Some(entry) }),
                inputs: vec![normal([2, 6, 9, 11], seed), normal([o, 6, kh, kw], seed + 1), normal([o], seed + 2)],
                tol: Tol::new(2e-6 * ((6 * kh * kw) as f64).sqrt(), 1e-5),
                edge_case: false,
            });
        }
    }
    v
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
