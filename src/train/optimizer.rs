//! Wiring an optimizer into a training graph: gradients of the loss, the step
//! counter, gradient-norm clipping, and one in-place update node per
//! parameter (kernels in src/ops/optim.rs). After `minimize` the graph is one
//! whole training step: forward, backward and update, one Plan, one submit.
//!
//! Names: the step counter is state `optimizer.step`, each parameter's
//! moments are state `optimizer.<param>.<moment>` (`exp_avg`, `exp_avg_sq`,
//! `exp_inf`, `momentum_buffer`), the learning rate is input `optimizer.lr`
//! (f32[1], set every step from the schedule), and the gradient norm before
//! clipping is output `grad_norm`.

use crate::graph::{Graph, ValueId, ValueKind};
use crate::ops::optim::{Rule, StepIncrement, Update};
use crate::tensor::DType;
use crate::{Error, Result};
use std::sync::Arc;

pub const LR_INPUT: &str = "optimizer.lr";
pub const STEP_STATE: &str = "optimizer.step";
pub const GRAD_NORM_OUTPUT: &str = "grad_norm";

#[derive(Clone, Debug, PartialEq)]
pub struct Optimizer {
    pub rule: Rule,
    pub weight_decay: f32,
    /// Scale all gradients so that their global L2 norm is at most this.
    pub clip_grad_norm: Option<f32>,
}

impl Optimizer {
    pub fn sgd(momentum: f32) -> Optimizer {
        Optimizer { rule: Rule::Sgd { momentum, dampening: 0.0, nesterov: false }, weight_decay: 0.0, clip_grad_norm: None }
    }
    /// Adam with torch's defaults (betas 0.9, 0.999, eps 1e-8).
    pub fn adam() -> Optimizer {
        Optimizer { rule: Rule::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8, decoupled: false }, weight_decay: 0.0, clip_grad_norm: None }
    }
    /// AdaMax with torch's defaults (as FusionVAE trains).
    pub fn adamax() -> Optimizer {
        Optimizer { rule: Rule::Adamax { beta1: 0.9, beta2: 0.999, eps: 1e-8 }, weight_decay: 0.0, clip_grad_norm: None }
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

        // Global gradient norm, and the clipping scale min(1, max / (norm + 1e-6)).
        let mut total = g.scalar(0.0)?;
        for &d in &grads {
            let sq = g.mul(d, d)?;
            let n = g.shape(sq).numel() as i64;
            let flat = g.reshape(sq, &[n])?;
            let s = g.sum(flat, 0, false)?;
            total = g.add(total, s)?;
        }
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
            None => g.scalar(1.0)?,
        };
        let scale = g.reshape(scale, &[1])?;
        let lr = g.input(LR_INPUT, DType::F32, [1])?;
        let hyper = g.concat(&[lr, scale], 0)?;

        let update = Arc::new(Update { rule: self.rule, weight_decay: self.weight_decay });
        for (&p, &d) in params.iter().zip(&grads) {
            let name = g.label(p);
            let mut ins = vec![p, d];
            for suffix in self.rule.state_names() {
                ins.push(g.state(&format!("optimizer.{name}.{suffix}"), DType::F32, g.shape(p).clone())?);
            }
            ins.extend([step, bias, hyper]);
            g.apply(update.clone(), &ins)?;
        }
        Ok(())
    }
}
