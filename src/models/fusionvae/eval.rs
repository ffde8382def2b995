//! Evaluation as in sec. 5.4.6 and Table 5.2: for K = 0..3 views,
//!
//! - NLL in bits per dimension, estimated by importance sampling with S
//!   posterior samples: log p(y|x) ~ logsumexp_s [log p(y|z_s) + log p(z_s|x)
//!   - log q(z_s|y)] - log S (FCNs have no latent variables: no NLL);
//! - MSE_min: the smallest mean squared error over S samples from the prior
//!   (the decoder's mean image), against the target.
//!
//! The test tasks are fixed: targets spread evenly over the test split, views
//! from (EVAL_TASK_SEED, i), the same for every K and every architecture.

use super::Config;
use super::graph;
use super::job::run_tasks;
use crate::Result;
use crate::data::fusion::{FusionSource, Task};
use crate::data::mnist::PIXELS;
use crate::graph::Executor;
use crate::metrics::generative::{mse, nll_bits_per_dim};
use serde_json::json;

/// The seed of the evaluation tasks' masks, noise and occluders.
pub const EVAL_TASK_SEED: u64 = 0xE7A1;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EvalOptions {
    /// Test targets used (from the start of the test split).
    pub images: usize,
    /// Samples per task for both metrics.
    pub samples: usize,
    /// Tasks per graph run.
    pub batch: usize,
}

/// One architecture's row of Table 5.2: K = 0, 1, 2, 3, then the average.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub label: String,
    pub parameters: usize,
    pub nll_bpd: Option<[f64; 5]>,
    pub mse_min: [f64; 5],
}

impl Row {
    pub fn to_json(&self) -> serde_json::Value {
        json!({"model": self.label, "parameters": self.parameters, "nll_bpd": self.nll_bpd.map(|v| v.to_vec()),
            "mse_min": self.mse_min.to_vec()})
    }
}

/// The fixed evaluation tasks: `images` targets spread evenly over the test
/// split (the bundled MNIST is sorted by class, so the first N would all be zeros).
pub fn eval_tasks(source: &FusionSource, images: usize) -> Vec<Task> {
    let total = source.target_count();
    let n = images.min(total);
    (0..n).map(|i| source.task(EVAL_TASK_SEED, i as u64, Some(i * total / n))).collect()
}

fn with_average(v: [f64; 4]) -> [f64; 5] {
    [v[0], v[1], v[2], v[3], v.iter().sum::<f64>() / 4.0]
}

/// Runs both metrics. `score` and `generate` are executors of the Score and
/// Generate graphs for `opts.batch` tasks with the weights loaded; `tick`
/// is called after every graph run (progress).
pub fn evaluate<S: Executor, G: Executor>(
    cfg: &Config,
    score: &mut S,
    generate: &mut G,
    tasks: &[Task],
    opts: EvalOptions,
    mut tick: impl FnMut(),
) -> Result<Row> {
    let mut nll = [0.0f64; 4];
    let mut mse_min = [0.0f64; 4];
    let b = opts.batch;
    let count = tasks.len();
    for k in 0..4 {
        for chunk in tasks.chunks(b) {
            let mut log_w = vec![Vec::with_capacity(opts.samples); chunk.len()];
            let mut best = vec![f64::INFINITY; chunk.len()];
            for s in 0..opts.samples {
                let offset = (k * opts.samples + s) as u64;
                if cfg.arch.latent() {
                    let out = run_tasks(score, b, chunk, k, offset, true)?;
                    let lw = out.get("log_weight")?.as_f32()?;
                    for (i, w) in log_w.iter_mut().enumerate() {
                        w.push(lw[i] as f64);
                    }
                    tick();
                }
                let out = run_tasks(generate, b, chunk, k, offset, false)?;
                let mean = out.get("mean")?.as_f32()?;
                for (i, t) in chunk.iter().enumerate() {
                    let m = &mean[i * PIXELS..(i + 1) * PIXELS];
                    best[i] = best[i].min(mse(m, &t.target));
                }
                tick();
            }
            for i in 0..chunk.len() {
                if cfg.arch.latent() {
                    nll[k] += nll_bits_per_dim(&log_w[i], PIXELS);
                }
                mse_min[k] += best[i];
            }
        }
        nll[k] /= count as f64;
        mse_min[k] /= count as f64;
    }
    Ok(Row {
        label: label(cfg),
        parameters: graph::parameter_count(cfg)?,
        nll_bpd: cfg.arch.latent().then(|| with_average(nll)),
        mse_min: with_average(mse_min),
    })
}

/// The table's name for a configuration: the architecture, plus the ablation
/// settings where they differ from FusionVAE's (Tables 5.5, 5.6).
pub fn label(cfg: &Config) -> String {
    let mut extra = Vec::new();
    if cfg.agg != super::Aggregation::MAX_ADD {
        extra.push(cfg.agg.name().to_string());
    }
    if cfg.posterior != super::Posterior::Target {
        extra.push(format!("q({})", if cfg.posterior == super::Posterior::TargetAndViews { "x,y" } else { "y" }));
    }
    if extra.is_empty() { cfg.arch.label().to_string() } else { format!("{} {}", cfg.arch.label(), extra.join(" ")) }
}

/// The rows as a Table 5.2-style text table (values in 10^-2, as the dissertation prints them).
pub fn table(rows: &[Row], samples: usize, images: usize, dataset: &str) -> String {
    let lw = rows.iter().map(|r| r.label.len()).max().unwrap_or(0).max(10);
    let mut s = format!("{dataset}: {images} test targets, {samples} samples each; values in 10^-2\n");
    s.push_str(&format!("{:<lw$} {:>9} | {:^39} | {:^39}\n", "", "", "NLL (bits/dim)", "MSE_min"));
    s.push_str(&format!("{:<lw$} {:>9} |", "model", "params"));
    for _ in 0..2 {
        for h in ["K=0", "K=1", "K=2", "K=3", "avg"] {
            s.push_str(&format!(" {h:>7}"));
        }
        s.push_str(" |");
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!("{:<lw$} {:>9} |", r.label, r.parameters));
        match r.nll_bpd {
            Some(v) => v.iter().for_each(|x| s.push_str(&format!(" {:>7.2}", x * 100.0))),
            None => (0..5).for_each(|_| s.push_str(&format!(" {:>7}", "-"))),
        }
        s.push_str(" |");
        r.mse_min.iter().for_each(|x| s.push_str(&format!(" {:>7.2}", x * 100.0)));
        s.push_str(" |\n");
    }
    s
}
