//! conv_transpose2d, computed as a conv2d of the zero-inserted input with
//! the flipped, transposed weight; and the bias gradient both share.

use super::*;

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
pub(super) struct TransposeDims {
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
    pub(super) fn dims(&self, inputs: &[TensorInfo]) -> Result<TransposeDims> {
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
    pub(super) fn is_shuffle(&self, d: &TransposeDims) -> bool {
        let g = &self.geom;
        g.stride == [d.kh, d.kw]
            && g.padding == [0, 0]
            && g.dilation == [1, 1]
            && g.groups == 1
            && self.output_padding == [0, 0]
    }

    /// The direct upsampling kernel for kernel = stride > 1 (1x1 kernels stay a
    /// plain matmul, which already writes the output's layout).
    pub(super) fn upsample(&self, d: &TransposeDims) -> Option<conv_direct::Upsample> {
        if !self.is_shuffle(d) || d.kh != d.kw || d.kh < 2 {
            return None;
        }
        let up = conv_direct::Upsample { n: d.n, c_in: d.cin, h: d.h, w: d.w, c_out: d.cout, k: d.kh };
        up.supported().then_some(up)
    }

    /// The pixel shuffle of a 1x1 kernel without bias moves nothing.
    pub(super) fn shuffle_is_identity(d: &TransposeDims, bias: bool) -> bool {
        d.kh * d.kw == 1 && !bias
    }

    /// The matmul of the pixel-shuffle path and the infos it sees: W^T [Cout kh kw, Cin] @ x [N, Cin, H W].
    pub(super) fn shuffle_matmul(d: &TransposeDims) -> (crate::ops::matmul::Matmul, [TensorInfo; 2], TensorInfo) {
        let (kk, hw) = (d.kh * d.kw, d.h * d.w);
        let a = TensorInfo::new(DType::F32, [d.cin, d.cout * kk]);
        let b = TensorInfo::new(DType::F32, [d.n, d.cin, hw]);
        (
            crate::ops::matmul::Matmul { transpose_a: true, transpose_b: false, plain: false },
            [a, b],
            TensorInfo::new(DType::F32, [d.n, d.cout * kk, hw]),
        )
    }

    pub(super) fn encode_shuffle(&self, cx: &EncodeCtx, d: &TransposeDims) -> Result<Vec<Dispatch>> {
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
    pub(super) fn direct(&self, d: &TransposeDims) -> Option<Direct> {
        let g = &self.geom;
        if g.dilation != [1, 1] {
            return None;
        }
        let direct =
            Direct::transposed(d.n, d.cin, d.h, d.w, d.cout, d.kh, d.kw, d.ho, d.wo, g.stride, g.padding, g.groups)?;
        direct.supported().then_some(direct)
    }

    /// The conv2d over the zero-inserted input, and the infos it sees.
    pub(super) fn inner(&self, d: &TransposeDims, with_bias: bool) -> (Conv2d, Vec<TensorInfo>) {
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
    fn encode_with_epilogue(&self, cx: &EncodeCtx, epilogue: &crate::ops::fused::Epilogue) -> Result<Vec<Dispatch>> {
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
pub(super) fn channel_sum(g: &mut Graph, dy: ValueId) -> Result<ValueId> {
    let s = g.shape(dy).dims().to_vec();
    // [C, 1, 1] (which NumPy aligns with C, H, W), then a view as [C].
    let per_channel = crate::tensor::Shape::new([s[1], 1, 1]);
    if crate::ops::reduce::SumTo::fits(g.shape(dy), &per_channel) {
        let op = crate::ops::reduce::SumTo { shape: per_channel, out: crate::tensor::Shape::new([s[1]]) };
        return g.apply1(Arc::new(op), &[dy]);
    }
    let flat = g.reshape(dy, &[s[0] as i64, s[1] as i64, (s[2] * s[3]) as i64])?;
    let per_image = g.sum(flat, 2, false)?;
    g.sum(per_image, 0, false)
}
