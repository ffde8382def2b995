//! Pooling, NCHW: max_pool2d (outputs y and the flat index iy * W + ix of
//! each window's maximum, like PyTorch's return_indices), avg_pool2d
//! (count_include_pad, PyTorch's default true), global_avg_pool2d, and the
//! backward passes. Kernels: shaders/pool.wgsl.
//!
//! Pinned: max takes the first maximum in row-major window order and NaN
//! counts as the maximum (as torch); padding is implicit (never a maximum);
//! padding must be at most half the kernel (as torch requires); no ceil mode.

use super::kernel::u32_of;
use super::testdata::{normal, uniform};
use super::uniforms::PoolParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Shape, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolGeom {
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub padding: [usize; 2],
    pub dilation: [usize; 2],
}

impl PoolGeom {
    /// A k x k window moving by k (PyTorch's default stride).
    pub fn square(k: usize) -> PoolGeom {
        PoolGeom { kernel: [k, k], stride: [k, k], padding: [0, 0], dilation: [1, 1] }
    }

    /// (N, C, H, W, Ho, Wo) for input shape `s`.
    fn dims(&self, op: &str, x: &TensorInfo) -> Result<[usize; 6]> {
        if x.dtype != DType::F32 || x.shape.rank() != 4 {
            return Err(shape_err!("{op}: x is {x}, expected f32 [N, C, H, W]"));
        }
        if self.kernel.contains(&0) || self.stride.contains(&0) || self.dilation.contains(&0) {
            return Err(shape_err!("{op}: kernel, stride and dilation must be positive, got {self:?}"));
        }
        if self.padding[0] * 2 > self.kernel[0] || self.padding[1] * 2 > self.kernel[1] {
            return Err(shape_err!(
                "{op}: padding {:?} must be at most half the kernel {:?}",
                self.padding,
                self.kernel
            ));
        }
        let d = x.shape.dims();
        let out = |a: usize| -> Option<usize> {
            let span = self.dilation[a] * (self.kernel[a] - 1) + 1;
            let padded = d[2 + a] + 2 * self.padding[a];
            (padded >= span).then(|| (padded - span) / self.stride[a] + 1)
        };
        match (out(0), out(1)) {
            (Some(ho), Some(wo)) => Ok([d[0], d[1], d[2], d[3], ho, wo]),
            _ => Err(shape_err!("{op}: window {:?} does not fit x {}", self.kernel, x.shape)),
        }
    }

    fn params(&self, d: &[usize; 6], count_include_pad: bool) -> Result<PoolParams> {
        u32_of(d[0] * d[1] * d[2] * d[3], "elements")?;
        let [kh, kw] = self.kernel;
        Ok(PoolParams {
            h: d[2] as u32,
            w: d[3] as u32,
            h_out: d[4] as u32,
            w_out: d[5] as u32,
            kh: kh as u32,
            kw: kw as u32,
            stride_y: self.stride[0] as u32,
            stride_x: self.stride[1] as u32,
            pad_y: self.padding[0] as u32,
            pad_x: self.padding[1] as u32,
            dil_y: self.dilation[0] as u32,
            dil_x: self.dilation[1] as u32,
            count_include_pad: count_include_pad as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        })
    }
}

/// 8 x 8 workgroups over (columns, rows) of `hw`, z over planes.
pub(super) fn plane_grid(cx: &EncodeCtx, planes: usize, h: usize, w: usize) -> Result<[u32; 3]> {
    if planes > cx.caps.max_workgroups_per_dim as usize {
        return Err(shape_err!("pooling: {planes} planes exceed the dispatch grid"));
    }
    Ok(if planes * h * w == 0 { [0, 1, 1] } else { [w.div_ceil(8) as u32, h.div_ceil(8) as u32, planes as u32] })
}

/// Taps of window (oy, ox) along with their flat input index, in row-major order (None: padding).
fn window(g: &PoolGeom, d: &[usize; 6], oy: usize, ox: usize) -> Vec<Option<usize>> {
    let mut v = Vec::with_capacity(g.kernel[0] * g.kernel[1]);
    for ky in 0..g.kernel[0] {
        let iy = (oy * g.stride[0] + ky * g.dilation[0]) as isize - g.padding[0] as isize;
        for kx in 0..g.kernel[1] {
            let ix = (ox * g.stride[1] + kx * g.dilation[1]) as isize - g.padding[1] as isize;
            let inside = iy >= 0 && iy < d[2] as isize && ix >= 0 && ix < d[3] as isize;
            v.push(inside.then(|| iy as usize * d[3] + ix as usize));
        }
    }
    v
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaxPool2d {
    pub geom: PoolGeom,
}

impl Op for MaxPool2d {
    fn name(&self) -> &'static str {
        "max_pool2d"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("max_pool2d", inputs, 1, 1)?;
        let d = self.geom.dims("max_pool2d", &inputs[0])?;
        let s = Shape::new([d[0], d[1], d[4], d[5]]);
        Ok(vec![TensorInfo::new(DType::F32, s.clone()), TensorInfo::new(DType::U32, s)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.geom.dims("max_pool2d", &inputs[0].info())?;
        let x = inputs[0].as_f32()?;
        let (mut y, mut idx) = (Vec::new(), Vec::new());
        for plane in 0..d[0] * d[1] {
            let base = plane * d[2] * d[3];
            for oy in 0..d[4] {
                for ox in 0..d[5] {
                    let (mut best, mut bi) = (f32::NEG_INFINITY, u32::MAX);
                    for at in window(&self.geom, &d, oy, ox).into_iter().flatten() {
                        let v = x[base + at];
                        let better = if v.is_nan() { !best.is_nan() } else { v > best } || bi == u32::MAX;
                        if better {
                            best = v;
                            bi = at as u32;
                        }
                    }
                    y.push(best);
                    idx.push(bi);
                }
            }
        }
        let s = [d[0], d[1], d[4], d[5]];
        Ok(vec![Tensor::from_f32(s, y)?, Tensor::from_u32(s, idx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.geom.dims("max_pool2d", &cx.inputs[0])?;
        Ok(vec![
            Dispatch::new("pool", "max_pool2d")
                .uniforms(self.geom.params(&d, false)?)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups(plane_grid(cx, d[0] * d[1], d[4], d[5])?),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        Ok(vec![Some(g.apply1(Arc::new(MaxPoolBackward { geom: self.geom }), &[inputs[0], outputs[1], dy])?)])
    }
}

/// The backward of max_pool2d: inputs (x (for its shape), indices, dy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaxPoolBackward {
    pub geom: PoolGeom,
}

impl Op for MaxPoolBackward {
    fn name(&self) -> &'static str {
        "max_pool2d_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("max_pool2d_backward", inputs, 3, 3)?;
        let d = self.geom.dims("max_pool2d_backward", &inputs[0])?;
        let s = [d[0], d[1], d[4], d[5]];
        if inputs[1].dtype != DType::U32
            || inputs[1].shape.dims() != s
            || inputs[2].dtype != DType::F32
            || inputs[2].shape.dims() != s
        {
            return Err(shape_err!(
                "max_pool2d_backward: indices must be u32 and dy f32 of shape {:?}, got {} and {}",
                s,
                inputs[1],
                inputs[2]
            ));
        }
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.geom.dims("max_pool2d_backward", &inputs[0].info())?;
        let (idx, dy) = (inputs[1].as_u32()?, inputs[2].as_f32()?);
        let mut dx = vec![0f32; d[0] * d[1] * d[2] * d[3]];
        // Summed per input pixel in the kernel's order: windows by (ky, kx) of the pixel.
        for plane in 0..d[0] * d[1] {
            for oy in 0..d[4] {
                for ox in 0..d[5] {
                    let o = (plane * d[4] + oy) * d[5] + ox;
                    if (idx[o] as usize) < d[2] * d[3] {
                        dx[plane * d[2] * d[3] + idx[o] as usize] += dy[o];
                    }
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.geom.dims("max_pool2d_backward", &cx.inputs[0])?;
        Ok(vec![
            Dispatch::new("pool", "max_pool2d_backward")
                .uniforms(self.geom.params(&d, false)?)
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .groups(plane_grid(cx, d[0] * d[1], d[2], d[3])?),
        ])
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AvgPool2d {
    pub geom: PoolGeom,
    pub count_include_pad: bool,
}

impl AvgPool2d {
    fn check(&self, x: &TensorInfo) -> Result<[usize; 6]> {
        if self.geom.dilation != [1, 1] {
            return Err(shape_err!("avg_pool2d: dilation is not supported (torch has none either)"));
        }
        self.geom.dims("avg_pool2d", x)
    }
    fn divisor(&self, d: &[usize; 6], oy: usize, ox: usize) -> f32 {
        if self.count_include_pad {
            return (self.geom.kernel[0] * self.geom.kernel[1]) as f32;
        }
        window(&self.geom, d, oy, ox).iter().filter(|t| t.is_some()).count() as f32
    }
}

impl Op for AvgPool2d {
    fn name(&self) -> &'static str {
        "avg_pool2d"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("avg_pool2d", inputs, 1, 1)?;
        let d = self.check(&inputs[0])?;
        Ok(vec![TensorInfo::new(DType::F32, [d[0], d[1], d[4], d[5]])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.check(&inputs[0].info())?;
        let x = inputs[0].as_f32()?;
        let mut y = Vec::new();
        for plane in 0..d[0] * d[1] {
            let base = plane * d[2] * d[3];
            for oy in 0..d[4] {
                for ox in 0..d[5] {
                    let s: f32 = window(&self.geom, &d, oy, ox).into_iter().flatten().map(|at| x[base + at]).sum();
                    y.push(s / self.divisor(&d, oy, ox));
                }
            }
        }
        Ok(vec![Tensor::from_f32([d[0], d[1], d[4], d[5]], y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.check(&cx.inputs[0])?;
        Ok(vec![
            Dispatch::new("pool", "avg_pool2d")
                .uniforms(self.geom.params(&d, self.count_include_pad)?)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(plane_grid(cx, d[0] * d[1], d[4], d[5])?),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        Ok(vec![Some(g.apply1(Arc::new(AvgPoolBackward { pool: *self }), &[inputs[0], dy])?)])
    }
}

/// The backward of avg_pool2d: inputs (x (for its shape), dy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AvgPoolBackward {
    pub pool: AvgPool2d,
}

impl Op for AvgPoolBackward {
    fn name(&self) -> &'static str {
        "avg_pool2d_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("avg_pool2d_backward", inputs, 2, 2)?;
        let d = self.pool.check(&inputs[0])?;
        if inputs[1].dtype != DType::F32 || inputs[1].shape.dims() != [d[0], d[1], d[4], d[5]] {
            return Err(shape_err!(
                "avg_pool2d_backward: dy is {}, expected f32[{}, {}, {}, {}]",
                inputs[1],
                d[0],
                d[1],
                d[4],
                d[5]
            ));
        }
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.pool.check(&inputs[0].info())?;
        let dy = inputs[1].as_f32()?;
        let mut dx = vec![0f32; d[0] * d[1] * d[2] * d[3]];
        for plane in 0..d[0] * d[1] {
            for oy in 0..d[4] {
                for ox in 0..d[5] {
                    let g = dy[(plane * d[4] + oy) * d[5] + ox] / self.pool.divisor(&d, oy, ox);
                    for at in window(&self.pool.geom, &d, oy, ox).into_iter().flatten() {
                        dx[plane * d[2] * d[3] + at] += g;
                    }
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.pool.check(&cx.inputs[0])?;
        Ok(vec![
            Dispatch::new("pool", "avg_pool2d_backward")
                .uniforms(self.pool.geom.params(&d, self.pool.count_include_pad)?)
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(plane_grid(cx, d[0] * d[1], d[2], d[3])?),
        ])
    }
}

/// Mean over H and W: [N, C, H, W] -> [N, C, 1, 1] (the reduce kernels on the same buffer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GlobalAvgPool2d;

impl GlobalAvgPool2d {
    fn rows(x: &TensorInfo) -> Result<(usize, usize, usize)> {
        if x.dtype != DType::F32 || x.shape.rank() != 4 {
            return Err(shape_err!("global_avg_pool2d: x is {x}, expected f32 [N, C, H, W]"));
        }
        let d = x.shape.dims();
        Ok((d[0], d[1], d[2] * d[3]))
    }
}

impl Op for GlobalAvgPool2d {
    fn name(&self) -> &'static str {
        "global_avg_pool2d"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("global_avg_pool2d", inputs, 1, 1)?;
        let (n, c, _) = Self::rows(&inputs[0])?;
        Ok(vec![TensorInfo::new(DType::F32, [n, c, 1, 1])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (n, c, hw) = Self::rows(&inputs[0].info())?;
        let x = inputs[0].as_f32()?;
        let y = (0..n * c)
            .map(|r| (x[r * hw..(r + 1) * hw].iter().map(|&v| v as f64).sum::<f64>() / hw as f64) as f32)
            .collect();
        Ok(vec![Tensor::from_f32([n, c, 1, 1], y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, hw) = Self::rows(&cx.inputs[0])?;
        let red = super::reduce::Reduce { op: super::reduce::ReduceOp::Mean, axis: 1, keepdims: false };
        let ins = [TensorInfo::new(DType::F32, [n * c, hw])];
        let outs = [TensorInfo::new(DType::F32, [n * c])];
        red.encode(&EncodeCtx { inputs: &ins, outputs: &outs, caps: cx.caps })
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        inputs[0].numel() as f64
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let s = g.shape(inputs[0]).clone();
        let inv = g.scalar(1.0 / (s.dims()[2] * s.dims()[3]).max(1) as f64)?;
        let scaled = g.mul(dy, inv)?;
        Ok(vec![Some(g.expand(scaled, &s)?)])
    }
}

impl Graph {
    /// max_pool2d; returns (y, indices).
    pub fn max_pool2d(&mut self, x: ValueId, geom: PoolGeom) -> Result<(ValueId, ValueId)> {
        let v = self.apply(Arc::new(MaxPool2d { geom }), &[x])?;
        Ok((v[0], v[1]))
    }
    pub fn avg_pool2d(&mut self, x: ValueId, geom: PoolGeom, count_include_pad: bool) -> Result<ValueId> {
        self.apply1(Arc::new(AvgPool2d { geom, count_include_pad }), &[x])
    }
    pub fn global_avg_pool2d(&mut self, x: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(GlobalAvgPool2d), &[x])
    }
}

fn pair(a: &Attrs, name: &str, default: Option<[usize; 2]>) -> Result<[usize; 2]> {
    let d: Vec<i64> = default.map(|p| p.iter().map(|&x| x as i64).collect()).unwrap_or_default();
    let v = a.ints(name, &d)?;
    let v: Vec<usize> = v
        .into_iter()
        .map(|x| usize::try_from(x).map_err(|_| Error::Attr(format!("{name} must be non-negative"))))
        .collect::<Result<_>>()?;
    match v.as_slice() {
        [s] => Ok([*s, *s]),
        [a, b] => Ok([*a, *b]),
        [] => Err(Error::Attr(format!("attribute '{name}' is required"))),
        _ => Err(Error::Attr(format!("{name} takes one or two values"))),
    }
}

fn geom_attrs(a: &Attrs) -> Result<PoolGeom> {
    let kernel = pair(a, "kernel", None)?;
    Ok(PoolGeom {
        kernel,
        stride: pair(a, "stride", Some(kernel))?,
        padding: pair(a, "padding", Some([0, 0]))?,
        dilation: pair(a, "dilation", Some([1, 1]))?,
    })
}

const POOL_ATTRS: &[AttrSpec] = &[
    AttrSpec { name: "kernel", doc: "pair (required)" },
    AttrSpec { name: "stride", doc: "pair = kernel" },
    AttrSpec { name: "padding", doc: "pair = 0,0 (at most kernel / 2)" },
    AttrSpec { name: "dilation", doc: "pair = 1,1 (max_pool2d only)" },
];

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "max_pool2d",
            summary: "max over windows, NCHW; also the flat index of each maximum",
            inputs: &["x"],
            outputs: &["y", "indices"],
            attrs: POOL_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(MaxPool2d { geom: geom_attrs(a)? })) },
        },
        OpSpec {
            name: "avg_pool2d",
            summary: "mean over windows, NCHW",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[
                AttrSpec { name: "kernel", doc: "pair (required)" },
                AttrSpec { name: "stride", doc: "pair = kernel" },
                AttrSpec { name: "padding", doc: "pair = 0,0 (at most kernel / 2)" },
                AttrSpec { name: "count_include_pad", doc: "bool = true" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(AvgPool2d { geom: geom_attrs(a)?, count_include_pad: a.bool("count_include_pad", true)? }))
            },
        },
        OpSpec {
            name: "global_avg_pool2d",
            summary: "mean over H and W: [N, C, H, W] -> [N, C, 1, 1]",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(GlobalAvgPool2d)) },
        },
        OpSpec {
            name: "max_pool2d_backward",
            summary: "backward of max_pool2d from x, indices, dy",
            inputs: &["x", "indices", "dy"],
            outputs: &["dx"],
            attrs: POOL_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(MaxPoolBackward { geom: geom_attrs(a)? })) },
        },
        OpSpec {
            name: "avg_pool2d_backward",
            summary: "backward of avg_pool2d from x, dy",
            inputs: &["x", "dy"],
            outputs: &["dx"],
            attrs: &[
                AttrSpec { name: "kernel", doc: "pair (required)" },
                AttrSpec { name: "stride", doc: "pair = kernel" },
                AttrSpec { name: "padding", doc: "pair = 0,0" },
                AttrSpec { name: "count_include_pad", doc: "bool = true" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(AvgPoolBackward {
                    pool: AvgPool2d { geom: geom_attrs(a)?, count_include_pad: a.bool("count_include_pad", true)? },
                }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let g = |k: usize, s: usize, p: usize, d: usize| PoolGeom {
        kernel: [k, k],
        stride: [s, s],
        padding: [p, p],
        dilation: [d, d],
    };
    let cases: [([usize; 4], PoolGeom); 6] = [
        ([1, 1, 4, 4], g(2, 2, 0, 1)),
        ([2, 3, 7, 9], g(3, 2, 1, 1)),
        ([1, 2, 11, 10], g(3, 1, 1, 2)),
        ([3, 4, 5, 5], g(5, 5, 2, 1)),
        ([1, 8, 33, 17], PoolGeom { kernel: [2, 3], stride: [2, 1], padding: [1, 1], dilation: [1, 1] }),
        ([2, 1, 1, 1], g(1, 1, 0, 1)),
    ];
    for (k, (s, geom)) in cases.into_iter().enumerate() {
        let seed = 1000 + 10 * k as u64;
        let x = normal(s, seed);
        // Quantised inputs so that windows have ties (the first maximum must win).
        let q = Tensor::from_f32(
            s,
            uniform(s, 0.0, 3.0, seed + 1).as_f32().expect("f32").iter().map(|v| v.floor()).collect(),
        )
        .expect("same");
        for (what, input) in [("normal", x.clone()), ("ties", q)] {
            v.push(Sample {
                name: format!("max_pool2d {s:?} {geom:?} {what}"),
                op: Arc::new(MaxPool2d { geom }),
                inputs: vec![input.clone()],
                tol: Tol::EXACT,
                edge_case: what == "ties",
            });
            let fwd = MaxPool2d { geom }.cpu(&[&input]).expect("forward");
            v.push(Sample {
                name: format!("max_pool2d_backward {s:?} {geom:?} {what}"),
                op: Arc::new(MaxPoolBackward { geom }),
                inputs: vec![input, fwd[1].clone(), normal(fwd[0].shape().clone(), seed + 2)],
                tol: Tol::new(1e-6, 1e-6),
                edge_case: what == "ties",
            });
        }
        if geom.dilation == [1, 1] {
            for count_include_pad in [true, false] {
                let pool = AvgPool2d { geom, count_include_pad };
                v.push(Sample {
                    name: format!("avg_pool2d {s:?} {geom:?} include_pad={count_include_pad}"),
                    op: Arc::new(pool),
                    inputs: vec![x.clone()],
                    tol: Tol::new(1e-6, 1e-5),
                    edge_case: false,
                });
                let y = pool.cpu(&[&x]).expect("forward").remove(0);
                v.push(Sample {
                    name: format!("avg_pool2d_backward {s:?} {geom:?} include_pad={count_include_pad}"),
                    op: Arc::new(AvgPoolBackward { pool }),
                    inputs: vec![x.clone(), normal(y.shape().clone(), seed + 3)],
                    tol: Tol::new(1e-6, 1e-5),
                    edge_case: false,
                });
            }
        }
        v.push(Sample {
            name: format!("global_avg_pool2d {s:?}"),
            op: Arc::new(GlobalAvgPool2d),
            inputs: vec![x],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: false,
        });
    }
    let nan = Tensor::from_f32([1, 1, 2, 2], vec![1.0, f32::NAN, 3.0, f32::NAN]).expect("4");
    v.push(Sample {
        name: "max_pool2d NaN is the maximum".into(),
        op: Arc::new(MaxPool2d { geom: g(2, 2, 0, 1) }),
        inputs: vec![nan],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v
}
