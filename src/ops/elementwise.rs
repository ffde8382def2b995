//! Elementwise ops: unary maps (neg, exp, log, sqrt, abs, relu, sigmoid, tanh,
//! silu/swish, softplus), binary maps with NumPy broadcasting (add, sub, mul,
//! div, max, min) and casts between the four dtypes. Kernels:
//! shaders/elementwise.wgsl.
//!
//! Pinned behaviours:
//! - max/min propagate NaN (as torch.maximum) and return `a` on ties, so
//!   max(-0, +0) = -0 deterministically.
//! - relu(NaN) = NaN; tanh and sigmoid never overflow to NaN; softplus is
//!   max(x, 0) + log1p(exp(-|x|)).
//! - Integer add/sub/mul wrap; x / 0 = x and i32::MIN / -1 = i32::MIN (WGSL's rules).
//! - Casts: float -> int truncates toward zero and saturates, NaN -> 0 (Rust's
//!   `as`); f32 -> f16 rounds to nearest even (overflow -> inf); i32 <-> u32
//!   keeps the bits.

use super::codes::{DTypeCode, UnaryCode};
use super::fused::Elementwise;
use super::kernel::{broadcast_shape, broadcast_strides, coalesce, u32_of};
use super::testdata::{extremes, ints, normal, uints, uniform};
use super::uniforms::{BinaryGridParams, CastParams, ElementwiseParams, vec4x2};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Data, Shape, Tensor, TensorInfo, f32_to_f16_bits};
use crate::{Result, shader_codes, shape_err};
use half::f16;
use std::sync::Arc;

// ---------------------------------------------------------------- unary --

/// A unary map; its kernel code is `UnaryCode::from(op)` (src/ops/codes.rs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnaryOp {
    Neg,
    Exp,
    Log,
    Sqrt,
    Abs,
    Relu,
    Sigmoid,
    Tanh,
    Silu,
    Softplus,
}

impl UnaryOp {
    pub fn name(self) -> &'static str {
        match self {
            UnaryOp::Neg => "neg",
            UnaryOp::Exp => "exp",
            UnaryOp::Log => "log",
            UnaryOp::Sqrt => "sqrt",
            UnaryOp::Abs => "abs",
            UnaryOp::Relu => "relu",
            UnaryOp::Sigmoid => "sigmoid",
            UnaryOp::Tanh => "tanh",
            UnaryOp::Silu => "silu",
            UnaryOp::Softplus => "softplus",
        }
    }
    fn int_ok(self) -> bool {
        matches!(self, UnaryOp::Neg | UnaryOp::Abs | UnaryOp::Relu)
    }
}

pub fn sigmoid_ref(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

fn log1p_pos(t: f32) -> f32 {
    let u = 1.0 + t;
    if u == 1.0 { t } else { u.ln() * (t / (u - 1.0)) }
}

/// The f32 reference of a unary op (the formulas of the shader).
pub fn unary_ref(op: UnaryOp, x: f32) -> f32 {
    match op {
        UnaryOp::Neg => -x,
        UnaryOp::Exp => x.exp(),
        UnaryOp::Log => x.ln(),
        UnaryOp::Sqrt => x.sqrt(),
        UnaryOp::Abs => x.abs(),
        UnaryOp::Relu => {
            if x < 0.0 {
                0.0
            } else {
                x
            }
        }
        UnaryOp::Sigmoid => sigmoid_ref(x),
        UnaryOp::Tanh => {
            if x.abs() < 0.125 {
                let x2 = x * x;
                return x * (1.0 + x2 * (-0.333_333_33 + x2 * (0.133_333_33 + x2 * -0.053_968_254)));
            }
            let t = (-2.0 * x.abs()).exp();
            let r = (1.0 - t) / (1.0 + t);
            if x < 0.0 { -r } else { r }
        }
        UnaryOp::Silu => x * sigmoid_ref(x),
        UnaryOp::Softplus => {
            if x.is_nan() {
                x
            } else {
                x.max(0.0) + log1p_pos((-x.abs()).exp())
            }
        }
    }
}

#[derive(Debug, Clone)]
pub struct Unary {
    pub op: UnaryOp,
}

impl Op for Unary {
    fn name(&self) -> &'static str {
        self.op.name()
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name(), inputs, 1, 1)?;
        let x = &inputs[0];
        let ok = x.dtype.is_float() || (x.dtype == DType::I32 && self.op.int_ok());
        if !ok {
            let want = if self.op.int_ok() { "f32, f16 or i32" } else { "f32 or f16" };
            return Err(shape_err!("{}: input x is {x}, expected {want}", self.name()));
        }
        Ok(vec![x.clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0];
        let data = match x.data() {
            Data::F32(v) => Data::F32(v.iter().map(|&a| unary_ref(self.op, a)).collect()),
            // f16 storage: computed in f32, rounded to nearest even.
            Data::F16(v) => {
                Data::F16(v.iter().map(|&a| f16::from_bits(f32_to_f16_bits(unary_ref(self.op, a.to_f32())))).collect())
            }
            Data::I32(v) => Data::I32(
                v.iter()
                    .map(|&a| match self.op {
                        UnaryOp::Neg => a.wrapping_neg(),
                        UnaryOp::Abs => a.wrapping_abs(),
                        _ => a.max(0),
                    })
                    .collect(),
            ),
            _ => return Err(shape_err!("{}: unsupported dtype {}", self.name(), x.dtype())),
        };
        Ok(vec![Tensor::new(x.shape().clone(), data)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.outputs[0].numel();
        let (entry, threads) = match cx.inputs[0].dtype {
            DType::I32 => ("unary_i32_main", n),
            DType::F16 => ("unary_f16_main", n.div_ceil(2)), // one word (two elements) per invocation
            _ => ("unary_f32_main", n),
        };
        Ok(vec![
            Dispatch::new("elementwise", entry)
                .code("OP", UnaryCode::from(self.op))
                .uniforms(ElementwiseParams { n: u32_of(n, "elements")?, ..Default::default() })
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(cx.grid(threads, 256)),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        inputs[0].numel() as f64
    }
    fn elementwise(&self) -> Option<Elementwise> {
        Some(Elementwise::Unary(self.op))
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        match g.dtype(inputs[0]) {
            DType::F32 => {}
            DType::F16 => {
                return Err(crate::Error::Invalid(format!(
                    "{}: f16 storage is for inference; train in f32",
                    self.name()
                )));
            }
            _ => return Ok(vec![None]),
        }
        let dx = g.apply1(Arc::new(UnaryBackward { f: UnaryFn::Op(self.op) }), &[inputs[0], outputs[0], dy])?;
        Ok(vec![Some(dx)])
    }
}

// ------------------------------------------------------------------ pow --

/// x^exponent for a fixed exponent. Pinned (as torch.pow): x^0 = 1 for every
/// x, NaN otherwise stays NaN, negative bases need an integral exponent (else
/// NaN), 0^-e = inf.
#[derive(Debug, Clone)]
pub struct Pow {
    pub exponent: f32,
}

pub fn pow_ref(x: f32, e: f32) -> f32 {
    if e == 0.0 {
        return 1.0;
    }
    if x.is_nan() {
        return x;
    }
    if x == 0.0 {
        return if e > 0.0 { 0.0 } else { f32::INFINITY };
    }
    let a = x.abs().powf(e);
    if x > 0.0 {
        return a;
    }
    if e.floor() != e {
        return f32::NAN;
    }
    let odd = (e - 2.0 * (e / 2.0).floor()).abs() == 1.0;
    if odd { -a } else { a }
}

impl Op for Pow {
    fn name(&self) -> &'static str {
        "pow"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("pow", inputs, 1, 1)?;
        if inputs[0].dtype != DType::F32 {
            return Err(shape_err!("pow: input x is {}, expected f32", inputs[0]));
        }
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let v = inputs[0].as_f32()?.iter().map(|&x| pow_ref(x, self.exponent)).collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), v)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.outputs[0].numel();
        Ok(vec![
            Dispatch::new("elementwise", "unary_f32_main")
                .code("OP", UnaryCode::Pow)
                .uniforms(ElementwiseParams { n: u32_of(n, "elements")?, alpha: self.exponent, ..Default::default() })
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ])
    }
    fn elementwise(&self) -> Option<Elementwise> {
        Some(Elementwise::Pow(self.exponent))
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let dx = g.apply1(Arc::new(UnaryBackward { f: UnaryFn::Pow(self.exponent) }), &[inputs[0], outputs[0], dy])?;
        Ok(vec![Some(dx)])
    }
}

// ------------------------------------------------------- unary backward --

/// The function a `UnaryBackward` differentiates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UnaryFn {
    Op(UnaryOp),
    Pow(f32),
}

/// dx = f'(x) * g, from x, y = f(x) and g (one kernel for every unary op).
/// Pinned: d|x|/dx and relu'(x) are 0 at x = 0 (as torch).
#[derive(Debug, Clone)]
pub struct UnaryBackward {
    pub f: UnaryFn,
}

pub fn unary_grad_ref(f: UnaryFn, x: f32, y: f32, g: f32) -> f32 {
    match f {
        UnaryFn::Pow(e) => g * e * pow_ref(x, e - 1.0),
        UnaryFn::Op(op) => match op {
            UnaryOp::Neg => -g,
            UnaryOp::Exp => g * y,
            UnaryOp::Log => g / x,
            UnaryOp::Sqrt => g / (2.0 * y),
            UnaryOp::Abs => {
                g * if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            UnaryOp::Relu => {
                if x > 0.0 {
                    g
                } else {
                    0.0
                }
            }
            UnaryOp::Sigmoid => g * y * (1.0 - y),
            UnaryOp::Tanh => g * (1.0 - y * y),
            UnaryOp::Silu => {
                let s = sigmoid_ref(x);
                g * (s * (1.0 + x * (1.0 - s)))
            }
            UnaryOp::Softplus => g * sigmoid_ref(x),
        },
    }
}

impl Op for UnaryBackward {
    fn name(&self) -> &'static str {
        "unary_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("unary_backward", inputs, 3, 3)?;
        let x = &inputs[0];
        if x.dtype != DType::F32 || inputs.iter().any(|i| i != x) {
            return Err(shape_err!(
                "unary_backward: x, y and dy must be f32 of one shape, got {}, {}, {}",
                inputs[0],
                inputs[1],
                inputs[2]
            ));
        }
        Ok(vec![x.clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (x, y, g) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let v = (0..x.len()).map(|i| unary_grad_ref(self.f, x[i], y[i], g[i])).collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), v)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.outputs[0].numel();
        let (code, alpha) = match self.f {
            UnaryFn::Op(op) => (UnaryCode::from(op), 0.0),
            UnaryFn::Pow(e) => (UnaryCode::Pow, e),
        };
        Ok(vec![
            Dispatch::new("elementwise", "unary_backward_f32")
                .code("OP", code)
                .uniforms(ElementwiseParams { n: u32_of(n, "elements")?, alpha, ..Default::default() })
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ])
    }
    fn elementwise(&self) -> Option<Elementwise> {
        Some(Elementwise::UnaryGrad(self.f))
    }
}

// --------------------------------------------------------------- binary --

shader_codes! {
    /// A binary map; also the `OP` override of elementwise.wgsl's binary kernels.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum BinaryOp in "elementwise" {
        Add = 0 => "BINARY_ADD",
        Sub = 1 => "BINARY_SUB",
        Mul = 2 => "BINARY_MUL",
        Div = 3 => "BINARY_DIV",
        Max = 4 => "BINARY_MAX",
        Min = 5 => "BINARY_MIN",
    }
}

impl BinaryOp {
    pub fn name(self) -> &'static str {
        match self {
            BinaryOp::Add => "add",
            BinaryOp::Sub => "sub",
            BinaryOp::Mul => "mul",
            BinaryOp::Div => "div",
            BinaryOp::Max => "max",
            BinaryOp::Min => "min",
        }
    }
}

pub fn binary_f32_ref(op: BinaryOp, a: f32, b: f32) -> f32 {
    match op {
        BinaryOp::Add => a + b,
        BinaryOp::Sub => a - b,
        BinaryOp::Mul => a * b,
        BinaryOp::Div => a / b,
        BinaryOp::Max | BinaryOp::Min if a.is_nan() || b.is_nan() => a + b,
        BinaryOp::Max => {
            if b > a {
                b
            } else {
                a
            }
        }
        BinaryOp::Min => {
            if b < a {
                b
            } else {
                a
            }
        }
    }
}

fn binary_i32_ref(op: BinaryOp, a: i32, b: i32) -> i32 {
    match op {
        BinaryOp::Add => a.wrapping_add(b),
        BinaryOp::Sub => a.wrapping_sub(b),
        BinaryOp::Mul => a.wrapping_mul(b),
        BinaryOp::Div => {
            if b == 0 || (a == i32::MIN && b == -1) {
                a
            } else {
                a / b
            }
        }
        BinaryOp::Max => a.max(b),
        BinaryOp::Min => a.min(b),
    }
}

fn binary_u32_ref(op: BinaryOp, a: u32, b: u32) -> u32 {
    match op {
        BinaryOp::Add => a.wrapping_add(b),
        BinaryOp::Sub => a.wrapping_sub(b),
        BinaryOp::Mul => a.wrapping_mul(b),
        BinaryOp::Div => a.checked_div(b).unwrap_or(a),
        BinaryOp::Max => a.max(b),
        BinaryOp::Min => a.min(b),
    }
}

/// The uniforms and workgroups of a `_grid` kernel: up to three (coalesced)
/// dims laid onto x (in 256-lane chunks), y and z, with the two operands'
/// strides (`strides[0]` of a, `strides[1]` of b). None when the dims do not
/// fit the grid (then `_main` is used).
pub fn grid_3d(dims: &[usize], strides: &[Vec<usize>], max_dim: u32) -> Option<(BinaryGridParams, [u32; 3])> {
    if dims.len() > 3 {
        return None;
    }
    let at = |v: &[usize], k: usize| if k < v.len() { v[v.len() - 1 - k] } else { 0 };
    let dim = |k: usize| if k < dims.len() { dims[dims.len() - 1 - k] } else { 1 };
    let (d2, d1, d0) = (dim(0), dim(1), dim(2));
    let max = max_dim as usize;
    let x = d2.div_ceil(256);
    if x > max || d1 > max || d0 > max || d2 * d1 * d0 > u32::MAX as usize {
        return None;
    }
    let along = |s: &[usize]| [at(s, 0) as u32, at(s, 1) as u32, at(s, 2) as u32, 0];
    let p = BinaryGridParams {
        d2: d2 as u32,
        d1: d1 as u32,
        d0: d0 as u32,
        _pad: 0,
        a_strides: along(&strides[0]),
        b_strides: along(&strides[1]),
    };
    let groups = if d2 * d1 * d0 == 0 { [0, 1, 1] } else { [x as u32, d1 as u32, d0 as u32] };
    Some((p, groups))
}

#[derive(Debug, Clone)]
pub struct Binary {
    pub op: BinaryOp,
}

impl Op for Binary {
    fn name(&self) -> &'static str {
        self.op.name()
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name(), inputs, 2, 2)?;
        let (a, b) = (&inputs[0], &inputs[1]);
        if a.dtype != b.dtype {
            return Err(shape_err!("{}: inputs a ({a}) and b ({b}) have different dtypes", self.name()));
        }
        let out = broadcast_shape(&a.shape, &b.shape)
            .ok_or_else(|| shape_err!("{}: shapes a {} and b {} do not broadcast", self.name(), a.shape, b.shape))?;
        Ok(vec![TensorInfo::new(a.dtype, out)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (a, b) = (inputs[0], inputs[1]);
        let out = broadcast_shape(a.shape(), b.shape())
            .ok_or_else(|| shape_err!("{}: shapes do not broadcast", self.name()))?;
        let (sa, sb) = (broadcast_strides(a.shape(), &out), broadcast_strides(b.shape(), &out));
        let dims = out.dims().to_vec();
        let offsets = |i: usize| {
            let (mut rem, mut oa, mut ob) = (i, 0, 0);
            for k in (0..dims.len()).rev() {
                let c = rem % dims[k];
                rem /= dims[k];
                oa += c * sa[k];
                ob += c * sb[k];
            }
            (oa, ob)
        };
        let n = out.numel();
        let data = match (a.data(), b.data()) {
            (Data::F32(x), Data::F32(y)) => Data::F32(
                (0..n)
                    .map(|i| {
                        let (p, q) = offsets(i);
                        binary_f32_ref(self.op, x[p], y[q])
                    })
                    .collect(),
            ),
            (Data::I32(x), Data::I32(y)) => Data::I32(
                (0..n)
                    .map(|i| {
                        let (p, q) = offsets(i);
                        binary_i32_ref(self.op, x[p], y[q])
                    })
                    .collect(),
            ),
            (Data::U32(x), Data::U32(y)) => Data::U32(
                (0..n)
                    .map(|i| {
                        let (p, q) = offsets(i);
                        binary_u32_ref(self.op, x[p], y[q])
                    })
                    .collect(),
            ),
            // f16 storage: computed in f32, rounded to nearest even.
            (Data::F16(x), Data::F16(y)) => Data::F16(
                (0..n)
                    .map(|i| {
                        let (p, q) = offsets(i);
                        f16::from_bits(f32_to_f16_bits(binary_f32_ref(self.op, x[p].to_f32(), y[q].to_f32())))
                    })
                    .collect(),
            ),
            _ => return Err(shape_err!("{}: unsupported dtypes", self.name())),
        };
        Ok(vec![Tensor::new(out, data)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let out = &cx.outputs[0];
        let n = out.numel();
        let (a, b) = (&cx.inputs[0], &cx.inputs[1]);
        let flat = a.shape == out.shape && b.shape == out.shape;
        let entry = match (a.dtype, flat) {
            (DType::F32, true) => "binary_f32_flat",
            (DType::F32, false) => "binary_f32_main",
            (DType::I32, _) => "binary_i32_main",
            _ => "binary_u32_main",
        };
        let strides = vec![broadcast_strides(&a.shape, &out.shape), broadcast_strides(&b.shape, &out.shape)];
        let (dims, st) = coalesce(out.shape.dims(), &strides);
        let d = Dispatch::new("elementwise", entry).code("OP", self.op);
        let f16 = a.dtype == DType::F16;
        let d = match grid_3d(&dims, &st, cx.caps.max_workgroups_per_dim) {
            Some((params, groups)) if !flat && !f16 => d
                .entry_point(match a.dtype {
                    DType::F32 => "binary_f32_grid",
                    DType::I32 => "binary_i32_grid",
                    _ => "binary_u32_grid",
                })
                .uniforms(params)
                .groups(groups),
            _ => {
                if dims.len() > super::kernel::MAX_RANK {
                    return Err(shape_err!(
                        "{}: broadcast of rank {} exceeds {}",
                        self.name(),
                        dims.len(),
                        super::kernel::MAX_RANK
                    ));
                }
                let to32 = |v: &[usize]| v.iter().map(|&x| u32_of(x, "dimension")).collect::<Result<Vec<u32>>>();
                let params = ElementwiseParams {
                    n: u32_of(n, "elements")?,
                    rank: dims.len() as u32,
                    alpha: 0.0,
                    _pad1: 0,
                    out_shape: vec4x2(&to32(&dims)?),
                    a_strides: vec4x2(&to32(&st[0])?),
                    b_strides: vec4x2(&to32(&st[1])?),
                };
                // f16: one output word (two elements) per invocation.
                let d = if f16 { d.entry_point("binary_f16_main") } else { d };
                d.uniforms(params).groups(cx.grid(if f16 { n.div_ceil(2) } else { n }, 256))
            }
        };
        Ok(vec![d.read(Slot::In(0)).read(Slot::In(1)).write(Slot::Out(0))])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        broadcast_shape(&inputs[0].shape, &inputs[1].shape).map_or(0.0, |s| s.numel() as f64)
    }
    fn elementwise(&self) -> Option<Elementwise> {
        Some(Elementwise::Binary(self.op))
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let (a, b) = (inputs[0], inputs[1]);
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        match g.dtype(a) {
            DType::F32 => {}
            DType::F16 => {
                return Err(crate::Error::Invalid(format!(
                    "{}: f16 storage is for inference; train in f32",
                    self.name()
                )));
            }
            _ => return Ok(vec![None, None]),
        }
        let (sa, sb) = (g.shape(a).clone(), g.shape(b).clone());
        let (da, db) = match self.op {
            BinaryOp::Add => (dy, dy),
            BinaryOp::Sub => (dy, g.neg(dy)?),
            BinaryOp::Mul => (g.mul(dy, b)?, g.mul(dy, a)?),
            BinaryOp::Div => {
                let da = g.div(dy, b)?;
                let t = g.mul(dy, outputs[0])?; // dy * a / b
                let t = g.div(t, b)?;
                (da, g.neg(t)?)
            }
            BinaryOp::Max | BinaryOp::Min => {
                let v = g.apply(Arc::new(MaxMinBackward { op: self.op }), &[a, b, dy])?;
                (v[0], v[1])
            }
        };
        Ok(vec![Some(g.sum_to_shape(da, &sa)?), Some(g.sum_to_shape(db, &sb)?)])
    }
}

/// The gradients of max/min in the output's shape: dy goes to the operand
/// the forward picked (a on ties and NaN). Outputs (da, db) before summing
/// back to the operands' shapes.
#[derive(Debug, Clone)]
pub struct MaxMinBackward {
    pub op: BinaryOp,
}

impl Op for MaxMinBackward {
    fn name(&self) -> &'static str {
        "maxmin_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("maxmin_backward", inputs, 3, 3)?;
        if !matches!(self.op, BinaryOp::Max | BinaryOp::Min) {
            return Err(shape_err!("maxmin_backward: op must be max or min"));
        }
        let out = broadcast_shape(&inputs[0].shape, &inputs[1].shape).ok_or_else(|| {
            shape_err!("maxmin_backward: a {} and b {} do not broadcast", inputs[0].shape, inputs[1].shape)
        })?;
        let g = &inputs[2];
        if inputs.iter().any(|i| i.dtype != DType::F32) || g.shape != out {
            return Err(shape_err!("maxmin_backward: needs f32 a, b and dy of the broadcast shape {out}, got dy {g}"));
        }
        Ok(vec![g.clone(), g.clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (a, b, g) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let out = inputs[2].shape().clone();
        let (sa, sb) = (broadcast_strides(inputs[0].shape(), &out), broadcast_strides(inputs[1].shape(), &out));
        let dims = out.dims().to_vec();
        let (mut da, mut db) = (vec![0f32; g.len()], vec![0f32; g.len()]);
        for i in 0..g.len() {
            let (mut rem, mut oa, mut ob) = (i, 0, 0);
            for k in (0..dims.len()).rev() {
                let c = rem % dims[k];
                rem /= dims[k];
                oa += c * sa[k];
                ob += c * sb[k];
            }
            let (x, y) = (a[oa], b[ob]);
            let better = if self.op == BinaryOp::Max { y > x } else { y < x };
            let pick_b = better && !x.is_nan() && !y.is_nan();
            if pick_b { db[i] = g[i] } else { da[i] = g[i] }
        }
        Ok(vec![Tensor::from_f32(out.clone(), da)?, Tensor::from_f32(out, db)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let out = &cx.inputs[2].shape;
        let n = out.numel();
        let strides = vec![broadcast_strides(&cx.inputs[0].shape, out), broadcast_strides(&cx.inputs[1].shape, out)];
        let (dims, st) = coalesce(out.dims(), &strides);
        if dims.len() > super::kernel::MAX_RANK {
            return Err(shape_err!(
                "maxmin_backward: broadcast of rank {} exceeds {}",
                dims.len(),
                super::kernel::MAX_RANK
            ));
        }
        let to32 = |v: &[usize]| v.iter().map(|&x| u32_of(x, "dimension")).collect::<Result<Vec<u32>>>();
        let params = ElementwiseParams {
            n: u32_of(n, "elements")?,
            rank: dims.len() as u32,
            alpha: 0.0,
            _pad1: 0,
            out_shape: vec4x2(&to32(&dims)?),
            a_strides: vec4x2(&to32(&st[0])?),
            b_strides: vec4x2(&to32(&st[1])?),
        };
        Ok(vec![
            Dispatch::new("elementwise", "maxmin_backward_f32")
                .code("OP", self.op)
                .uniforms(params)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups(cx.grid(n, 256)),
        ])
    }
}

// ----------------------------------------------------------------- cast --

#[derive(Debug, Clone)]
pub struct Cast {
    pub to: DType,
}

/// The f32 -> i32 conversion of the kernels (Rust's saturating `as`).
fn cast_elems(t: &Tensor, to: DType) -> Data {
    let as_f32: Option<Vec<f32>> = match t.data() {
        Data::F32(v) => Some(v.clone()),
        Data::F16(v) => Some(v.iter().map(|h| h.to_f32()).collect()),
        _ => None,
    };
    match (to, t.data(), as_f32) {
        (DType::F32, Data::U32(v), _) => Data::F32(v.iter().map(|&x| x as f32).collect()),
        (DType::F32, Data::I32(v), _) => Data::F32(v.iter().map(|&x| x as f32).collect()),
        (DType::F32, _, Some(f)) => Data::F32(f),
        (DType::F16, Data::U32(v), _) => {
            Data::F16(v.iter().map(|&x| f16::from_bits(f32_to_f16_bits(x as f32))).collect())
        }
        (DType::F16, Data::I32(v), _) => {
            Data::F16(v.iter().map(|&x| f16::from_bits(f32_to_f16_bits(x as f32))).collect())
        }
        (DType::F16, Data::F16(v), _) => Data::F16(v.clone()),
        (DType::F16, _, Some(f)) => Data::F16(f.iter().map(|&x| f16::from_bits(f32_to_f16_bits(x))).collect()),
        (DType::U32, Data::U32(v), _) => Data::U32(v.clone()),
        (DType::U32, Data::I32(v), _) => Data::U32(v.iter().map(|&x| x as u32).collect()),
        (DType::U32, _, Some(f)) => Data::U32(f.iter().map(|&x| x as u32).collect()),
        (DType::I32, Data::I32(v), _) => Data::I32(v.clone()),
        (DType::I32, Data::U32(v), _) => Data::I32(v.iter().map(|&x| x as i32).collect()),
        (DType::I32, _, Some(f)) => Data::I32(f.iter().map(|&x| x as i32).collect()),
        _ => unreachable!("every dtype pair is covered above"),
    }
}

impl Op for Cast {
    fn name(&self) -> &'static str {
        "cast"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("cast", inputs, 1, 1)?;
        Ok(vec![TensorInfo::new(self.to, inputs[0].shape.clone())])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        Ok(vec![Tensor::new(inputs[0].shape().clone(), cast_elems(inputs[0], self.to))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.outputs[0].numel();
        let words = if self.to == DType::F16 { n.div_ceil(2) } else { n };
        Ok(vec![
            Dispatch::new("elementwise", "cast_main")
                .code("SRC", DTypeCode::from(cx.inputs[0].dtype))
                .code("DST", DTypeCode::from(self.to))
                .uniforms(CastParams { n_words: u32_of(words, "words")?, n_elems: u32_of(n, "elements")? })
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(cx.grid(words, 256)),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let from = g.dtype(inputs[0]);
        match d[0] {
            Some(dy) if from.is_float() && self.to.is_float() => {
                let dy = if g.dtype(dy) == from { dy } else { g.cast(dy, from)? };
                Ok(vec![Some(dy)])
            }
            _ => Ok(vec![None]),
        }
    }
}

// -------------------------------------------------------------- builder --

impl Graph {
    pub fn unary(&mut self, op: UnaryOp, x: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(Unary { op }), &[x])
    }
    pub fn binary(&mut self, op: BinaryOp, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(Binary { op }), &[a, b])
    }
    pub fn add(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.binary(BinaryOp::Add, a, b)
    }
    pub fn sub(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.binary(BinaryOp::Sub, a, b)
    }
    pub fn mul(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.binary(BinaryOp::Mul, a, b)
    }
    pub fn div(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.binary(BinaryOp::Div, a, b)
    }
    pub fn maximum(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.binary(BinaryOp::Max, a, b)
    }
    pub fn minimum(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.binary(BinaryOp::Min, a, b)
    }
    pub fn neg(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Neg, x)
    }
    pub fn exp(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Exp, x)
    }
    pub fn log(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Log, x)
    }
    pub fn sqrt(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Sqrt, x)
    }
    pub fn abs(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Abs, x)
    }
    pub fn relu(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Relu, x)
    }
    pub fn sigmoid(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Sigmoid, x)
    }
    pub fn tanh(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Tanh, x)
    }
    pub fn silu(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Silu, x)
    }
    pub fn softplus(&mut self, x: ValueId) -> Result<ValueId> {
        self.unary(UnaryOp::Softplus, x)
    }
    /// x^exponent.
    pub fn pow(&mut self, x: ValueId, exponent: f32) -> Result<ValueId> {
        self.apply1(Arc::new(Pow { exponent }), &[x])
    }
    pub fn cast(&mut self, x: ValueId, to: DType) -> Result<ValueId> {
        self.apply1(Arc::new(Cast { to }), &[x])
    }
}

// ------------------------------------------------------------- registry --

const UNARY: [UnaryOp; 10] = [
    UnaryOp::Neg,
    UnaryOp::Exp,
    UnaryOp::Log,
    UnaryOp::Sqrt,
    UnaryOp::Abs,
    UnaryOp::Relu,
    UnaryOp::Sigmoid,
    UnaryOp::Tanh,
    UnaryOp::Silu,
    UnaryOp::Softplus,
];
const BINARY: [BinaryOp; 6] =
    [BinaryOp::Add, BinaryOp::Sub, BinaryOp::Mul, BinaryOp::Div, BinaryOp::Max, BinaryOp::Min];

fn unary_from_name(name: &str) -> Option<UnaryOp> {
    if name == "swish" {
        return Some(UnaryOp::Silu);
    }
    UNARY.into_iter().find(|u| u.name() == name)
}

macro_rules! unary_spec {
    ($name:literal, $summary:literal) => {
        OpSpec {
            name: $name,
            summary: $summary,
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Unary { op: unary_from_name($name).expect("registered unary op") }))
            },
        }
    };
}

macro_rules! binary_spec {
    ($op:expr, $name:literal, $summary:literal) => {
        OpSpec {
            name: $name,
            summary: $summary,
            inputs: &["a", "b"],
            outputs: &["out"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(Binary { op: $op })) },
        }
    };
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        unary_spec!("neg", "-x (f32, i32)"),
        unary_spec!("exp", "e^x"),
        unary_spec!("log", "natural log"),
        unary_spec!("sqrt", "square root"),
        unary_spec!("abs", "|x| (f32, i32)"),
        unary_spec!("relu", "max(x, 0), NaN kept (f32, i32)"),
        unary_spec!("sigmoid", "1 / (1 + e^-x), overflow-free"),
        unary_spec!("tanh", "hyperbolic tangent, overflow-free"),
        unary_spec!("silu", "x * sigmoid(x)"),
        unary_spec!("swish", "x * sigmoid(x) (alias of silu)"),
        unary_spec!("softplus", "log(1 + e^x), stable"),
        binary_spec!(BinaryOp::Add, "add", "a + b, broadcasting (f32, i32, u32)"),
        binary_spec!(BinaryOp::Sub, "sub", "a - b, broadcasting"),
        binary_spec!(BinaryOp::Mul, "mul", "a * b, broadcasting"),
        binary_spec!(BinaryOp::Div, "div", "a / b, broadcasting; integer x / 0 = x"),
        binary_spec!(BinaryOp::Max, "max", "elementwise maximum, NaN-propagating"),
        binary_spec!(BinaryOp::Min, "min", "elementwise minimum, NaN-propagating"),
        OpSpec {
            name: "pow",
            summary: "x^exponent (negative bases need an integral exponent)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "exponent", doc: "number (required)" }],
            build: |a: &Attrs| -> Result<OpRef> {
                let e = a.float("exponent", f64::NAN)?;
                if e.is_nan() {
                    return Err(crate::Error::Attr("pow: attribute 'exponent' is required".into()));
                }
                Ok(Arc::new(Pow { exponent: e as f32 }))
            },
        },
        OpSpec {
            name: "unary_backward",
            summary: "dx = f'(x) dy for a unary op f (inputs x, y = f(x), dy)",
            inputs: &["x", "y", "dy"],
            outputs: &["dx"],
            attrs: &[
                AttrSpec { name: "op", doc: "a unary op name, or pow (required)" },
                AttrSpec { name: "exponent", doc: "number: the exponent when op=pow" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let name = a.string("op", "")?;
                let f =
                    if name == "pow" {
                        UnaryFn::Pow(a.float("exponent", 1.0)? as f32)
                    } else {
                        UnaryFn::Op(unary_from_name(&name).ok_or_else(|| {
                            crate::Error::Attr(format!("unary_backward: op={name} is not a unary op"))
                        })?)
                    };
                Ok(Arc::new(UnaryBackward { f }))
            },
        },
        OpSpec {
            name: "maxmin_backward",
            summary: "gradients of max/min in the broadcast shape (inputs a, b, dy)",
            inputs: &["a", "b", "dy"],
            outputs: &["da", "db"],
            attrs: &[AttrSpec { name: "op", doc: "max | min (required)" }],
            build: |a: &Attrs| -> Result<OpRef> {
                let op = match a.string("op", "")?.as_str() {
                    "max" => BinaryOp::Max,
                    "min" => BinaryOp::Min,
                    other => {
                        return Err(crate::Error::Attr(format!("maxmin_backward: op={other} (expected max or min)")));
                    }
                };
                Ok(Arc::new(MaxMinBackward { op }))
            },
        },
        OpSpec {
            name: "cast",
            summary: "convert dtype (float->int truncates and saturates, NaN->0)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "to", doc: "dtype: f32, f16, u32 or i32 (required)" }],
            build: |a: &Attrs| -> Result<OpRef> {
                let to = a.string("to", "")?;
                if to.is_empty() {
                    return Err(crate::Error::Attr("cast: attribute 'to' (f32, f16, u32, i32) is required".into()));
                }
                Ok(Arc::new(Cast { to: DType::parse(&to)? }))
            },
        },
    ]
}

// -------------------------------------------------------------- samples --

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let shapes: [&[usize]; 5] = [&[7], &[1], &[0], &[3, 5, 17], &[100_003]];
    for op in UNARY {
        // WGSL lets exp/log/sqrt/division be a few ulp off; everything else is exact arithmetic around them.
        let tol = match op {
            UnaryOp::Neg | UnaryOp::Abs | UnaryOp::Relu => Tol::EXACT,
            _ => Tol::new(1e-6, 2e-5),
        };
        let (lo, hi) = match op {
            UnaryOp::Log | UnaryOp::Sqrt => (0.0, 50.0),
            _ => (-20.0, 20.0),
        };
        for (k, s) in shapes.iter().enumerate() {
            v.push(Sample {
                name: format!("{} {:?}", op.name(), s),
                op: Arc::new(Unary { op }),
                inputs: vec![uniform(*s, lo, hi, 10 + k as u64)],
                tol,
                edge_case: false,
            });
        }
        v.push(Sample {
            name: format!("{} extremes", op.name()),
            op: Arc::new(Unary { op }),
            inputs: vec![extremes()],
            tol,
            edge_case: true,
        });
        if op.int_ok() {
            let x = Tensor::from_i32([5], vec![i32::MIN, -7, 0, 7, i32::MAX]).expect("5 values");
            v.push(Sample {
                name: format!("{} i32", op.name()),
                op: Arc::new(Unary { op }),
                inputs: vec![x],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    // f16 storage: the same ops on half inputs, checked at f16's precision.
    let half = |t: Tensor| -> Tensor {
        let v = t.as_f32().expect("f32").iter().map(|&x| f16::from_bits(f32_to_f16_bits(x))).collect();
        Tensor::from_f16(t.shape().clone(), v).expect("same shape")
    };
    for op in UNARY {
        let (lo, hi) = if matches!(op, UnaryOp::Log | UnaryOp::Sqrt) { (0.0, 50.0) } else { (-8.0, 8.0) };
        for (k, s) in [vec![7usize], vec![3, 5, 17], vec![1]].into_iter().enumerate() {
            v.push(Sample {
                name: format!("{} f16 {s:?}", op.name()),
                op: Arc::new(Unary { op }),
                inputs: vec![half(uniform(s, lo, hi, 15 + k as u64))],
                tol: Tol::new(1e-3, 2e-3),
                edge_case: false,
            });
        }
        v.push(Sample {
            name: format!("{} f16 extremes", op.name()),
            op: Arc::new(Unary { op }),
            inputs: vec![half(extremes())],
            tol: Tol::new(1e-3, 2e-3),
            edge_case: true,
        });
    }
    for op in BINARY {
        for (k, (sa, sb)) in
            [(vec![7usize], vec![7usize]), (vec![3, 5], vec![5]), (vec![2, 1, 3], vec![4, 1]), (vec![9], vec![])]
                .into_iter()
                .enumerate()
        {
            v.push(Sample {
                name: format!("{} f16 {sa:?} {sb:?}", op.name()),
                op: Arc::new(Binary { op }),
                inputs: vec![half(normal(sa, 34 + k as u64)), half(uniform(sb, 0.5, 2.0, 44 + k as u64))],
                tol: Tol::new(1e-3, 2e-3),
                edge_case: false,
            });
        }
    }
    let pairs: [(&[usize], &[usize]); 9] = [
        (&[2, 1, 3, 1, 5], &[1, 4, 1, 6, 1]), // rank 5 after coalescing: the general kernel
        (&[70_000, 1], &[1, 2]),              // a dim beyond the grid limit: the general kernel
        (&[7], &[7]),
        (&[3, 5], &[5]),
        (&[2, 1, 4], &[3, 1]),
        (&[], &[4, 3]),
        (&[1], &[1]),
        (&[0, 3], &[3]),
        (&[257, 129], &[257, 1]),
    ];
    for op in BINARY {
        let tol = if op == BinaryOp::Div { Tol::new(0.0, 4e-7) } else { Tol::EXACT };
        for (k, (sa, sb)) in pairs.iter().enumerate() {
            v.push(Sample {
                name: format!("{} {:?} {:?}", op.name(), sa, sb),
                op: Arc::new(Binary { op }),
                inputs: vec![normal(*sa, 30 + k as u64), uniform(*sb, 0.5, 2.0, 40 + k as u64)],
                tol,
                edge_case: false,
            });
        }
        // Every extreme against every extreme.
        let e = extremes();
        let n = e.numel();
        let ea = e.clone().reshape([n, 1]).expect("same numel");
        let eb = e.reshape([1, n]).expect("same numel");
        v.push(Sample {
            name: format!("{} extremes", op.name()),
            op: Arc::new(Binary { op }),
            inputs: vec![ea, eb],
            tol,
            edge_case: true,
        });
        let ia = Tensor::from_i32([6], vec![i32::MIN, i32::MIN, -7, 7, i32::MAX, 5]).expect("6 values");
        let ib = Tensor::from_i32([6], vec![-1, 0, 2, -2, 1, 0]).expect("6 values");
        v.push(Sample {
            name: format!("{} i32 edges", op.name()),
            op: Arc::new(Binary { op }),
            inputs: vec![ia, ib],
            tol: Tol::EXACT,
            edge_case: true,
        });
        v.push(Sample {
            name: format!("{} i32 broadcast", op.name()),
            op: Arc::new(Binary { op }),
            inputs: vec![ints([4, 9], -1000, 1000, 50), ints([9], -5, 5, 51)],
            tol: Tol::EXACT,
            edge_case: false,
        });
        v.push(Sample {
            name: format!("{} u32", op.name()),
            op: Arc::new(Binary { op }),
            inputs: vec![uints([33], u32::MAX, 52), uints([33], 7, 53)],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    for (k, e) in [2.0f32, 3.0, 0.5, -1.0, 0.0, 2.5].into_iter().enumerate() {
        let tol = Tol::new(1e-6, 1e-5);
        let x = if e.fract() == 0.0 {
            uniform([257], -4.0, 4.0, 70 + k as u64)
        } else {
            uniform([257], 0.0, 4.0, 70 + k as u64)
        };
        v.push(Sample {
            name: format!("pow {e}"),
            op: Arc::new(Pow { exponent: e }),
            inputs: vec![x],
            tol,
            edge_case: false,
        });
        let edges = Tensor::from_f32([7], vec![0.0, -0.0, -2.0, 2.0, f32::NAN, f32::INFINITY, -3.0]).expect("7");
        v.push(Sample {
            name: format!("pow {e} edges"),
            op: Arc::new(Pow { exponent: e }),
            inputs: vec![edges],
            tol,
            edge_case: true,
        });
    }
    let fns: Vec<UnaryFn> =
        UNARY.iter().map(|&u| UnaryFn::Op(u)).chain([UnaryFn::Pow(3.0), UnaryFn::Pow(0.5)]).collect();
    for (k, f) in fns.into_iter().enumerate() {
        for shape in [vec![1usize], vec![33, 17]] {
            let (lo, hi) = match f {
                UnaryFn::Op(UnaryOp::Log | UnaryOp::Sqrt) | UnaryFn::Pow(_) => (0.1, 5.0),
                _ => (-5.0, 5.0),
            };
            let x = uniform(shape.clone(), lo, hi, 80 + k as u64);
            let y = match f {
                UnaryFn::Op(op) => Unary { op }.cpu(&[&x]),
                UnaryFn::Pow(e) => Pow { exponent: e }.cpu(&[&x]),
            }
            .expect("forward runs")
            .remove(0);
            v.push(Sample {
                name: format!("unary_backward {f:?} {shape:?}"),
                op: Arc::new(UnaryBackward { f }),
                inputs: vec![x, y, normal(shape.clone(), 90 + k as u64)],
                tol: Tol::new(1e-6, 2e-5),
                edge_case: false,
            });
        }
    }
    for op in [BinaryOp::Max, BinaryOp::Min] {
        let cases: [(&[usize], &[usize]); 3] = [(&[7], &[7]), (&[3, 5], &[5]), (&[2, 1, 4], &[3, 1])];
        for (k, (sa, sb)) in cases.iter().enumerate() {
            let out = broadcast_shape(&Shape::new(*sa), &Shape::new(*sb)).expect("broadcasts");
            // Values on a coarse grid, so ties occur and must go to a.
            let q = |t: Tensor| {
                Tensor::from_f32(
                    t.shape().clone(),
                    t.as_f32().expect("f32").iter().map(|x| (x * 2.0).round()).collect(),
                )
                .expect("same")
            };
            v.push(Sample {
                name: format!("maxmin_backward {} {sa:?} {sb:?}", op.name()),
                op: Arc::new(MaxMinBackward { op }),
                inputs: vec![q(normal(*sa, 95 + k as u64)), q(normal(*sb, 96 + k as u64)), normal(out, 97)],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    for to in DType::ALL {
        let sources = [
            ("f32", extremes()),
            ("f32 range", uniform([1001], -3e9, 3e9, 60)),
            ("i32", ints([31], i32::MIN, i32::MAX, 61)),
            ("u32", uints([31], u32::MAX, 62)),
        ];
        for (what, x) in sources {
            // Integers above 2^24 round when they become floats; WGSL does not fix the direction.
            let tol = if to.is_float() && !x.dtype().is_float() { Tol::new(0.0, 1.2e-7) } else { Tol::EXACT };
            let tol = if to == DType::F16 && !x.dtype().is_float() { Tol::new(0.0, 1e-3) } else { tol };
            v.push(Sample {
                name: format!("cast {what} -> {to}"),
                op: Arc::new(Cast { to }),
                inputs: vec![x],
                tol,
                edge_case: false,
            });
        }
        let h = Cast { to: DType::F16 }.cpu(&[&uniform([9], -70000.0, 70000.0, 63)]).expect("cast works").remove(0);
        v.push(Sample {
            name: format!("cast f16 (odd count) -> {to}"),
            op: Arc::new(Cast { to }),
            inputs: vec![h],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    v
}
