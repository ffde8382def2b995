//! Wiring an optimizer into a training graph: gradients of the loss, the step
//! counter, gradient-norm clipping, and the in-place updates (kernels in
//! src/ops/optim.rs): the parameters are packed, so one `sum_squares` node
//! and one update node cover them all (one per 128 MiB of parameters). After `minimize` the graph is one
//! whole training step: forward, backward and update, one Plan, one submit.
//!
//! Names: the step counter is state `optimizer.step`, each parameter's
//! moments are state `optimizer.<param>.<moment>` (`exp_avg`, `exp_avg_sq`,
//! `exp_inf`, `momentum_buffer`), the learning rate is input `optimizer.lr`
//! (f32[1], set every step from the schedule), and the gradient norm before
//! clipping is output `grad_norm`.

use crate::graph::{Graph, ValueId, ValueKind};
use crate::ops::kernel::pack_layout;
use crate::ops::optim::{Rule, StepIncrement, SumSquares, Update};
use crate::tensor::DType;
use crate::tensor::TensorInfo;
use crate::{Error, Result};
use std::ops::Range;
use std::sync::Arc;

pub const LR_INPUT: &str = "optimizer.lr";
pub const STEP_STATE: &str = "optimizer.step";
pub const GRAD_NORM_OUTPUT: &str = "grad_norm";

/// Largest pack of parameters one update binds: WebGPU's guaranteed
/// storage binding size, so the packs bind on every adapter.
pub const MAX_PACK_BYTES: u64 = 128 << 20;

/// Consecutive runs of `params` whose packs stay within `MAX_PACK_BYTES`
/// (a parameter larger than that gets a run of its own, unpacked).
fn pack_chunks(g: &Graph, params: &[ValueId]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for end in 1..=params.len() {
        let infos: Vec<TensorInfo> = params[start..end].iter().map(|&p| g.info(p).clone()).collect();
        if end - start > 1 && pack_layout(&infos).1 > MAX_PACK_BYTES {
            out.push(start..end - 1);
            start = end - 1;
        }
    }
    if start < params.len() {
        out.push(start..params.len());
    }
    out
}

#[derive(Clone, Debug, PartialEq)]
pub struct Optimizer {
    pub rule: Rule,
    pub weight_decay: f32,
    /// Scale all gradients so that their global L2 norm is at most this.
    pub clip_grad_norm: Option<f32>,
}

impl Optimizer {
    pub fn sgd(momentum: f32) -> Optimizer {
        Optimizer {
            rule: Rule::Sgd { momentum, dampening: 0.0, nesterov: false },
            weight_decay: 0.0,
            clip_grad_norm: None,
        }
    }
    /// Adam with torch's defaults (betas 0.9, 0.999, eps 1e-8).
    pub fn adam() -> Optimizer {
        Optimizer {
            rule: Rule::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8, decoupled: false },
            weight_decay: 0.0,
            clip_grad_norm: None,
        }
    }
    /// AdaMax with torch's defaults (as FusionVAE trains).
    pub fn adamax() -> Optimizer {
        Optimizer {
            rule: Rule::Adamax { beta1: 0.9, beta2: 0.999, eps: 1e-8 },
            weight_decay: 0.0,
            clip_grad_norm: None,
        }
    }
    pub fn with_weight_decay(mut self, wd: f32) -> Optimizer {
        self.weight_decay = wd;
        self
    }
    pub fn with_clip_grad_norm(mut self, max_norm: f32) -> Optimizer {
        self.clip_grad_norm = Some(max_norm);
        self
    }

    /// Appends gradients and in-place updates of `params` (parameter values)
    /// minimising the scalar `loss`. Declares the `grad_norm` output.
    pub fn minimize(&self, g: &mut Graph, loss: ValueId, params: &[ValueId]) -> Result<()> {
        for &p in params {
            if g.value(p).kind != ValueKind::Parameter || g.dtype(p) != DType::F32 {
                return Err(Error::Invalid(format!("optimizer: '{}' is not an f32 parameter", g.label(p))));
            }
        }
        let grads = g.grad(loss, params)?;
        let (b1, b2) = match self.rule {
            Rule::Adam { beta1, beta2, .. } | Rule::Adamax { beta1, beta2, .. } => (beta1, beta2),
            Rule::Sgd { .. } => (0.0, 0.0),
        };
        let step0 = g.state(STEP_STATE, DType::U32, [1])?;
        let stepped = g.apply(Arc::new(StepIncrement { beta1: b1, beta2: b2 }), &[step0])?;
        let (step, bias) = (stepped[0], stepped[1]);

        // The parameters in packs of at most MAX_PACK_BYTES (one update and
        // one sum of squares each: a handful of dispatches for any model).
        let chunks = pack_chunks(g, params);

        // Global gradient norm, and the clipping scale min(1, max / (norm + 1e-6)).
        let mut total: Option<ValueId> = None;
        for c in &chunks {
            let s = g.apply1(Arc::new(SumSquares { members: c.len() }), &grads[c.clone()])?;
            total = Some(match total {
                Some(t) => g.add(t, s)?,
                None => s,
            });
        }
        let total = match total {
            Some(t) => t,
            None => g.fill(0.0, DType::F32, [1])?,
        };
        let norm = g.sqrt(total)?;
        g.output(GRAD_NORM_OUTPUT, norm)?;
        let scale = match self.clip_grad_norm {
            Some(max) => {
                let eps = g.scalar(1e-6)?;
                let denom = g.add(norm, eps)?;
                let max = g.scalar(max as f64)?;
                let r = g.div(max, denom)?;
                let one = g.scalar(1.0)?;
                g.minimum(r, one)?
            }
            None => g.fill(1.0, DType::F32, [1])?,
        };
        let lr = g.input(LR_INPUT, DType::F32, [1])?;
        let hyper = g.concat(&[lr, scale], 0)?;

        for c in chunks {
            let members = &params[c.clone()];
            let mut ins: Vec<ValueId> = members.to_vec();
            ins.extend_from_slice(&grads[c]);
            for suffix in self.rule.state_names() {
                for &p in members {
                    let name = g.label(p);
                    ins.push(g.state(&format!("optimizer.{name}.{suffix}"), DType::F32, g.shape(p).clone())?);
                }
            }
            ins.extend([step, bias, hyper]);
            g.apply(
                Arc::new(Update { rule: self.rule, weight_decay: self.weight_decay, members: members.len() }),
                &ins,
            )?;
        }
        Ok(())
    }
}
