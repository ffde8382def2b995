//! Reductions over one axis: sum, mean, max, min, argmax, argmin.
//! Kernels: shaders/reduce.wgsl.
//!
//! Pinned: max/min propagate NaN; argmax/argmin return the first index of the
//! extreme, NaN counting as the extreme (as torch does), as u32; sum and mean
//! over an empty axis give 0 and NaN; max/min/arg* over an empty axis are refused.
//! GPU sums are Kahan-compensated in f32 (the reference sums in f64).

use super::kernel::{LOOP_BUDGET, u32_of};
use super::testdata::{extremes, normal, uniform};
use super::uniforms::{ArgScatterParams, ReduceParams, SumToParams};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Shape, Tensor, TensorInfo};
use crate::{Result, shader_codes, shape_err};
use std::sync::Arc;

shader_codes! {
    /// A reduction; also the `OP` override of reduce.wgsl.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum ReduceOp in "reduce" {
        Sum = 0 => "REDUCE_SUM",
        Mean = 1 => "REDUCE_MEAN",
        Max = 2 => "REDUCE_MAX",
        Min = 3 => "REDUCE_MIN",
        ArgMax = 4 => "REDUCE_ARGMAX",
        ArgMin = 5 => "REDUCE_ARGMIN",
    }
}

impl ReduceOp {
    pub fn name(self) -> &'static str {
        match self {
            ReduceOp::Sum => "sum",
            ReduceOp::Mean => "mean",
            ReduceOp::Max => "reduce_max",
            ReduceOp::Min => "reduce_min",
            ReduceOp::ArgMax => "argmax",
            ReduceOp::ArgMin => "argmin",
        }
    }
    fn is_arg(self) -> bool {
        matches!(self, ReduceOp::ArgMax | ReduceOp::ArgMin)
    }
}

#[derive(Debug, Clone)]
pub struct Reduce {
    pub op: ReduceOp,
    pub axis: i64,
    pub keepdims: bool,
}

/// Lanes of a reduce_tree workgroup (WG_TREE in shaders/reduce.wgsl).
const REDUCE_TREE_LANES: usize = 64;

/// [outer, len, inner] view of a reduction over `axis`.
pub fn split_axis(shape: &Shape, axis: usize) -> (usize, usize, usize) {
    let d = shape.dims();
    (d[..axis].iter().product(), d[axis], d[axis + 1..].iter().product())
}

/// Does (v, i) beat the current extreme (best, bi)? NaN beats numbers; ties go to the lower index.
fn beats(v: f32, i: usize, best: f32, bi: usize, want_max: bool) -> bool {
    if v.is_nan() || best.is_nan() {
        return v.is_nan() && (!best.is_nan() || i < bi);
    }
    if v == best {
        return i < bi;
    }
    if want_max { v > best } else { v < best }
}

impl Reduce {
    pub fn out_shape(&self, s: &Shape) -> Result<(usize, Shape)> {
        let axis = s.axis(self.axis, self.op.name())?;
        let mut d = s.dims().to_vec();
        if self.keepdims {
            d[axis] = 1;
        } else {
            d.remove(axis);
        }
        Ok((axis, Shape::new(d)))
    }
}

impl Op for Reduce {
    fn name(&self) -> &'static str {
        self.op.name()
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name(), inputs, 1, 1)?;
        let x = &inputs[0];
        if x.dtype != DType::F32 {
            return Err(shape_err!("{}: input x is {x}, expected f32", self.name()));
        }
        let (axis, out) = self.out_shape(&x.shape)?;
        if x.shape.dims()[axis] == 0 && !matches!(self.op, ReduceOp::Sum | ReduceOp::Mean) {
            return Err(shape_err!("{}: axis {axis} of {} is empty: there is no extreme", self.name(), x.shape));
        }
        let dtype = if self.op.is_arg() { DType::U32 } else { DType::F32 };
        Ok(vec![TensorInfo::new(dtype, out)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0].as_f32()?;
        let (axis, out) = self.out_shape(inputs[0].shape())?;
        let (outer, len, inner) = split_axis(inputs[0].shape(), axis);
        let mut vals = Vec::with_capacity(outer * inner);
        let mut idx = Vec::with_capacity(outer * inner);
        for o in 0..outer {
            for i in 0..inner {
                let at = |j: usize| x[(o * len + j) * inner + i];
                match self.op {
                    ReduceOp::Sum | ReduceOp::Mean => {
                        let s: f64 = (0..len).map(|j| at(j) as f64).sum();
                        vals.push(if self.op == ReduceOp::Mean { (s / len as f64) as f32 } else { s as f32 });
                    }
                    _ => {
                        let want_max = matches!(self.op, ReduceOp::Max | ReduceOp::ArgMax);
                        let (mut best, mut bi) = (at(0), 0);
                        for j in 1..len {
                            if beats(at(j), j, best, bi, want_max) {
                                best = at(j);
                                bi = j;
                            }
                        }
                        vals.push(best);
                        idx.push(bi as u32);
                    }
                }
            }
        }
        Ok(vec![if self.op.is_arg() { Tensor::from_u32(out, idx)? } else { Tensor::from_f32(out, vals)? }])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let axis = cx.inputs[0].shape.axis(self.axis, self.op.name())?;
        let (outer, len, inner) = split_axis(&cx.inputs[0].shape, axis);
        let n_out = outer * inner;
        let params = ReduceParams {
            outer: u32_of(outer, "outer")?,
            len: u32_of(len, "axis length")?,
            inner: u32_of(inner.max(1), "inner")?,
            n_out: u32_of(n_out, "outputs")?,
        };
        u32_of(cx.inputs[0].numel(), "elements")?;
        // Few outputs over a long axis: a workgroup each, so the axis is split
        // over the lanes; also for any axis too long for one invocation's loop
        // budget (kernel.rs LOOP_BUDGET).
        if len.div_ceil(REDUCE_TREE_LANES) > LOOP_BUDGET {
            return Err(shape_err!(
                "{}: axis length {len} exceeds {} (the kernels' loop budget); reduce in two steps",
                self.op.name(),
                REDUCE_TREE_LANES * LOOP_BUDGET
            ));
        }
        let tree = (n_out < 2048 && len >= 256) || len > LOOP_BUDGET;
        let (entry, groups) =
            if tree { ("reduce_tree", cx.grid(n_out, 1)) } else { ("reduce_rows", cx.grid(n_out, 256)) };
        Ok(vec![
            Dispatch::new("reduce", entry)
                .code("OP", self.op)
                .uniforms(params)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(groups),
        ])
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
        let x = inputs[0];
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let shape = g.shape(x).clone();
        let axis = shape.axis(self.axis, self.op.name())?;
        let dx = match self.op {
            ReduceOp::Sum | ReduceOp::Mean => {
                let mut kept = shape.dims().to_vec();
                kept[axis] = 1;
                let dy = if self.keepdims {
                    dy
                } else {
                    g.reshape(dy, &kept.iter().map(|&d| d as i64).collect::<Vec<_>>())?
                };
                let dy = if self.op == ReduceOp::Mean {
                    let inv = g.scalar(1.0 / shape.dims()[axis] as f64)?;
                    g.mul(dy, inv)?
                } else {
                    dy
                };
                g.expand(dy, &shape)?
            }
            ReduceOp::Max | ReduceOp::Min => {
                // The gradient goes to the first extreme, the index argmax/argmin picks.
                let arg = if self.op == ReduceOp::Max { ReduceOp::ArgMax } else { ReduceOp::ArgMin };
                let idx = g.reduce(arg, x, self.axis, self.keepdims)?;
                g.apply1(Arc::new(ArgScatter { axis, keepdims: self.keepdims }), &[x, idx, dy])?
            }
            ReduceOp::ArgMax | ReduceOp::ArgMin => return Ok(vec![None]),
        };
        Ok(vec![Some(dx)])
    }
}

/// The backward of reduce_max / reduce_min over `axis`: dy at the index the
/// forward's arg op picked, 0 elsewhere. Inputs (x, indices, dy); x gives the
/// shape only.
#[derive(Debug, Clone)]
pub struct ArgScatter {
    pub axis: usize,
    pub keepdims: bool,
}

impl Op for ArgScatter {
    fn name(&self) -> &'static str {
        "arg_scatter"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("arg_scatter", inputs, 3, 3)?;
        let (x, idx, g) = (&inputs[0], &inputs[1], &inputs[2]);
        if self.axis >= x.shape.rank() {
            return Err(shape_err!("arg_scatter: axis {} is out of range for {}", self.axis, x.shape));
        }
        let (_, reduced) =
            Reduce { op: ReduceOp::Sum, axis: self.axis as i64, keepdims: self.keepdims }.out_shape(&x.shape)?;
        if idx.dtype != DType::U32 || idx.shape != reduced || g.dtype != DType::F32 || g.shape != reduced {
            return Err(shape_err!("arg_scatter: needs u32 indices and f32 dy of shape {reduced}, got {idx} and {g}"));
        }
        Ok(vec![TensorInfo::new(DType::F32, x.shape.clone())])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (idx, g) = (inputs[1].as_u32()?, inputs[2].as_f32()?);
        let (outer, len, inner) = split_axis(inputs[0].shape(), self.axis);
        let mut dx = vec![0f32; outer * len * inner];
        for o in 0..outer {
            for i in 0..inner {
                let r = o * inner + i;
                let j = idx[r] as usize;
                if j < len {
                    dx[(o * len + j) * inner + i] = g[r];
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (_, len, inner) = split_axis(&cx.inputs[0].shape, self.axis);
        let n = cx.outputs[0].numel();
        Ok(vec![
            Dispatch::new("reduce", "arg_scatter")
                .uniforms(ArgScatterParams {
                    len: u32_of(len.max(1), "axis length")?,
                    inner: u32_of(inner.max(1), "inner")?,
                    n: u32_of(n, "elements")?,
                    _pad: 0,
                })
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ])
    }
}

/// x summed to `shape`, a shape x broadcasts from (NumPy rules): each output
/// element is the sum of the elements of x that broadcasting copies it to.
/// One dispatch for what `sum_to_shape` would otherwise do axis by axis (the
/// bias gradient of a convolution: [N, C, H, W] -> [C]).
#[derive(Debug, Clone)]
pub struct SumTo {
    /// The shape summed to (x broadcasts from it).
    pub shape: Shape,
    /// The output's shape: `shape`, or any shape with as many elements
    /// (a bias gradient sums to [C, 1, 1] and comes out as [C]).
    pub out: Shape,
}

impl SumTo {
    pub fn new(shape: Shape) -> SumTo {
        SumTo { out: shape.clone(), shape }
    }
}

/// The dims of x, merged into alternating kept / summed runs.
struct SumToLayout {
    kept: Vec<(usize, usize)>,
    red: Vec<(usize, usize)>,
    count: usize,
    outputs: usize,
}

/// Summands per output above which a workgroup (not a lane) sums one output.
const SUM_TO_LANE_MAX: usize = 64;

impl SumTo {
    fn layout(&self, x: &Shape) -> Result<SumToLayout> {
        let r = x.rank();
        if self.shape.rank() > r || super::kernel::broadcast_shape(&self.shape, x).as_ref() != Some(x) {
            return Err(shape_err!("sum_to: {x} is not a broadcast of {}", self.shape));
        }
        let lead = r - self.shape.rank();
        let strides = x.strides();
        // (dim, stride, summed) of x's dims longer than 1, neighbours of one kind merged.
        let mut runs: Vec<(usize, usize, bool)> = Vec::new();
        for k in 0..r {
            let n = x.dims()[k];
            if n == 1 {
                continue;
            }
            let summed = k < lead || self.shape.dims()[k - lead] == 1;
            match runs.last_mut() {
                Some(last) if last.2 == summed && last.1 == strides[k] * n => {
                    last.0 *= n;
                    last.1 = strides[k];
                }
                _ => runs.push((n, strides[k], summed)),
            }
        }
        let kept: Vec<(usize, usize)> = runs.iter().filter(|r| !r.2).map(|r| (r.0, r.1)).collect();
        let red: Vec<(usize, usize)> = runs.iter().filter(|r| r.2).map(|r| (r.0, r.1)).collect();
        let count = red.iter().map(|r| r.0).product();
        Ok(SumToLayout { outputs: kept.iter().map(|k| k.0).product(), kept, red, count })
    }

    /// Whether one dispatch can do it: at most three kept and three summed runs, within the loop budget.
    pub fn fits(x: &Shape, shape: &Shape) -> bool {
        SumTo::new(shape.clone()).layout(x).is_ok_and(|l| {
            l.kept.len() <= 3 && l.red.len() <= 3 && l.count.div_ceil(64) <= LOOP_BUDGET && l.count <= u32::MAX as usize
        })
    }
}

impl Op for SumTo {
    fn name(&self) -> &'static str {
        "sum_to"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("sum_to", inputs, 1, 1)?;
        if inputs[0].dtype != DType::F32 {
            return Err(shape_err!("sum_to: x is {}, expected f32", inputs[0]));
        }
        self.layout(&inputs[0].shape)?;
        if self.out.numel() != self.shape.numel() {
            return Err(shape_err!(
                "sum_to: output {} does not hold the {} elements of {}",
                self.out,
                self.shape.numel(),
                self.shape
            ));
        }
        Ok(vec![TensorInfo::new(DType::F32, self.out.clone())])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let xs = x.shape();
        let strides = super::kernel::broadcast_strides(&self.shape, xs);
        let v = x.as_f32()?;
        let mut acc = vec![0f64; self.shape.numel()];
        let dims = xs.dims();
        for (i, &val) in v.iter().enumerate() {
            let (mut rem, mut o) = (i, 0);
            for k in (0..dims.len()).rev() {
                o += (rem % dims[k]) * strides[k];
                rem /= dims[k];
            }
            acc[o] += val as f64;
        }
        Ok(vec![Tensor::from_f32(self.out.clone(), acc.into_iter().map(|a| a as f32).collect())?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let l = self.layout(&cx.inputs[0].shape)?;
        if l.kept.len() > 3 || l.red.len() > 3 || l.count.div_ceil(64) > LOOP_BUDGET {
            return Err(shape_err!("sum_to: {} to {} needs more than one pass", cx.inputs[0].shape, self.shape));
        }
        // Right-aligned into three slots (dims 1 and stride 0 where unused).
        let slots = |runs: &[(usize, usize)]| -> ([u32; 3], [u32; 3]) {
            let (mut d, mut s) = ([1u32; 3], [0u32; 3]);
            for (k, &(n, st)) in runs.iter().rev().enumerate() {
                d[2 - k] = n as u32;
                s[2 - k] = st as u32;
            }
            (d, s)
        };
        let (kd, ks) = slots(&l.kept);
        let (rd, rs) = slots(&l.red);
        let quad = |v: [u32; 3]| [v[0], v[1], v[2], 0];
        let magic = super::fused::division_magic;
        let p = SumToParams {
            outputs: u32_of(l.outputs, "outputs")?,
            count: u32_of(l.count, "summands")?,
            _p0: 0,
            _p1: 0,
            kept: quad(kd),
            kept_stride: quad(ks),
            red: quad(rd),
            red_stride: quad(rs),
            div_k2: magic(kd[2]),
            div_k1: magic(kd[1]),
            div_r2: magic(rd[2]),
            div_r1: magic(rd[1]),
        };
        let lanes = l.count <= SUM_TO_LANE_MAX;
        let (entry, groups) = if lanes {
            ("sum_to_lanes", cx.grid(l.outputs, 64))
        } else {
            ("sum_to_groups", super::kernel::grid_1d(l.outputs, 1, cx.caps.max_workgroups_per_dim))
        };
        if l.outputs == 0 {
            return Ok(Vec::new());
        }
        // One run of consecutive summands (e.g. [N, C, H, W] -> [N, C, 1, 1]):
        // a pipeline constant lets the kernel skip the two divisions per summand.
        let contiguous = l.red.len() == 1 && l.red[0].1 == 1;
        Ok(vec![
            Dispatch::new("reduce", entry)
                .uniforms(p)
                .constant("ST_CONTIGUOUS", contiguous as u32 as f64)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(groups),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        inputs[0].numel() as f64
    }
    /// Every summand gets the gradient of its sum: dy broadcast back.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let xs = g.shape(inputs[0]).clone();
        let dims: Vec<i64> = self.shape.dims().iter().map(|&d| d as i64).collect();
        let dy = g.reshape(dy, &dims)?;
        Ok(vec![Some(g.expand(dy, &xs)?)])
    }
}

impl Graph {
    pub fn reduce(&mut self, op: ReduceOp, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.apply1(Arc::new(Reduce { op, axis, keepdims }), &[x])
    }
    pub fn sum(&mut self, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.reduce(ReduceOp::Sum, x, axis, keepdims)
    }
    pub fn mean(&mut self, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.reduce(ReduceOp::Mean, x, axis, keepdims)
    }
    pub fn reduce_max(&mut self, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.reduce(ReduceOp::Max, x, axis, keepdims)
    }
    pub fn reduce_min(&mut self, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.reduce(ReduceOp::Min, x, axis, keepdims)
    }
    pub fn argmax(&mut self, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.reduce(ReduceOp::ArgMax, x, axis, keepdims)
    }
    pub fn argmin(&mut self, x: ValueId, axis: i64, keepdims: bool) -> Result<ValueId> {
        self.reduce(ReduceOp::ArgMin, x, axis, keepdims)
    }
}

const ALL: [ReduceOp; 6] =
    [ReduceOp::Sum, ReduceOp::Mean, ReduceOp::Max, ReduceOp::Min, ReduceOp::ArgMax, ReduceOp::ArgMin];

const REDUCE_ATTRS: &[AttrSpec] = &[
    AttrSpec { name: "axis", doc: "integer = -1 (negative counts from the end)" },
    AttrSpec { name: "keepdims", doc: "bool = false" },
];

macro_rules! reduce_spec {
    ($op:expr, $name:literal, $summary:literal) => {
        OpSpec {
            name: $name,
            summary: $summary,
            inputs: &["x"],
            outputs: &["y"],
            attrs: REDUCE_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Reduce { op: $op, axis: a.int("axis", -1)?, keepdims: a.bool("keepdims", false)? }))
            },
        }
    };
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "arg_scatter",
            summary: "backward of reduce_max/min: dy at the picked indices, 0 elsewhere (inputs x, indices, dy)",
            inputs: &["x", "indices", "dy"],
            outputs: &["dx"],
            attrs: &[
                AttrSpec { name: "axis", doc: "integer (required)" },
                AttrSpec { name: "keepdims", doc: "bool = false" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let axis = a.int("axis", -1)?;
                if axis < 0 {
                    return Err(crate::Error::Attr("arg_scatter: attribute 'axis' (non-negative) is required".into()));
                }
                Ok(Arc::new(ArgScatter { axis: axis as usize, keepdims: a.bool("keepdims", false)? }))
            },
        },
        reduce_spec!(ReduceOp::Sum, "sum", "sum over an axis"),
        reduce_spec!(ReduceOp::Mean, "mean", "mean over an axis"),
        reduce_spec!(ReduceOp::Max, "reduce_max", "maximum over an axis, NaN-propagating"),
        reduce_spec!(ReduceOp::Min, "reduce_min", "minimum over an axis, NaN-propagating"),
        reduce_spec!(ReduceOp::ArgMax, "argmax", "first index of the maximum (u32)"),
        reduce_spec!(ReduceOp::ArgMin, "argmin", "first index of the minimum (u32)"),
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // sum_to: bias gradients, broadcast backward shapes, both kernels, a loop-heavy case.
    let cases: [(&[usize], &[usize]); 10] = [
        (&[16, 8, 4, 4], &[8, 1, 1]),
        (&[48, 8, 32, 32], &[1, 8, 1, 1]),
        (&[4, 3, 5, 7], &[3, 1, 7]),
        (&[2, 3, 4, 5, 6], &[1, 4, 1, 6]),
        (&[7, 1, 9], &[1, 1]),
        // One contiguous run of summands (an SE block's d gate): both forms.
        (&[6, 5, 3, 3], &[6, 5, 1, 1]),
        (&[2, 3, 40, 40], &[2, 3, 1, 1]),
        (&[5, 6], &[5, 6]),
        (&[1000, 3], &[3]),
        (&[0, 4], &[4]),
    ];
    for (k, (x, to)) in cases.into_iter().enumerate() {
        let count = (x.iter().product::<usize>() / to.iter().product::<usize>().max(1)) as f64;
        v.push(Sample {
            name: format!("sum_to {x:?} -> {to:?}"),
            op: Arc::new(SumTo::new(Shape::new(to))),
            inputs: vec![normal(x, 600 + k as u64)],
            tol: Tol::new(1e-6 * count.sqrt(), 1e-6),
            edge_case: false,
        });
    }
    for (k, (shape, axis, keepdims)) in
        [(vec![7usize], 0usize, false), (vec![3, 5], 1, true), (vec![4, 6, 3], 1, false), (vec![5, 300], 0, false)]
            .into_iter()
            .enumerate()
    {
        let x = normal(shape.clone(), 330 + k as u64);
        let idx = Reduce { op: ReduceOp::ArgMax, axis: axis as i64, keepdims }.cpu(&[&x]).expect("argmax").remove(0);
        let dy = normal(idx.shape().clone(), 340 + k as u64);
        v.push(Sample {
            name: format!("arg_scatter {shape:?} axis={axis}"),
            op: Arc::new(ArgScatter { axis, keepdims }),
            inputs: vec![x, idx, dy],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    let cases: [(&[usize], i64); 9] = [
        (&[7], 0),
        (&[1], 0),
        (&[3, 5], -1),
        (&[3, 5], 0),
        (&[2, 3, 4], 1),
        (&[5, 100_003], 1),
        (&[1000, 37], 1),
        (&[4, 300, 3], 1),
        (&[0, 4], 1),
    ];
    for op in ALL {
        let tol =
            if op.is_arg() || matches!(op, ReduceOp::Max | ReduceOp::Min) { Tol::EXACT } else { Tol::new(1e-5, 1e-5) };
        for (k, (s, axis)) in cases.iter().enumerate() {
            v.push(Sample {
                name: format!("{} {s:?} axis={axis}", op.name()),
                op: Arc::new(Reduce { op, axis: *axis, keepdims: k % 2 == 0 }),
                inputs: vec![normal(*s, 300 + k as u64)],
                tol,
                edge_case: false,
            });
        }
        if !matches!(op, ReduceOp::Sum | ReduceOp::Mean) {
            // Ties: values quantised to a few levels, so the first index must win.
            let q = uniform([6, 50], 0.0, 4.0, 320).to_f64_vec().iter().map(|x| x.floor() as f32).collect();
            let tied = Tensor::from_f32([6, 50], q).expect("300 values");
            v.push(Sample {
                name: format!("{} ties", op.name()),
                op: Arc::new(Reduce { op, axis: 1, keepdims: false }),
                inputs: vec![tied.clone()],
                tol,
                edge_case: true,
            });
            v.push(Sample {
                name: format!("{} ties (tree)", op.name()),
                op: Arc::new(Reduce { op, axis: 0, keepdims: false }),
                inputs: vec![tied.reshape([300, 1]).expect("same")],
                tol,
                edge_case: true,
            });
        }
        v.push(Sample {
            name: format!("{} extremes", op.name()),
            op: Arc::new(Reduce { op, axis: 0, keepdims: false }),
            inputs: vec![extremes()],
            tol,
            edge_case: true,
        });
    }
    v
}
