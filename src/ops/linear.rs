//! `linear`: y = x W^T + b (torch.nn.functional.linear), x [.., in],
//! W [out, in], b [out] optional. The matmul kernels (transpose_b) then the
//! bias in place (shaders/linear.wgsl).

use super::kernel::u32_of;
use super::matmul::Matmul;
use super::testdata::normal;
use super::uniforms::LinearParams;
use super::{Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Linear;

/// (rows, in, out) of x [.., in] and W [out, in].
fn dims(inputs: &[TensorInfo]) -> Result<(usize, usize, usize)> {
    expect_inputs("linear", inputs, 2, 3)?;
    let (x, w) = (&inputs[0], &inputs[1]);
    if x.dtype != DType::F32 || w.dtype != DType::F32 || x.shape.rank() < 1 || w.shape.rank() != 2 {
        return Err(shape_err!("linear: x must be f32 [.., in] and weight f32 [out, in], got {x} and {w}"));
    }
    let inn = *x.shape.dims().last().expect("rank >= 1");
    let (out, win) = (w.shape.dims()[0], w.shape.dims()[1]);
    if win != inn {
        return Err(shape_err!("linear: x {} has {inn} features but weight {} takes {win}", x.shape, w.shape));
    }
    if let Some(b) = inputs.get(2)
        && (b.dtype != DType::F32 || b.shape.dims() != [out])
    {
        return Err(shape_err!("linear: bias is {b}, expected f32[{out}]"));
    }
    Ok((x.numel() / inn.max(1), inn, out))
}

impl Op for Linear {
    fn name(&self) -> &'static str {
        "linear"
    }
    /// f16 storage (inference): all float inputs f16, computed in f32, output f16.
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let half = super::half::is_f16("linear", inputs)?;
        let f = super::half::as_f32(inputs);
        let (_, _, out) = dims(&f)?;
        let mut d = inputs[0].shape.dims().to_vec();
        *d.last_mut().expect("rank >= 1") = out;
        let outs = vec![TensorInfo::new(DType::F32, d)];
        Ok(if half { super::half::outputs_f16(outs) } else { outs })
    }
    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        if super::half::is_f16("linear", inputs).unwrap_or(false) {
            return super::half::scratch(self, inputs, outputs);
        }
        // The matmul's own (a transposed weight, split-K partial sums).
        match dims(inputs) {
            Ok((rows, inn, out)) => {
                let (a, y) = (TensorInfo::new(DType::F32, [rows, inn]), TensorInfo::new(DType::F32, [rows, out]));
                Matmul { transpose_a: false, transpose_b: true, plain: false }.scratch(&[a, inputs[1].clone()], &[y])
            }
            Err(_) => Vec::new(),
        }
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        if super::half::is_f16("linear", &infos)? {
            return super::half::cpu(self, inputs);
        }
        let (rows, inn, out) = dims(&infos)?;
        let (x, w) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let b = match inputs.get(2) {
            Some(t) => Some(t.as_f32()?),
            None => None,
        };
        let mut y = vec![0f32; rows * out];
        for r in 0..rows {
            for o in 0..out {
                let dot: f64 = (0..inn).map(|i| x[r * inn + i] as f64 * w[o * inn + i] as f64).sum();
                y[r * out + o] = (dot + b.map_or(0.0, |b| b[o] as f64)) as f32;
            }
        }
        Ok(vec![Tensor::from_f32(self.infer(&infos)?.remove(0).shape, y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        if super::half::is_f16("linear", cx.inputs)? {
            return super::half::encode(self, cx);
        }
        let (rows, inn, out) = dims(cx.inputs)?;
        let mm = Matmul { transpose_a: false, transpose_b: true, plain: false };
        let a = TensorInfo::new(DType::F32, [rows, inn]);
        let y = TensorInfo::new(DType::F32, [rows, out]);
        let mut v = mm.encode(&EncodeCtx {
            inputs: &[a, cx.inputs[1].clone()],
            outputs: std::slice::from_ref(&y),
            caps: cx.caps,
        })?;
        if cx.inputs.len() == 3 && rows * out > 0 {
            let groups = super::kernel::row_grid_3d(rows, out, cx.caps.max_workgroups_per_dim)?;
            let p = LinearParams { rows: u32_of(rows, "rows")?, cols: u32_of(out, "features")?, _p0: 0, _p1: 0 };
            v.push(
                Dispatch::new("linear", "linear_bias").uniforms(p).read(Slot::In(2)).write(Slot::Out(0)).groups(groups),
            );
        }
        Ok(v)
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        dims(&super::half::as_f32(inputs)).map_or(0.0, |(r, i, o)| 2.0 * (r * i * o) as f64)
    }
    /// dx = dy W, dW = dy^T x (rows flattened), db = dy summed over rows.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None; inputs.len()]) };
        if g.dtype(inputs[0]) == DType::F16 {
            return Err(crate::Error::Invalid("linear: f16 storage is for inference; train in f32".into()));
        }
        let (x, w) = (inputs[0], inputs[1]);
        let infos: Vec<TensorInfo> = inputs.iter().map(|&v| g.info(v).clone()).collect();
        let (rows, inn, out) = dims(&infos)?;
        let dx = g.matmul(dy, w)?;
        let dy2 = g.reshape(dy, &[rows as i64, out as i64])?;
        let x2 = g.reshape(x, &[rows as i64, inn as i64])?;
        let dw = g.matmul_t(dy2, x2, true, false)?;
        let mut v = vec![Some(dx), Some(dw)];
        if inputs.len() == 3 {
            v.push(Some(g.sum(dy2, 0, false)?));
        }
        Ok(v)
    }
}

impl Graph {
    /// x W^T + b.
    pub fn linear(&mut self, x: ValueId, weight: ValueId, bias: Option<ValueId>) -> Result<ValueId> {
        let ins: Vec<ValueId> = [x, weight].into_iter().chain(bias).collect();
        self.apply1(Arc::new(Linear), &ins)
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![OpSpec {
        name: "linear",
        summary: "x @ W^T + b (W [out, in], PyTorch's layout)",
        inputs: &["x", "weight", "bias?"],
        outputs: &["y"],
        attrs: &[],
        build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(Linear)) },
    }]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let cases: [(&[usize], usize, bool); 6] = [
        (&[1, 1], 1, true),
        (&[8, 64], 10, true),
        (&[3, 5, 7], 12, false),
        (&[33, 17], 130, true),
        (&[1, 1024], 100, true),
        (&[0, 4], 3, true),
    ];
    for (k, (xs, out, bias)) in cases.iter().enumerate() {
        let inn = *xs.last().expect("rank >= 1");
        let mut inputs = vec![normal(*xs, 1200 + k as u64), normal([*out, inn], 1210 + k as u64)];
        if *bias {
            inputs.push(normal([*out], 1220 + k as u64));
        }
        let half: Vec<Tensor> = inputs
            .iter()
            .map(|t| super::half::cpu(&super::elementwise::Cast { to: DType::F16 }, &[t]).expect("cast").remove(0))
            .collect();
        v.push(Sample {
            name: format!("linear x{xs:?} out={out} bias={bias}"),
            op: Arc::new(Linear),
            inputs,
            tol: Tol::new(1e-5 * (inn as f64).sqrt(), 1e-5),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("linear f16 x{xs:?} out={out} bias={bias}"),
            op: Arc::new(Linear),
            inputs: half,
            tol: Tol::new(1e-3 * (inn as f64).sqrt(), 2e-3),
            edge_case: false,
        });
    }
    v
}
