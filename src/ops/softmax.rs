//! softmax and log_softmax over one axis. Kernels: shaders/softmax.wgsl.
//!
//! Pinned: computed as exp(x - max) / sum and (x - max) - log(sum); a row with
//! a NaN, or with every element -inf, is all NaN (torch gives NaN too).

use super::kernel::{LOOP_BUDGET, u32_of};
use super::reduce::split_axis;
use super::testdata::{extremes, normal, uniform};
use super::uniforms::SoftmaxParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

#[derive(Debug, Clone)]
pub struct Softmax {
    pub axis: i64,
    pub log: bool,
}

impl Op for Softmax {
    fn name(&self) -> &'static str {
        if self.log { "log_softmax" } else { "softmax" }
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name(), inputs, 1, 1)?;
        let x = &inputs[0];
        if x.dtype != DType::F32 {
            return Err(shape_err!("{}: input x is {x}, expected f32", self.name()));
        }
        x.shape.axis(self.axis, self.name())?;
        Ok(vec![x.clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0].as_f32()?;
        let axis = inputs[0].shape().axis(self.axis, self.name())?;
        let (outer, len, inner) = split_axis(inputs[0].shape(), axis);
        let mut y = vec![0f32; x.len()];
        for o in 0..outer {
            for i in 0..inner {
                let at = |j: usize| (o * len + j) * inner + i;
                let nan = (0..len).any(|j| x[at(j)].is_nan());
                let m = (0..len).map(|j| x[at(j)]).fold(f32::NEG_INFINITY, f32::max);
                let s: f64 = (0..len).map(|j| ((x[at(j)] - m) as f64).exp()).sum();
                for j in 0..len {
                    let d = (x[at(j)] - m) as f64;
                    y[at(j)] = if nan || m == f32::NEG_INFINITY {
                        f32::NAN
                    } else if self.log {
                        (d - s.ln()) as f32
                    } else {
                        (d.exp() / s) as f32
                    };
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let axis = cx.inputs[0].shape.axis(self.axis, self.name())?;
        let (outer, len, inner) = split_axis(&cx.inputs[0].shape, axis);
        let rows = outer * inner;
        u32_of(cx.inputs[0].numel(), "elements")?;
        check_row_len(self.name(), len)?;
        Ok(vec![
            Dispatch::new("softmax", "softmax_rows")
                .constant("LOG", if self.log { 1.0 } else { 0.0 })
                .uniforms(SoftmaxParams {
                    len: u32_of(len, "axis length")?,
                    inner: u32_of(inner.max(1), "inner")?,
                    n_rows: u32_of(rows, "rows")?,
                    _pad: 0,
                })
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(cx.grid(rows, 256)),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        5.0 * inputs[0].numel() as f64
    }
    fn backward(
        &self,
        g: &mut Graph,
        _inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        Ok(vec![Some(g.apply1(Arc::new(SoftmaxBackward { axis: self.axis, log: self.log }), &[outputs[0], dy])?)])
    }
}

/// One invocation walks its row three times: rows must fit the loop budget.
fn check_row_len(op: &str, len: usize) -> Result<()> {
    let max = LOOP_BUDGET / 3;
    if len > max {
        return Err(shape_err!(
            "{op}: rows of {len} exceed the GPU kernel's {max} (the loop budget of kernel.rs); split the axis"
        ));
    }
    Ok(())
}

/// The backward of softmax / log_softmax from the forward's output y and dy.
#[derive(Debug, Clone)]
pub struct SoftmaxBackward {
    pub axis: i64,
    pub log: bool,
}

impl Op for SoftmaxBackward {
    fn name(&self) -> &'static str {
        "softmax_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("softmax_backward", inputs, 2, 2)?;
        if inputs[0].dtype != DType::F32 || inputs[0] != inputs[1] {
            return Err(shape_err!(
                "softmax_backward: y and dy must be f32 of one shape, got {} and {}",
                inputs[0],
                inputs[1]
            ));
        }
        inputs[0].shape.axis(self.axis, "softmax_backward")?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (y, g) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let axis = inputs[0].shape().axis(self.axis, "softmax_backward")?;
        let (outer, len, inner) = split_axis(inputs[0].shape(), axis);
        let mut dx = vec![0f32; y.len()];
        for o in 0..outer {
            for i in 0..inner {
                let at = |j: usize| (o * len + j) * inner + i;
                let s: f64 =
                    (0..len).map(|j| if self.log { g[at(j)] as f64 } else { (g[at(j)] * y[at(j)]) as f64 }).sum();
                for j in 0..len {
                    let (yv, gv) = (y[at(j)] as f64, g[at(j)] as f64);
                    dx[at(j)] = if self.log { gv - yv.exp() * s } else { yv * (gv - s) } as f32;
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let axis = cx.inputs[0].shape.axis(self.axis, "softmax_backward")?;
        let (outer, len, inner) = split_axis(&cx.inputs[0].shape, axis);
        let rows = outer * inner;
        check_row_len("softmax_backward", len)?;
        Ok(vec![
            Dispatch::new("softmax", "softmax_backward_rows")
                .constant("LOG", if self.log { 1.0 } else { 0.0 })
                .uniforms(SoftmaxParams {
                    len: u32_of(len, "axis length")?,
                    inner: u32_of(inner.max(1), "inner")?,
                    n_rows: u32_of(rows, "rows")?,
                    _pad: 0,
                })
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(rows, 256)),
        ])
    }
}

impl Graph {
    pub fn softmax(&mut self, x: ValueId, axis: i64) -> Result<ValueId> {
        self.apply1(Arc::new(Softmax { axis, log: false }), &[x])
    }
    pub fn log_softmax(&mut self, x: ValueId, axis: i64) -> Result<ValueId> {
        self.apply1(Arc::new(Softmax { axis, log: true }), &[x])
    }
}

const ATTRS: &[AttrSpec] = &[AttrSpec { name: "axis", doc: "integer = -1" }];

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "softmax_backward",
            summary: "backward of softmax / log_softmax from y and dy",
            inputs: &["y", "dy"],
            outputs: &["dx"],
            attrs: &[
                AttrSpec { name: "axis", doc: "integer = -1" },
                AttrSpec { name: "log", doc: "bool = false (true: log_softmax)" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(SoftmaxBackward { axis: a.int("axis", -1)?, log: a.bool("log", false)? }))
            },
        },
        OpSpec {
            name: "softmax",
            summary: "exp(x - max) / sum over an axis",
            inputs: &["x"],
            outputs: &["y"],
            attrs: ATTRS,
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Softmax { axis: a.int("axis", -1)?, log: false })) },
        },
        OpSpec {
            name: "log_softmax",
            summary: "x - max - log(sum exp(x - max)) over an axis",
            inputs: &["x"],
            outputs: &["y"],
            attrs: ATTRS,
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Softmax { axis: a.int("axis", -1)?, log: true })) },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    for log in [false, true] {
        for (k, (shape, axis)) in [(vec![7usize], 0i64), (vec![3, 10], -1), (vec![2, 5, 3], 1)].into_iter().enumerate()
        {
            let x = normal(shape.clone(), 420 + k as u64);
            let y = Softmax { axis, log }.cpu(&[&x]).expect("softmax").remove(0);
            v.push(Sample {
                name: format!("softmax_backward {shape:?} axis={axis} log={log}"),
                op: Arc::new(SoftmaxBackward { axis, log }),
                inputs: vec![y, normal(shape, 430 + k as u64)],
                tol: Tol::new(1e-6, 1e-5),
                edge_case: false,
            });
        }
    }
    for log in [false, true] {
        let cases: [(&[usize], i64); 6] =
            [(&[7], 0), (&[1], 0), (&[3, 10], -1), (&[3, 10], 0), (&[2, 5, 3], 1), (&[1000, 37], 1)];
        for (k, (s, axis)) in cases.iter().enumerate() {
            v.push(Sample {
                name: format!("{} {s:?} axis={axis}", if log { "log_softmax" } else { "softmax" }),
                op: Arc::new(Softmax { axis: *axis, log }),
                inputs: vec![normal(*s, 400 + k as u64)],
                tol: Tol::new(1e-6, 1e-5),
                edge_case: false,
            });
        }
        v.push(Sample {
            name: format!("{} large logits", if log { "log_softmax" } else { "softmax" }),
            op: Arc::new(Softmax { axis: -1, log }),
            inputs: vec![uniform([4, 33], -1e4, 1e4, 410)],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: true,
        });
        let e = extremes();
        let n = e.numel();
        v.push(Sample {
            name: format!("{} extremes", if log { "log_softmax" } else { "softmax" }),
            op: Arc::new(Softmax { axis: 0, log }),
            inputs: vec![e.reshape([n, 1]).expect("same")],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: true,
        });
        let neg_inf = Tensor::from_f32(
            [2, 3],
            vec![f32::NEG_INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY, 0.0, f32::NEG_INFINITY, 1.0],
        )
        .expect("6");
        v.push(Sample {
            name: format!("{} -inf rows", if log { "log_softmax" } else { "softmax" }),
            op: Arc::new(Softmax { axis: 1, log }),
            inputs: vec![neg_inf],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: true,
        });
    }
    v
}
