//! `se_gate`: the squeeze and the excitation of a Squeeze-and-Excitation
//! block (Hu et al. 2018) in one kernel: pooled = mean_hw(x) and gate =
//! sigmoid(W2 relu(W1 pooled + b1) + b2) for x [N, C, H, W], W1 [S, C, 1, 1],
//! b1 [S], W2 [C, S, 1, 1], b2 [C] (torchvision's fc1 / fc2 1x1
//! convolutions); the block's output x * gate stays an elementwise node that
//! fuses with the residual add after it. Unfused, the gate is a pooling, two
//! 1x1 convolutions and two bias + activation kernels forward and six kernels
//! backward; FusionVAE has 19 SE blocks per training step, each on a few
//! dozen numbers (N = 48, C = 16, S = 4), so those dispatches cost far more
//! than their arithmetic. `se_gate_backward` computes every gradient in two
//! dispatches (per sample, then per weight). Kernels: shaders/se.wgsl.
//!
//! Pinned: relu keeps NaN; sigmoid as the elementwise op's (overflow-free);
//! the weight gradients sum over the samples in order. Sizes beyond
//! `SeGate::fits` are refused; `nn::SqueezeExcitation` then builds the
//! unfused chain.

use super::elementwise::sigmoid_ref;
use super::kernel::{LOOP_BUDGET, u32_of};
use super::testdata::normal;
use super::uniforms::SeParams;
use super::{Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

/// Lanes per workgroup of the kernels (SE_WG in shaders/se.wgsl).
const SE_LANES: usize = 64;

/// (N, C, S) after checking W1 [S, C, 1, 1], b1 [S], W2 [C, S, 1, 1], b2 [C]
/// at inputs 1..5 against C.
fn weight_dims(op: &str, inputs: &[TensorInfo], n: usize, c: usize) -> Result<(usize, usize, usize)> {
    let w1 = &inputs[1];
    let wd = w1.shape.dims();
    if w1.dtype != DType::F32 || wd.len() != 4 || wd[1] != c || wd[2] != 1 || wd[3] != 1 {
        return Err(shape_err!("{op}: fc1 weight is {w1}, expected f32 [S, {c}, 1, 1]"));
    }
    let s = wd[0];
    let want =
        [TensorInfo::new(DType::F32, [s]), TensorInfo::new(DType::F32, [c, s, 1, 1]), TensorInfo::new(DType::F32, [c])];
    for (k, (got, what)) in inputs[2..5].iter().zip(["fc1 bias", "fc2 weight", "fc2 bias"]).enumerate() {
        if *got != want[k] {
            return Err(shape_err!("{op}: {what} is {got}, expected {}", want[k]));
        }
    }
    Ok((n, c, s))
}

/// (N, C, H W, S) of se_gate's inputs.
fn gate_dims(inputs: &[TensorInfo]) -> Result<(usize, usize, usize, usize)> {
    let x = &inputs[0];
    let d = x.shape.dims();
    if x.dtype != DType::F32 || d.len() != 4 {
        return Err(shape_err!("se_gate: x is {x}, expected f32 [N, C, H, W]"));
    }
    let (n, c, hw) = (d[0], d[1], d[2] * d[3]);
    let (_, _, s) = weight_dims("se_gate", inputs, n, c)?;
    if !SeGate::fits(n, c, s, hw) {
        return Err(shape_err!(
            "se_gate: N = {n}, C = {c}, S = {s}, H W = {hw} is beyond the fused kernels (C, S <= {}, C S <= {}, loops \
                within the budget); use the unfused layers",
            SeGate::MAX_CHANNELS,
            SeGate::MAX_WEIGHTS
        ));
    }
    Ok((n, c, hw, s))
}

/// The excitation of one sample: the hidden units (after relu) and the gate.
fn excite(p: &[f32], w1: &[f32], b1: &[f32], w2: &[f32], b2: &[f32], c: usize, s: usize) -> (Vec<f32>, Vec<f32>) {
    let relu = |u: f32| if u < 0.0 { 0.0 } else { u };
    let h: Vec<f32> = (0..s).map(|j| relu((0..c).fold(0.0f32, |a, i| a + w1[j * c + i] * p[i]) + b1[j])).collect();
    let gate = (0..c).map(|i| sigmoid_ref((0..s).fold(0.0f32, |a, j| a + w2[i * s + j] * h[j]) + b2[i])).collect();
    (h, gate)
}

/// (gate, pooled), each [N, C, 1, 1]: one workgroup per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeGate;

impl SeGate {
    /// The most channels and hidden units (workgroup arrays), and weights per layer.
    pub const MAX_CHANNELS: usize = 1024;
    pub const MAX_WEIGHTS: usize = 4096;

    /// Whether the fused kernels take these sizes (their loops stay under
    /// the loop budget); otherwise SE blocks use the unfused layers.
    pub fn fits(n: usize, c: usize, s: usize, hw: usize) -> bool {
        let cs = c * s;
        let lanes = |k: usize| k.div_ceil(SE_LANES);
        let forward = c.next_multiple_of(16) * lanes(hw) + c.div_ceil(16) * 64 + lanes(s) * c + lanes(c) * s;
        let backward = (4 * cs + 2 * c + 2 * s).max(n);
        n > 0
            && c > 0
            && s > 0
            && hw > 0
            && c <= Self::MAX_CHANNELS
            && s <= Self::MAX_CHANNELS
            && cs <= Self::MAX_WEIGHTS
            && forward.max(backward) + 16 <= LOOP_BUDGET
    }
}

fn params(n: usize, c: usize, s: usize, hw: usize) -> Result<SeParams> {
    Ok(SeParams { n: u32_of(n, "batch")?, c: c as u32, s: s as u32, hw: u32_of(hw, "pixels")? })
}

impl Op for SeGate {
    fn name(&self) -> &'static str {
        "se_gate"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("se_gate", inputs, 5, 5)?;
        let (n, c, _, _) = gate_dims(inputs)?;
        let per = TensorInfo::new(DType::F32, [n, c, 1, 1]);
        Ok(vec![per.clone(), per])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let (n, c, hw, s) = gate_dims(&infos)?;
        let [x, w1, b1, w2, b2] = [0, 1, 2, 3, 4].map(|k| inputs[k].as_f32());
        let (x, w1, b1, w2, b2) = (x?, w1?, b1?, w2?, b2?);
        let pooled: Vec<f32> =
            (0..n * c).map(|e| (x[e * hw..][..hw].iter().map(|&v| v as f64).sum::<f64>() / hw as f64) as f32).collect();
        let mut gate = Vec::with_capacity(n * c);
        for k in 0..n {
            gate.extend(excite(&pooled[k * c..][..c], w1, b1, w2, b2, c, s).1);
        }
        Ok(vec![Tensor::from_f32([n, c, 1, 1], gate)?, Tensor::from_f32([n, c, 1, 1], pooled)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, hw, s) = gate_dims(cx.inputs)?;
        let mut d = Dispatch::new("se", "se_gate").uniforms(params(n, c, s, hw)?);
        for k in 0..5 {
            d = d.read(Slot::In(k));
        }
        Ok(vec![d.write(Slot::Out(0)).write(Slot::Out(1)).groups(cx.grid(n * SE_LANES, SE_LANES as u32))])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        gate_dims(inputs).map_or(0.0, |(n, c, hw, s)| (n * c * hw + 4 * n * c * s) as f64)
    }
    /// d x = expand(d pooled / (H W)), where d pooled comes from the gate
    /// (`se_gate_backward`) and from any other use of the pooled output.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let x_shape = g.shape(inputs[0]).clone();
        let mut grads = vec![None; 5];
        let mut d_pooled = d[1];
        if let Some(dg) = d[0] {
            let ins = [outputs[1], inputs[1], inputs[2], inputs[3], inputs[4], dg];
            let v = g.apply(Arc::new(SeGateBackward), &ins)?;
            d_pooled = Some(match d_pooled {
                Some(other) => g.add(v[0], other)?,
                None => v[0],
            });
            for k in 1..5 {
                grads[k] = Some(v[k]);
            }
        }
        if let Some(dp) = d_pooled {
            let inv = g.scalar(1.0 / (x_shape.dims()[2] * x_shape.dims()[3]) as f64)?;
            let scaled = g.mul(dp, inv)?;
            grads[0] = Some(g.expand(scaled, &x_shape)?);
        }
        Ok(grads)
    }
}

/// Every gradient of the gate from d gate [N, C, 1, 1]: (d pooled, d W1,
/// d b1, d W2, d b2). Two dispatches: a lane per sample (the hidden units,
/// the pre-activation gradients into scratch, d pooled), then a lane per
/// weight (sums over the samples in order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeGateBackward;

fn backward_dims(inputs: &[TensorInfo]) -> Result<(usize, usize, usize)> {
    let p = &inputs[0];
    let d = p.shape.dims();
    if p.dtype != DType::F32 || d.len() != 4 || d[2] != 1 || d[3] != 1 {
        return Err(shape_err!("se_gate_backward: pooled is {p}, expected f32 [N, C, 1, 1]"));
    }
    let (n, c, s) = weight_dims("se_gate_backward", inputs, d[0], d[1])?;
    if inputs[5] != inputs[0] {
        return Err(shape_err!("se_gate_backward: d gate is {}, expected {}", inputs[5], inputs[0]));
    }
    if !SeGate::fits(n, c, s, 1) {
        return Err(shape_err!("se_gate_backward: N = {n}, C = {c}, S = {s} is beyond the fused kernels"));
    }
    Ok((n, c, s))
}

impl Op for SeGateBackward {
    fn name(&self) -> &'static str {
        "se_gate_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("se_gate_backward", inputs, 6, 6)?;
        backward_dims(inputs)?;
        Ok(inputs[..5].to_vec())
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let (n, c, s) = (inputs[0].shape.dims()[0], inputs[0].shape.dims()[1], inputs[1].shape.dims()[0]);
        // Per sample: the hidden units h [S], their gradient dz1 [S], the gate's pre-activation gradient dz2 [C].
        vec![TensorInfo::new(DType::F32, [(n * (2 * s + c)).max(1)])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let (n, c, s) = backward_dims(&infos)?;
        let [p, w1, b1, w2, b2, dg] = [0, 1, 2, 3, 4, 5].map(|k| inputs[k].as_f32());
        let (p, w1, b1, w2, b2, dg) = (p?, w1?, b1?, w2?, b2?, dg?);
        let (mut h, mut dz1, mut dz2, mut dp) =
            (vec![0f32; n * s], vec![0f32; n * s], vec![0f32; n * c], vec![0f32; n * c]);
        for k in 0..n {
            // The gate again: nothing but the pooled features is kept from the forward pass.
            let (hk, gate) = excite(&p[k * c..][..c], w1, b1, w2, b2, c, s);
            for i in 0..c {
                dz2[k * c + i] = dg[k * c + i] * (gate[i] * (1.0 - gate[i]));
            }
            for j in 0..s {
                let dh = (0..c).fold(0.0f32, |a, i| a + w2[i * s + j] * dz2[k * c + i]);
                // relu' from the hidden unit: 1 where it is positive.
                dz1[k * s + j] = if hk[j] > 0.0 { dh } else { 0.0 };
                h[k * s + j] = hk[j];
            }
            for i in 0..c {
                dp[k * c + i] = (0..s).fold(0.0f32, |a, j| a + w1[j * c + i] * dz1[k * s + j]);
            }
        }
        let sum_n = |f: &dyn Fn(usize) -> f32| (0..n).fold(0.0f32, |a, k| a + f(k));
        let dw1: Vec<f32> = (0..s * c).map(|e| sum_n(&|k| dz1[k * s + e / c] * p[k * c + e % c])).collect();
        let db1: Vec<f32> = (0..s).map(|j| sum_n(&|k| dz1[k * s + j])).collect();
        let dw2: Vec<f32> = (0..c * s).map(|e| sum_n(&|k| dz2[k * c + e / s] * h[k * s + e % s])).collect();
        let db2: Vec<f32> = (0..c).map(|i| sum_n(&|k| dz2[k * c + i])).collect();
        Ok(vec![
            Tensor::from_f32([n, c, 1, 1], dp)?,
            Tensor::from_f32([s, c, 1, 1], dw1)?,
            Tensor::from_f32([s], db1)?,
            Tensor::from_f32([c, s, 1, 1], dw2)?,
            Tensor::from_f32([c], db2)?,
        ])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, s) = backward_dims(cx.inputs)?;
        let p = params(n, c, s, 1)?;
        let mut samples = Dispatch::new("se", "se_backward_samples").uniforms(p);
        for k in 0..6 {
            samples = samples.read(Slot::In(k));
        }
        let samples = samples.write(Slot::Out(0)).write(Slot::Scratch(0)).groups(cx.grid(n, SE_LANES as u32));
        let weights = Dispatch::new("se", "se_backward_weights")
            .uniforms(p)
            .read(Slot::In(0))
            .read(Slot::Scratch(0))
            .write(Slot::Out(1))
            .write(Slot::Out(2))
            .write(Slot::Out(3))
            .write(Slot::Out(4))
            .groups(cx.grid(2 * c * s + s + c, SE_LANES as u32));
        Ok(vec![samples, weights])
    }
}

impl Graph {
    /// (gate, pooled) of an SE block: pooled = mean_hw(x) and gate =
    /// sigmoid(W2 relu(W1 pooled + b1) + b2), each [N, C, 1, 1].
    pub fn se_gate(
        &mut self,
        x: ValueId,
        w1: ValueId,
        b1: ValueId,
        w2: ValueId,
        b2: ValueId,
    ) -> Result<(ValueId, ValueId)> {
        let v = self.apply(Arc::new(SeGate), &[x, w1, b1, w2, b2])?;
        Ok((v[0], v[1]))
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "se_gate",
            summary: "SE squeeze + excitation: pooled = mean_hw(x), gate = sigmoid(W2 relu(W1 pooled + b1) + b2); W1 \
                [S,C,1,1], W2 [C,S,1,1]",
            inputs: &["x", "fc1_weight", "fc1_bias", "fc2_weight", "fc2_bias"],
            outputs: &["gate", "pooled"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(SeGate)) },
        },
        OpSpec {
            name: "se_gate_backward",
            summary: "the gradients of se_gate's gate (d pooled, d W1, d b1, d W2, d b2) from d gate",
            inputs: &["pooled", "fc1_weight", "fc1_bias", "fc2_weight", "fc2_bias", "d_gate"],
            outputs: &["d_pooled", "d_fc1_weight", "d_fc1_bias", "d_fc2_weight", "d_fc2_bias"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(SeGateBackward)) },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // FusionVAE's shapes, one sample, a wide layer, 4x4 maps and negative
    // biases (many hidden units at 0: relu's zero gradient).
    for (k, (n, c, hw, s, bias)) in [
        (48usize, 16usize, [16usize, 16usize], 4usize, 0.0f32),
        (1, 8, [3, 5], 2, 0.0),
        (70, 64, [8, 8], 16, 0.0),
        (16, 16, [4, 4], 4, -1.5),
        (2, 8, [32, 32], 4, 0.0),
        (3, 6, [2, 3], 3, -0.3),
    ]
    .into_iter()
    .enumerate()
    {
        let seed = 1900 + 10 * k as u64;
        let b1: Vec<f32> = normal([s], seed + 2).as_f32().expect("f32").iter().map(|x| x + bias).collect();
        let weights = vec![
            normal([s, c, 1, 1], seed + 1),
            Tensor::from_f32([s], b1).expect("s"),
            normal([c, s, 1, 1], seed + 3),
            normal([c], seed + 4),
        ];
        let x = normal([n, c, hw[0], hw[1]], seed);
        let pooled =
            SeGate.cpu(&[&x, &weights[0], &weights[1], &weights[2], &weights[3]]).expect("the reference").remove(1);
        let name = format!("N={n} C={c} HW={}x{} S={s} b1{bias:+}", hw[0], hw[1]);
        let inputs: Vec<Tensor> = [x].into_iter().chain(weights.iter().cloned()).collect();
        v.push(Sample {
            name: format!("se_gate {name}"),
            op: Arc::new(SeGate),
            inputs,
            tol: Tol::new(2e-6 * (c as f64).sqrt(), 1e-5),
            edge_case: false,
        });
        let back: Vec<Tensor> = [pooled].into_iter().chain(weights).chain([normal([n, c, 1, 1], seed + 5)]).collect();
        v.push(Sample {
            name: format!("se_gate_backward {name}"),
            op: Arc::new(SeGateBackward),
            inputs: back,
            tol: Tol::new(1e-5 * (n as f64).sqrt(), 1e-4),
            edge_case: false,
        });
    }
    v
}
