//! conv2d: the implicit-GEMM kernels over a zero-padded (or shifted vec4)
//! copy of the input, the direct kernels where they win (conv_direct.rs),
//! and the CPU reference.

use super::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Conv2d {
    pub geom: ConvGeom,
    /// None: choose the kernel (matmul for pointwise convolutions, the vec4
    /// kernels when their copies fit, the scalar ones otherwise). Some(entry):
    /// run that kernel; conformance samples use it so that every kernel is tested.
    pub force: Option<&'static str>,
}

impl Conv2d {
    pub(super) fn dims(&self, inputs: &[TensorInfo]) -> Result<ConvDims> {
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

impl Op for Conv2d {
    fn name(&self) -> &'static str {
        "conv2d"
    }
    /// f16 storage (inference): all float inputs f16, computed in f32, output f16.
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let half = crate::ops::half::is_f16("conv2d", inputs)?;
        let d = self.dims(&crate::ops::half::as_f32(inputs))?;
        let out = vec![TensorInfo::new(DType::F32, [d.n, d.o, d.ho, d.wo])];
        Ok(if half { crate::ops::half::outputs_f16(out) } else { out })
    }
    /// Scratch 0: the padded input (scalar path) or the shifted copies (vec4
    /// path); scratch 1: a zero bias when none is given.
    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        if crate::ops::half::is_f16("conv2d", inputs).unwrap_or(false) {
            return crate::ops::half::scratch(self, inputs, outputs);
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
        if crate::ops::half::is_f16("conv2d", &infos)? {
            return crate::ops::half::cpu(self, inputs);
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
    fn encode_with_epilogue(&self, cx: &EncodeCtx, epilogue: &crate::ops::fused::Epilogue) -> Result<Vec<Dispatch>> {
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
        if crate::ops::half::is_f16("conv2d", cx.inputs)? {
            return crate::ops::half::encode(self, cx);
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
        self.dims(&crate::ops::half::as_f32(inputs))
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
pub(super) fn direct_of(force: Option<&'static str>, geom: &ConvGeom, d: &ConvDims) -> Option<Direct> {
    if force.is_some_and(|f| !f.starts_with("direct")) || geom.dilation != [1, 1] {
        return None;
    }
    let direct = Direct::conv(d.n, d.c, d.h, d.w, d.o, d.kh, d.kw, d.ho, d.wo, geom.stride, geom.padding, geom.groups);
    direct.supported().then_some(direct)
}

/// The adapter's capabilities as a kernel sees them: "direct-plain" (samples
/// only) turns off the loads lanes share through subgroups.
pub(super) fn caps_for(force: Option<&'static str>, caps: Caps) -> Caps {
    if force == Some("direct-plain") { Caps { subgroups: false, subgroup_min: 0, ..caps } } else { caps }
}

impl Conv2d {
    /// A 1x1, stride-1, unpadded, ungrouped convolution is a batched matmul
    /// W [O, C] @ x[n] [C, H W]: the matmul kernels run it with no copy.
    pub(super) fn is_pointwise(&self, d: &ConvDims) -> bool {
        let g = &self.geom;
        self.force.is_none() && d.kh == 1 && d.kw == 1 && g.stride == [1, 1] && g.padding == [0, 0] && g.groups == 1
    }

    /// The direct kernel (src/ops/conv_direct.rs), when it takes this
    /// convolution: any kernel size up to 7x7 and stride up to 4, without
    /// dilation. `force: Some("direct")` pins it, any other forced kernel
    /// skips it.
    pub(super) fn direct(&self, d: &ConvDims) -> Option<Direct> {
        direct_of(self.force, &self.geom, d)
    }

    pub(super) fn use_vec4(&self, d: &ConvDims) -> bool {
        match self.force {
            None => d.vec4_path(&self.geom),
            Some(entry) => entry.starts_with("conv2d_v4"),
        }
    }

    /// The forced tile, if any, from the given table.
    pub(super) fn forced(&self, tiles: &[(usize, usize, &'static str)]) -> Option<(usize, usize, &'static str)> {
        self.force.and_then(|f| tiles.iter().copied().find(|t| t.2 == f))
    }

    /// The matmul a pointwise convolution is, and the infos it sees: weight [O, C] @ x [N, C, H W].
    pub(super) fn pointwise_matmul(d: &ConvDims) -> (crate::ops::matmul::Matmul, [TensorInfo; 2], TensorInfo) {
        let pixels = d.h * d.w;
        let a = TensorInfo::new(DType::F32, [d.o, d.c]);
        let b = TensorInfo::new(DType::F32, [d.n, d.c, pixels]);
        (crate::ops::matmul::Matmul::default(), [a, b], TensorInfo::new(DType::F32, [d.n, d.o, pixels]))
    }

    pub(super) fn encode_pointwise(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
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
            let groups = crate::ops::kernel::row_grid_3d(d.n * d.o, pixels, cx.caps.max_workgroups_per_dim)?;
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
    pub(super) fn bias_slot(&self, cx: &EncodeCtx, o: usize, v: &mut Vec<Dispatch>) -> Slot {
        if cx.inputs.len() == 3 {
            return Slot::In(2);
        }
        // zero_fill reads no uniforms.
        v.push(Dispatch::new("conv", "zero_fill").write(Slot::Scratch(1)).groups([o.div_ceil(64) as u32, 1, 1]));
        Slot::Scratch(1)
    }

    /// Shifted copies, then the vec4 kernel.
    pub(super) fn encode_vec4(&self, cx: &EncodeCtx, d: ConvDims) -> Result<Vec<Dispatch>> {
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
