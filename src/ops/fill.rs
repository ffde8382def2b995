//! Tensors from attributes alone: `fill` (every element `value`) and
//! `arange` (start + i * step). Kernels: shaders/fill.wgsl.
//!
//! Pinned: float arange computes start + f32(i) * step in f32 (not by repeated
//! addition); integer arange wraps.

use super::codes::DTypeCode;
use super::kernel::u32_of;
use super::uniforms::FillParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Data, Shape, Tensor, TensorInfo, f32_to_f16_bits};
use crate::{Error, Result};
use half::f16;
use std::sync::Arc;

/// The bits of `v` in dtype `d` (the low half for f16).
fn bits_of(v: f64, d: DType) -> u32 {
    match d {
        DType::F32 => (v as f32).to_bits(),
        DType::F16 => f32_to_f16_bits(v as f32) as u32,
        DType::U32 => v as u32,
        DType::I32 => (v as i32) as u32,
    }
}

#[derive(Debug, Clone)]
pub struct Fill {
    pub value: f64,
    pub dtype: DType,
    pub shape: Shape,
}

impl Op for Fill {
    fn name(&self) -> &'static str {
        "fill"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("fill", inputs, 0, 0)?;
        Ok(vec![TensorInfo::new(self.dtype, self.shape.clone())])
    }
    fn cpu(&self, _inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let n = self.shape.numel();
        let b = bits_of(self.value, self.dtype);
        let data = match self.dtype {
            DType::F32 => Data::F32(vec![f32::from_bits(b); n]),
            DType::F16 => Data::F16(vec![f16::from_bits(b as u16); n]),
            DType::U32 => Data::U32(vec![b; n]),
            DType::I32 => Data::I32(vec![b as i32; n]),
        };
        Ok(vec![Tensor::new(self.shape.clone(), data)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = self.shape.numel();
        let b = bits_of(self.value, self.dtype);
        let (words, word) = if self.dtype == DType::F16 { (n.div_ceil(2), b | (b << 16)) } else { (n, b) };
        Ok(vec![
            Dispatch::new("fill", "fill_main")
                .uniforms(FillParams {
                    n_words: u32_of(words, "words")?,
                    n: u32_of(n, "elements")?,
                    word,
                    start_bits: 0,
                    step_bits: 0,
                })
                .write(Slot::Out(0))
                .groups(cx.grid(words, 256)),
        ])
    }
    fn elementwise(&self) -> Option<super::fused::Elementwise> {
        Some(super::fused::Elementwise::Constant(self.value))
    }
}

#[derive(Debug, Clone)]
pub struct Arange {
    pub start: f64,
    pub step: f64,
    pub n: usize,
    pub dtype: DType,
}

impl Op for Arange {
    fn name(&self) -> &'static str {
        "arange"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("arange", inputs, 0, 0)?;
        Ok(vec![TensorInfo::new(self.dtype, [self.n])])
    }
    fn cpu(&self, _inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (s, d) = (self.start as f32, self.step as f32);
        let f = |i: usize| s + i as f32 * d;
        let (si, di) = (bits_of(self.start, self.dtype), bits_of(self.step, self.dtype));
        let int = |i: usize| si.wrapping_add((i as u32).wrapping_mul(di));
        let data = match self.dtype {
            DType::F32 => Data::F32((0..self.n).map(f).collect()),
            DType::F16 => Data::F16((0..self.n).map(|i| f16::from_bits(f32_to_f16_bits(f(i)))).collect()),
            DType::U32 => Data::U32((0..self.n).map(int).collect()),
            DType::I32 => Data::I32((0..self.n).map(|i| int(i) as i32).collect()),
        };
        Ok(vec![Tensor::new([self.n], data)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let words = if self.dtype == DType::F16 { self.n.div_ceil(2) } else { self.n };
        // f16 output is computed in f32, so its start/step travel as f32 bits.
        let bits_dtype = if self.dtype == DType::F16 { DType::F32 } else { self.dtype };
        let params = FillParams {
            n_words: u32_of(words, "words")?,
            n: u32_of(self.n, "elements")?,
            word: 0,
            start_bits: bits_of(self.start, bits_dtype),
            step_bits: bits_of(self.step, bits_dtype),
        };
        Ok(vec![
            Dispatch::new("fill", "arange_main")
                .code("DST", DTypeCode::from(self.dtype))
                .uniforms(params)
                .write(Slot::Out(0))
                .groups(cx.grid(words, 256)),
        ])
    }
}

impl Graph {
    /// A constant tensor (computed on the device, no upload).
    pub fn fill(&mut self, value: f64, dtype: DType, shape: impl Into<Shape>) -> Result<ValueId> {
        self.apply1(Arc::new(Fill { value, dtype, shape: shape.into() }), &[])
    }
    pub fn arange(&mut self, start: f64, step: f64, n: usize, dtype: DType) -> Result<ValueId> {
        self.apply1(Arc::new(Arange { start, step, n, dtype }), &[])
    }
}

fn dtype_attr(a: &Attrs) -> Result<DType> {
    DType::parse(&a.string("dtype", "f32")?)
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "fill",
            summary: "a tensor with every element equal to value",
            inputs: &[],
            outputs: &["out"],
            attrs: &[
                AttrSpec { name: "shape", doc: "list of dims (required; empty list not expressible: use 1)" },
                AttrSpec { name: "value", doc: "number = 0" },
                AttrSpec { name: "dtype", doc: "f32 | f16 | u32 | i32 = f32" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let dims = a.ints("shape", &[])?;
                if dims.is_empty() || dims.iter().any(|&d| d < 0) {
                    return Err(Error::Attr("fill: attribute 'shape' (non-negative dims) is required".into()));
                }
                let shape = Shape::new(dims.into_iter().map(|d| d as usize).collect::<Vec<_>>());
                Ok(Arc::new(Fill { value: a.float("value", 0.0)?, dtype: dtype_attr(a)?, shape }))
            },
        },
        OpSpec {
            name: "arange",
            summary: "start + i * step for i in 0..n",
            inputs: &[],
            outputs: &["out"],
            attrs: &[
                AttrSpec { name: "n", doc: "integer (required)" },
                AttrSpec { name: "start", doc: "number = 0" },
                AttrSpec { name: "step", doc: "number = 1" },
                AttrSpec { name: "dtype", doc: "f32 | f16 | u32 | i32 = f32" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let n = a.int("n", -1)?;
                if n < 0 {
                    return Err(Error::Attr("arange: attribute 'n' (a non-negative count) is required".into()));
                }
                Ok(Arc::new(Arange {
                    start: a.float("start", 0.0)?,
                    step: a.float("step", 1.0)?,
                    n: n as usize,
                    dtype: dtype_attr(a)?,
                }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    for dtype in DType::ALL {
        for (value, shape) in [(1.5, vec![7usize]), (-3.0, vec![2, 3, 5]), (0.0, vec![0]), (7.0, vec![1])] {
            v.push(Sample {
                name: format!("fill {value} {dtype} {shape:?}"),
                op: Arc::new(Fill { value, dtype, shape: Shape::new(shape) }),
                inputs: vec![],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
        for (start, step, n) in [(0.0, 1.0, 10), (-2.5, 0.25, 1001), (5.0, -3.0, 3), (0.0, 1.0, 0)] {
            let float_tol = Tol::new(1e-6, 1e-6); // the GPU may fuse i * step + start
            v.push(Sample {
                name: format!("arange {start} {step} {n} {dtype}"),
                op: Arc::new(Arange { start, step, n, dtype }),
                inputs: vec![],
                tol: if dtype == DType::F32 { float_tol } else { Tol::EXACT },
                edge_case: false,
            });
        }
    }
    v
}
