//! batch_norm2d over NCHW, in training mode (batch statistics; running
//! statistics updated in place with momentum, PyTorch's convention: the
//! running variance takes the unbiased batch variance) and inference mode
//! (running statistics), and its backward. Kernels: shaders/norm.wgsl.
//!
//! Inputs (x, weight, bias, running_mean, running_var). Training outputs
//! (y, running_mean, running_var, batch mean, batch 1/sqrt(var + eps)), the
//! running statistics written in place; inference output (y).

use super::kernel::u32_of;
use super::testdata::{normal, uniform};
use super::uniforms::BatchNormParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchNorm2d {
    pub eps: f32,
    pub momentum: f32,
    pub training: bool,
}

impl Default for BatchNorm2d {
    /// PyTorch's defaults.
    fn default() -> BatchNorm2d {
        BatchNorm2d { eps: 1e-5, momentum: 0.1, training: true }
    }
}

/// (N, C, H * W) of an NCHW tensor whose per-channel tensors are `rest`.
fn nchw(op: &str, inputs: &[TensorInfo], per_channel: &[usize]) -> Result<(usize, usize, usize)> {
    let x = &inputs[0];
    if x.dtype != DType::F32 || x.shape.rank() != 4 {
        return Err(shape_err!("{op}: x is {x}, expected f32 [N, C, H, W]"));
    }
    let d = x.shape.dims();
    for &i in per_channel {
        let t = &inputs[i];
        if t.dtype != DType::F32 || t.shape.dims() != [d[1]] {
            return Err(shape_err!("{op}: input {i} is {t}, expected f32[{}] (one value per channel)", d[1]));
        }
    }
    Ok((d[0], d[1], d[2] * d[3]))
}

fn params(n: usize, c: usize, hw: usize, training: bool, eps: f32, momentum: f32) -> Result<BatchNormParams> {
    u32_of(n * c * hw, "elements")?;
    Ok(BatchNormParams {
        n: n as u32,
        c: c as u32,
        hw: hw as u32,
        training: training as u32,
        eps,
        momentum,
        _p0: 0,
        _p1: 0,
        // The reductions split a (batch, pixel) index by hw (or hw / 4) without a division per element.
        div_hw: super::fused::division_magic(hw.max(1) as u32),
        div_hw4: super::fused::division_magic((hw / 4).max(1) as u32),
    })
}

/// The statistics kernels read four pixels per load when planes allow.
fn reduce_entry(hw: usize, scalar: &'static str, vec4: &'static str) -> &'static str {
    if hw.is_multiple_of(4) { vec4 } else { scalar }
}

/// Workgroups of the per-pixel kernels: x over pixels, y over channels, z over the batch.
fn pixel_grid(cx: &EncodeCtx, n: usize, c: usize, hw: usize) -> Result<[u32; 3]> {
    let max = cx.caps.max_workgroups_per_dim as usize;
    if c > max || n > max || hw.div_ceil(256) > max {
        return Err(shape_err!("batch_norm2d: [{n}, {c}, {hw}] exceeds the dispatch grid"));
    }
    Ok(if n * c * hw == 0 { [0, 1, 1] } else { [hw.div_ceil(256) as u32, c as u32, n as u32] })
}

/// Per-channel mean and biased variance (f64).
fn channel_stats(x: &[f32], n: usize, c: usize, hw: usize) -> (Vec<f64>, Vec<f64>) {
    let m = (n * hw) as f64;
    let at = |b: usize, ch: usize, p: usize| x[(b * c + ch) * hw + p] as f64;
    let mut mean = vec![0f64; c];
    let mut var = vec![0f64; c];
    for ch in 0..c {
        mean[ch] = (0..n).flat_map(|b| (0..hw).map(move |p| (b, p))).map(|(b, p)| at(b, ch, p)).sum::<f64>() / m;
        var[ch] = (0..n)
            .flat_map(|b| (0..hw).map(move |p| (b, p)))
            .map(|(b, p)| (at(b, ch, p) - mean[ch]).powi(2))
            .sum::<f64>()
            / m;
    }
    (mean, var)
}

impl Op for BatchNorm2d {
    fn name(&self) -> &'static str {
        "batch_norm2d"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("batch_norm2d", inputs, 5, 5)?;
        let (n, c, hw) = nchw("batch_norm2d", inputs, &[1, 2, 3, 4])?;
        if self.training && n * hw == 0 {
            return Err(shape_err!(
                "batch_norm2d: training needs at least one value per channel, x is {}",
                inputs[0].shape
            ));
        }
        let per = TensorInfo::new(DType::F32, [c]);
        Ok(if self.training {
            vec![inputs[0].clone(), per.clone(), per.clone(), per.clone(), per]
        } else {
            vec![inputs[0].clone()]
        })
    }
    fn inplace(&self) -> Vec<(usize, usize)> {
        if self.training { vec![(1, 3), (2, 4)] } else { Vec::new() }
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let (n, c, hw) = nchw("batch_norm2d", &infos, &[1, 2, 3, 4])?;
        let x = inputs[0].as_f32()?;
        let (gamma, beta, rm, rv) =
            (inputs[1].as_f32()?, inputs[2].as_f32()?, inputs[3].as_f32()?, inputs[4].as_f32()?);
        let (mean, invstd): (Vec<f64>, Vec<f64>) = if self.training {
            let (m, v) = channel_stats(x, n, c, hw);
            let inv = v.iter().map(|v| 1.0 / (v + self.eps as f64).sqrt()).collect();
            (m, inv)
        } else {
            (
                rm.iter().map(|&v| v as f64).collect(),
                rv.iter().map(|&v| 1.0 / (v as f64 + self.eps as f64).sqrt()).collect(),
            )
        };
        let mut y = vec![0f32; x.len()];
        for (i, out) in y.iter_mut().enumerate() {
            let ch = (i / hw) % c;
            *out = (gamma[ch] as f64 * (x[i] as f64 - mean[ch]) * invstd[ch] + beta[ch] as f64) as f32;
        }
        let shape = inputs[0].shape().clone();
        if !self.training {
            return Ok(vec![Tensor::from_f32(shape, y)?]);
        }
        let (_, var) = channel_stats(x, n, c, hw);
        let m = (n * hw) as f64;
        let mom = self.momentum as f64;
        let new_rm = (0..c).map(|ch| ((1.0 - mom) * rm[ch] as f64 + mom * mean[ch]) as f32).collect();
        let new_rv =
            (0..c).map(|ch| ((1.0 - mom) * rv[ch] as f64 + mom * var[ch] * m / (m.max(2.0) - 1.0)) as f32).collect();
        Ok(vec![
            Tensor::from_f32(shape, y)?,
            Tensor::from_f32([c], new_rm)?,
            Tensor::from_f32([c], new_rv)?,
            Tensor::from_f32([c], mean.iter().map(|&v| v as f32).collect())?,
            Tensor::from_f32([c], invstd.iter().map(|&v| v as f32).collect())?,
        ])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, hw) = nchw("batch_norm2d", cx.inputs, &[1, 2, 3, 4])?;
        let p = params(n, c, hw, self.training, self.eps, self.momentum)?;
        let norm =
            Dispatch::new("norm", "bn_normalize").uniforms(p).read(Slot::In(0)).read(Slot::In(1)).read(Slot::In(2));
        if !self.training {
            return Ok(vec![
                norm.read(Slot::In(3)).read(Slot::In(4)).write(Slot::Out(0)).groups(pixel_grid(cx, n, c, hw)?),
            ]);
        }
        Ok(vec![
            Dispatch::new("norm", reduce_entry(hw, "bn_stats", "bn_stats4"))
                .uniforms(p)
                .read(Slot::In(0))
                .write(Slot::Out(1))
                .write(Slot::Out(2))
                .write(Slot::Out(3))
                .write(Slot::Out(4))
                .groups([c as u32, 1, 1]),
            norm.read(Slot::Out(3)).read(Slot::Out(4)).write(Slot::Out(0)).groups(pixel_grid(cx, n, c, hw)?),
        ])
    }
    /// The statistics pass (training) and an elementwise normalisation with
    /// bn_normalize's exact operations, which fusion joins to what follows.
    fn lower(&self, g: &mut Graph, inputs: &[ValueId]) -> Result<Option<Vec<ValueId>>> {
        let [x, gamma, beta, rm, rv] = [inputs[0], inputs[1], inputs[2], inputs[3], inputs[4]];
        if self.training {
            let s = g.apply(Arc::new(BatchNormStats { eps: self.eps, momentum: self.momentum }), &[x, rm, rv])?;
            let y = normalize(g, x, gamma, beta, s[2], s[3])?;
            return Ok(Some(vec![y, s[0], s[1], s[2], s[3]]));
        }
        let invstd = invstd_of(g, rv, self.eps)?;
        Ok(Some(vec![normalize(g, x, gamma, beta, rm, invstd)?]))
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        if d.len() > 1 && d[1..].iter().any(|o| o.is_some()) {
            return Err(crate::Error::Invalid(
                "batch_norm2d: gradients flow through y only, not through its statistics outputs".into(),
            ));
        }
        let Some(dy) = d[0] else { return Ok(vec![None; 5]) };
        let (x, gamma) = (inputs[0], inputs[1]);
        let (mean, stat) = if self.training { (outputs[3], outputs[4]) } else { (inputs[3], inputs[4]) };
        let v = g.apply(
            Arc::new(BatchNormBackward { batch_stats: self.training, eps: self.eps }),
            &[x, dy, gamma, mean, stat],
        )?;
        if self.training {
            // The running statistics are state: no gradient.
            return Ok(vec![Some(v[0]), Some(v[1]), Some(v[2]), None, None]);
        }
        // Inference mode reads the running statistics like any input: with
        // s = 1/sqrt(rv + eps), d rm = -gamma s dbeta and d rv = -gamma s^2 dgamma / 2.
        let eps = g.scalar(self.eps as f64)?;
        let ve = g.add(inputs[4], eps)?;
        let sd = g.sqrt(ve)?;
        let one = g.scalar(1.0)?;
        let s = g.div(one, sd)?;
        let gs = g.mul(gamma, s)?;
        let t = g.mul(gs, v[2])?;
        let d_rm = g.neg(t)?;
        let gss = g.mul(gs, s)?;
        let u = g.mul(gss, v[1])?;
        let minus_half = g.scalar(-0.5)?;
        let d_rv = g.mul(u, minus_half)?;
        Ok(vec![Some(v[0]), Some(v[1]), Some(v[2]), Some(d_rm), Some(d_rv)])
    }
}

/// [C] -> [1, C, 1, 1]: a per-channel value that broadcasts over NCHW.
fn per_channel(g: &mut Graph, v: ValueId) -> Result<ValueId> {
    let c = g.shape(v).dims()[0] as i64;
    g.reshape(v, &[1, c, 1, 1])
}

/// gamma ((x - mean) invstd) + beta, per-channel values of shape [C]: the
/// operations of bn_normalize in its order (so the bits are the same).
fn normalize(
    g: &mut Graph,
    x: ValueId,
    gamma: ValueId,
    beta: ValueId,
    mean: ValueId,
    invstd: ValueId,
) -> Result<ValueId> {
    let (gamma, beta, mean, invstd) =
        (per_channel(g, gamma)?, per_channel(g, beta)?, per_channel(g, mean)?, per_channel(g, invstd)?);
    let centred = g.sub(x, mean)?;
    let xhat = g.mul(centred, invstd)?;
    let scaled = g.mul(gamma, xhat)?;
    g.add(scaled, beta)
}

/// 1 / sqrt(var + eps), elementwise (bn_invstd's operations).
fn invstd_of(g: &mut Graph, var: ValueId, eps: f32) -> Result<ValueId> {
    let e = g.scalar(eps as f64)?;
    let t = g.add(var, e)?;
    let t = g.sqrt(t)?;
    let one = g.scalar(1.0)?;
    g.div(one, t)
}

/// batch_norm2d's statistics pass alone (its lowering for the GPU): inputs
/// (x, running_mean, running_var), outputs (running_mean, running_var,
/// mean, invstd), the running statistics updated in place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchNormStats {
    pub eps: f32,
    pub momentum: f32,
}

impl Op for BatchNormStats {
    fn name(&self) -> &'static str {
        "batch_norm2d_stats"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("batch_norm2d_stats", inputs, 3, 3)?;
        let (n, c, hw) = nchw("batch_norm2d_stats", inputs, &[1, 2])?;
        if n * hw == 0 {
            return Err(shape_err!(
                "batch_norm2d_stats: needs at least one value per channel, x is {}",
                inputs[0].shape
            ));
        }
        Ok(vec![TensorInfo::new(DType::F32, [c]); 4])
    }
    fn inplace(&self) -> Vec<(usize, usize)> {
        vec![(0, 1), (1, 2)]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        // The full op's reference, without y (gamma 1 and beta 0 do not change the statistics).
        let c = inputs[0].shape().dims()[1];
        let ones = Tensor::from_f32([c], vec![1.0; c])?;
        let zeros = Tensor::from_f32([c], vec![0.0; c])?;
        let bn = BatchNorm2d { eps: self.eps, momentum: self.momentum, training: true };
        let mut out = bn.cpu(&[inputs[0], &ones, &zeros, inputs[1], inputs[2]])?;
        out.remove(0);
        Ok(out)
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, hw) = nchw("batch_norm2d_stats", cx.inputs, &[1, 2])?;
        let p = params(n, c, hw, true, self.eps, self.momentum)?;
        Ok(vec![
            Dispatch::new("norm", reduce_entry(hw, "bn_stats", "bn_stats4"))
                .uniforms(p)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .write(Slot::Out(2))
                .write(Slot::Out(3))
                .groups([u32_of(c, "channels")?, 1, 1]),
        ])
    }
}

/// batch_norm2d_backward's reduction alone (its lowering for the GPU):
/// inputs (x, dy, mean, invstd), outputs (dweight, dbias).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchNormBackwardReduce;

impl Op for BatchNormBackwardReduce {
    fn name(&self) -> &'static str {
        "batch_norm2d_backward_reduce"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("batch_norm2d_backward_reduce", inputs, 4, 4)?;
        let (_, c, _) = nchw("batch_norm2d_backward_reduce", inputs, &[2, 3])?;
        if inputs[1] != inputs[0] {
            return Err(shape_err!("batch_norm2d_backward_reduce: dy is {} but x is {}", inputs[1], inputs[0]));
        }
        Ok(vec![TensorInfo::new(DType::F32, [c]); 2])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let c = inputs[0].shape().dims()[1];
        let gamma = Tensor::from_f32([c], vec![1.0; c])?;
        let full = BatchNormBackward { batch_stats: true, eps: 0.0 };
        let mut out = full.cpu(&[inputs[0], inputs[1], &gamma, inputs[2], inputs[3]])?;
        out.remove(0);
        Ok(out)
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, hw) = nchw("batch_norm2d_backward_reduce", cx.inputs, &[2, 3])?;
        let p = params(n, c, hw, true, 0.0, 0.0)?;
        Ok(vec![
            Dispatch::new("norm", reduce_entry(hw, "bn_backward_reduce", "bn_backward_reduce4"))
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .read(Slot::In(3))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups([u32_of(c, "channels")?, 1, 1]),
        ])
    }
}

/// The backward of batch_norm2d: inputs (x, dy, weight, mean, stat) where
/// stat is the batch 1/sqrt(var + eps) (batch statistics) or the running
/// variance (inference mode); outputs (dx, dweight, dbias).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchNormBackward {
    pub batch_stats: bool,
    pub eps: f32,
}

impl Op for BatchNormBackward {
    fn name(&self) -> &'static str {
        "batch_norm2d_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("batch_norm2d_backward", inputs, 5, 5)?;
        let (_, c, _) = nchw("batch_norm2d_backward", inputs, &[2, 3, 4])?;
        if inputs[1] != inputs[0] {
            return Err(shape_err!("batch_norm2d_backward: dy is {} but x is {}", inputs[1], inputs[0]));
        }
        let per = TensorInfo::new(DType::F32, [c]);
        Ok(vec![inputs[0].clone(), per.clone(), per])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        if self.batch_stats {
            Vec::new()
        } else {
            vec![TensorInfo::new(DType::F32, [inputs[0].shape.dims().get(1).copied().unwrap_or(1)])]
        }
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let (n, c, hw) = nchw("batch_norm2d_backward", &infos, &[2, 3, 4])?;
        let (x, dy, gamma, mean, stat) =
            (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?, inputs[3].as_f32()?, inputs[4].as_f32()?);
        let invstd: Vec<f64> = stat
            .iter()
            .map(|&s| if self.batch_stats { s as f64 } else { 1.0 / (s as f64 + self.eps as f64).sqrt() })
            .collect();
        let (mut db, mut dg) = (vec![0f64; c], vec![0f64; c]);
        for (i, (&xv, &dv)) in x.iter().zip(dy).enumerate() {
            let ch = (i / hw) % c;
            db[ch] += dv as f64;
            dg[ch] += dv as f64 * (xv as f64 - mean[ch] as f64) * invstd[ch];
        }
        let m = (n * hw) as f64;
        let dx = x
            .iter()
            .zip(dy)
            .enumerate()
            .map(|(i, (&xv, &dv))| {
                let ch = (i / hw) % c;
                let scale = gamma[ch] as f64 * invstd[ch];
                if self.batch_stats {
                    let xhat = (xv as f64 - mean[ch] as f64) * invstd[ch];
                    (scale * (dv as f64 - db[ch] / m - xhat * dg[ch] / m)) as f32
                } else {
                    (scale * dv as f64) as f32
                }
            })
            .collect();
        Ok(vec![
            Tensor::from_f32(inputs[0].shape().clone(), dx)?,
            Tensor::from_f32([c], dg.iter().map(|&v| v as f32).collect())?,
            Tensor::from_f32([c], db.iter().map(|&v| v as f32).collect())?,
        ])
    }
    /// The reduction (dweight, dbias), then an elementwise dx that fusion can join.
    fn lower(&self, g: &mut Graph, inputs: &[ValueId]) -> Result<Option<Vec<ValueId>>> {
        let [x, dy, gamma, mean, stat] = [inputs[0], inputs[1], inputs[2], inputs[3], inputs[4]];
        let invstd = if self.batch_stats { stat } else { invstd_of(g, stat, self.eps)? };
        let sums = g.apply(Arc::new(BatchNormBackwardReduce), &[x, dy, mean, invstd])?;
        let dx = self.dx(g, x, dy, gamma, mean, invstd, self.batch_stats.then_some((sums[0], sums[1])))?;
        Ok(Some(vec![dx, sums[0], sums[1]]))
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c, hw) = nchw("batch_norm2d_backward", cx.inputs, &[2, 3, 4])?;
        let p = params(n, c, hw, self.batch_stats, self.eps, 0.0)?;
        let mut v = Vec::new();
        let invstd = if self.batch_stats {
            Slot::In(4)
        } else {
            v.push(Dispatch::new("norm", "bn_invstd").uniforms(p).read(Slot::In(4)).write(Slot::Scratch(0)).groups([
                c.div_ceil(64) as u32,
                1,
                1,
            ]));
            Slot::Scratch(0)
        };
        v.push(
            Dispatch::new("norm", reduce_entry(hw, "bn_backward_reduce", "bn_backward_reduce4"))
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(3))
                .read(invstd)
                .write(Slot::Out(1))
                .write(Slot::Out(2))
                .groups([c as u32, 1, 1]),
        );
        v.push(
            Dispatch::new("norm", "bn_backward_dx")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .read(Slot::In(3))
                .read(invstd)
                .read(Slot::Out(1))
                .read(Slot::Out(2))
                .write(Slot::Out(0))
                .groups(pixel_grid(cx, n, c, hw)?),
        );
        Ok(v)
    }
}

impl BatchNormBackward {
    /// dx from per-channel values of shape [C], with bn_backward_dx's operations in its order.
    #[allow(clippy::too_many_arguments)]
    fn dx(
        &self,
        g: &mut Graph,
        x: ValueId,
        dy: ValueId,
        gamma: ValueId,
        mean: ValueId,
        invstd: ValueId,
        sums: Option<(ValueId, ValueId)>,
    ) -> Result<ValueId> {
        let (gamma, invstd_c) = (per_channel(g, gamma)?, per_channel(g, invstd)?);
        let scale = g.mul(gamma, invstd_c)?;
        let Some((dgamma, dbeta)) = sums else { return g.mul(scale, dy) };
        let d = g.shape(x).dims().to_vec();
        let m = g.scalar((d[0] * d[2] * d[3]) as f64)?;
        let (mean, dgamma, dbeta) = (per_channel(g, mean)?, per_channel(g, dgamma)?, per_channel(g, dbeta)?);
        let centred = g.sub(x, mean)?;
        let xhat = g.mul(centred, invstd_c)?;
        let b = g.div(dbeta, m)?;
        let t = g.sub(dy, b)?;
        let u = g.mul(xhat, dgamma)?;
        let u = g.div(u, m)?;
        let t = g.sub(t, u)?;
        g.mul(scale, t)
    }
}

impl Graph {
    /// batch_norm2d; in training mode `running_mean` and `running_var` must be
    /// state values (they are updated in place). Returns y.
    pub fn batch_norm2d(
        &mut self,
        x: ValueId,
        weight: ValueId,
        bias: ValueId,
        running_mean: ValueId,
        running_var: ValueId,
        bn: BatchNorm2d,
    ) -> Result<ValueId> {
        Ok(self.apply(Arc::new(bn), &[x, weight, bias, running_mean, running_var])?[0])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "batch_norm2d",
            summary: "batch normalisation over N, H, W per channel (training: batch stats, running stats updated)",
            inputs: &["x", "weight", "bias", "running_mean", "running_var"],
            outputs: &["y", "running_mean", "running_var", "mean", "invstd"],
            attrs: &[
                AttrSpec { name: "eps", doc: "number = 1e-5" },
                AttrSpec { name: "momentum", doc: "number = 0.1" },
                AttrSpec { name: "training", doc: "bool = true (false: running statistics, one output)" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(BatchNorm2d {
                    eps: a.float("eps", 1e-5)? as f32,
                    momentum: a.float("momentum", 0.1)? as f32,
                    training: a.bool("training", true)?,
                }))
            },
        },
        OpSpec {
            name: "batch_norm2d_backward",
            summary: "backward of batch_norm2d: (dx, dweight, dbias) from x, dy, weight, mean, invstd or running var",
            inputs: &["x", "dy", "weight", "mean", "invstd_or_running_var"],
            outputs: &["dx", "dweight", "dbias"],
            attrs: &[
                AttrSpec { name: "batch_stats", doc: "bool = true" },
                AttrSpec { name: "eps", doc: "number = 1e-5" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(BatchNormBackward {
                    batch_stats: a.bool("batch_stats", true)?,
                    eps: a.float("eps", 1e-5)? as f32,
                }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let shapes: [[usize; 4]; 6] =
        [[2, 3, 4, 5], [1, 4, 7, 7], [3, 1, 2, 2], [2, 16, 33, 17], [1, 8, 1, 1], [4, 5, 1, 3]];
    for (k, s) in shapes.into_iter().enumerate() {
        let c = s[1];
        let seed = 950 + 10 * k as u64;
        // Offset and scaled inputs: the statistics must not rely on mean 0, variance 1.
        let x = Tensor::from_f32(s, normal(s, seed).as_f32().expect("f32").iter().map(|v| 3.0 + 2.5 * v).collect())
            .expect("same");
        let per = |seed: u64, lo: f32, hi: f32| uniform([c], lo, hi, seed);
        for training in [true, false] {
            let bn = BatchNorm2d { eps: 1e-5, momentum: 0.1, training };
            v.push(Sample {
                name: format!("batch_norm2d {s:?} training={training}"),
                op: Arc::new(bn),
                inputs: vec![
                    x.clone(),
                    per(seed + 1, 0.5, 1.5),
                    per(seed + 2, -1.0, 1.0),
                    per(seed + 3, -1.0, 1.0),
                    per(seed + 4, 0.5, 2.0),
                ],
                tol: Tol::new(2e-5, 1e-4),
                edge_case: false,
            });
        }
        // Backward from the statistics the forward computes.
        let fwd = BatchNorm2d::default()
            .cpu(&[
                &x,
                &per(seed + 1, 0.5, 1.5),
                &per(seed + 2, -1.0, 1.0),
                &per(seed + 3, 0.0, 1.0),
                &per(seed + 4, 0.5, 2.0),
            ])
            .expect("forward runs");
        for batch_stats in [true, false] {
            let stat = if batch_stats { fwd[4].clone() } else { per(seed + 4, 0.5, 2.0) };
            v.push(Sample {
                name: format!("batch_norm2d_backward {s:?} batch_stats={batch_stats}"),
                op: Arc::new(BatchNormBackward { batch_stats, eps: 1e-5 }),
                inputs: vec![x.clone(), normal(s, seed + 5), per(seed + 1, 0.5, 1.5), fwd[3].clone(), stat],
                tol: Tol::new(2e-5, 1e-4),
                edge_case: false,
            });
        }
    }
    v
}
