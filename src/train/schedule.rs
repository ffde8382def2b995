//! Learning-rate schedules, evaluated on the host each step and fed to the
//! training graph as input `optimizer.lr`.

/// The learning rate as a function of (epoch, step within the whole run).
#[derive(Clone, Debug, PartialEq)]
pub enum LrSchedule {
    Constant(f32),
    /// lr * factor^(epoch / every): PillarFlowNet uses 1e-3, x0.85 every 10 epochs.
    ExpDecay {
        lr: f32,
        factor: f32,
        every_epochs: usize,
    },
    /// Cosine annealing from `from` to `to` over `total_steps` (then `to`):
    /// FusionVAE anneals 1e-2 to 1e-4.
    Cosine {
        from: f32,
        to: f32,
        total_steps: usize,
    },
    /// A linear ramp from 0 to `from` over `warmup_steps`, then the cosine
    /// from `from` to `to` over the remaining steps (NVAE's warm-up, which
    /// keeps a hierarchical VAE's first AdaMax steps at 1e-2 from diverging).
    WarmupCosine {
        warmup_steps: usize,
        from: f32,
        to: f32,
        total_steps: usize,
    },
}

impl LrSchedule {
    pub fn at(&self, epoch: usize, step: usize) -> f32 {
        match *self {
            LrSchedule::Constant(lr) => lr,
            LrSchedule::ExpDecay { lr, factor, every_epochs } => lr * factor.powi((epoch / every_epochs.max(1)) as i32),
            LrSchedule::Cosine { from, to, total_steps } => {
                let t = (step as f64 / total_steps.max(1) as f64).min(1.0);
                (to as f64 + 0.5 * (from as f64 - to as f64) * (1.0 + (std::f64::consts::PI * t).cos())) as f32
            }
            LrSchedule::WarmupCosine { warmup_steps, from, to, total_steps } => {
                if step < warmup_steps {
                    return (from as f64 * (step + 1) as f64 / warmup_steps as f64) as f32;
                }
                let rest = LrSchedule::Cosine { from, to, total_steps: total_steps.saturating_sub(warmup_steps) };
                rest.at(epoch, step - warmup_steps)
            }
        }
    }
}
