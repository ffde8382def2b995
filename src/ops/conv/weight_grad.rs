//! conv2d_weight_grad: the gradient of a convolution's weight.

use super::*;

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

impl Conv2dWeightGrad {
    pub(super) fn dims(&self, inputs: &[TensorInfo]) -> Result<ConvDims> {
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
    pub(super) fn dy_elems(d: &ConvDims) -> usize {
        d.n * d.o * d.ho * d.pitch()
    }

    /// The direct weight-gradient kernel, when it takes this convolution (see `Conv2d::direct`).
    pub(super) fn direct(&self, d: &ConvDims) -> Option<Direct> {
        direct_of(self.force, &self.geom, d)
    }

    pub(super) fn vec4_path(&self, d: &ConvDims) -> bool {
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
    pub(super) fn pointwise(&self, d: &ConvDims) -> bool {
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
    pub(super) fn pointwise_matmul(d: &ConvDims) -> (crate::ops::matmul::Matmul, [TensorInfo; 2], TensorInfo) {
        let pixels = d.h * d.w;
        let a = TensorInfo::new(DType::F32, [d.n, d.o, pixels]);
        let b = TensorInfo::new(DType::F32, [d.n, d.c, pixels]);
        (
            crate::ops::matmul::Matmul { transpose_a: false, transpose_b: true, plain: false },
            [a, b],
            TensorInfo::new(DType::F32, [d.n, d.o, d.c]),
        )
    }

    /// The tiled matmul's dispatches (the direct kernel gave every output
    /// element a serial loop over all N P pixels: MV6D's 640 x 256 gradient
    /// over 3072 points took 600 ms, the whole training step 3.24 -> 1.28 s),
    /// then the sum over images and the bias gradient.
    pub(super) fn encode_pointwise(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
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
            let sum = crate::ops::reduce::SumTo {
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
    pub(super) fn encode_weights(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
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
            let sum = crate::ops::reduce::SumTo {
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
