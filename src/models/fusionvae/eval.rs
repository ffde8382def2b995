//! Evaluation as in sec. 5.4.6 and Table 5.2: for K = 0..3 views,
//!
//! - NLL in bits per dimension, estimated by importance sampling with S
//!   posterior samples: log p(y|x) ~ logsumexp_s [log p(y|z_s) + log p(z_s|x)
//!   - log q(z_s|y)] - log S (FCNs have no latent variables: no NLL);
//! - MSE_min: the smallest mean squared error over S samples from the prior
//!   (the decoder's mean image), against the target;
//! - the two terms of the negative ELBO, averaged over the S posterior
//!   samples: the reconstruction -log p(y|z) and the KL term log q(z|y) -
//!   log p(z|x), in nats per image. Where a model's NLL lags, they say
//!   whether its decoder or its prior is the weaker part.
//!
//! Both depend on S: MSE_min falls as S grows for the latent models and not
//! for the deterministic FCNs, so a table at S = 10 favours the FCNs against
//! the dissertation's S = 1000. Every row therefore also carries both
//! metrics over the first 1, 10, 100, ... of its S samples (one run: the
//! prefixes of the same samples), which shows how far a table at a smaller S
//! is from the limit. An FCN's generation graph draws nothing, so its mean
//! image is computed once per task, not S times.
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
    /// The negative ELBO's terms (latent models only).
    pub elbo: Option<ElboTerms>,
    /// The same metrics over the first 1, 10, 100, ... samples, for each
    /// power of ten below the evaluated count, ascending.
    pub by_samples: Vec<AtSamples>,
}

/// The negative ELBO's two terms per K (then the average), in nats per
/// image, averaged over the posterior samples of every task.
#[derive(Clone, Debug, PartialEq)]
pub struct ElboTerms {
    /// -log p(y | z), z from the posterior.
    pub recon: [f64; 5],
    /// log q(z | y) - log p(z | x) at the same z (q(z | x, y) under Table 5.5's
    /// `Posterior::TargetAndViews`; under `Posterior::Residual` q is stated
    /// as a shift of the prior, so it too depends on x): a one-sample
    /// estimate of KL(q || p).
    pub kl: [f64; 5],
}

/// Both metrics over the first `samples` samples of each task.
#[derive(Clone, Debug, PartialEq)]
pub struct AtSamples {
    pub samples: usize,
    pub nll_bpd: Option<[f64; 5]>,
    pub mse_min: [f64; 5],
}

impl Row {
    pub fn to_json(&self) -> serde_json::Value {
        let by: Vec<_> = self
            .by_samples
            .iter()
            .map(|a| {
                json!({"samples": a.samples, "nll_bpd": a.nll_bpd.map(|v| v.to_vec()),
                    "mse_min": a.mse_min.to_vec()})
            })
            .collect();
        let elbo = self.elbo.as_ref().map(|e| json!({"recon_nats": e.recon.to_vec(), "kl_nats": e.kl.to_vec()}));
        json!({"model": self.label, "parameters": self.parameters, "nll_bpd": self.nll_bpd.map(|v| v.to_vec()),
            "mse_min": self.mse_min.to_vec(), "elbo": elbo, "by_samples": by})
    }
}

/// The prefix sample counts reported beside `samples`: 1, 10, 100, ... below it.
pub fn prefix_counts(samples: usize) -> Vec<usize> {
    std::iter::successors(Some(1usize), |p| p.checked_mul(10)).take_while(|&p| p < samples).collect()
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
/// is called after every graph run (progress; `graph_runs` says how many).
pub fn evaluate<S: Executor, G: Executor>(
    cfg: &Config,
    score: &mut S,
    generate: &mut G,
    tasks: &[Task],
    opts: EvalOptions,
    mut tick: impl FnMut(),
) -> Result<Row> {
    let prefixes = prefix_counts(opts.samples);
    let counts: Vec<usize> = prefixes.iter().copied().chain([opts.samples]).collect();
    // Sums over the tasks, per reported sample count and K.
    let mut nll = vec![[0.0f64; 4]; counts.len()];
    let mut mse_min = vec![[0.0f64; 4]; counts.len()];
    let (mut recon, mut kl) = ([0.0f64; 4], [0.0f64; 4]);
    let b = opts.batch;
    let count = tasks.len();
    let latent = cfg.arch.latent();
    for k in 0..4 {
        for chunk in tasks.chunks(b) {
            let mut log_w = vec![Vec::with_capacity(opts.samples); chunk.len()];
            let mut best = vec![f64::INFINITY; chunk.len()];
            for s in 0..opts.samples {
                let offset = (k * opts.samples + s) as u64;
                if latent {
                    let out = run_tasks(score, b, chunk, k, offset, true)?;
                    let lw = out.get("log_weight")?.as_f32()?;
                    let rc = out.get("recon")?.as_f32()?;
                    for (i, w) in log_w.iter_mut().enumerate() {
                        w.push(lw[i] as f64);
                        // log_weight = -recon - (log q - log p).
                        recon[k] += rc[i] as f64;
                        kl[k] += -(lw[i] as f64) - rc[i] as f64;
                    }
                    tick();
                }
                // Without latents every sample is the same image.
                if latent || s == 0 {
                    let out = run_tasks(generate, b, chunk, k, offset, false)?;
                    let mean = out.get("mean")?.as_f32()?;
                    for (i, t) in chunk.iter().enumerate() {
                        let m = &mean[i * PIXELS..(i + 1) * PIXELS];
                        best[i] = best[i].min(mse(m, &t.target));
                    }
                    tick();
                }
                if let Some(c) = counts.iter().position(|&n| n == s + 1) {
                    for i in 0..chunk.len() {
                        if latent {
                            nll[c][k] += nll_bits_per_dim(&log_w[i], PIXELS);
                        }
                        mse_min[c][k] += best[i];
                    }
                }
            }
        }
    }
    let mean_of = |sums: &[f64; 4]| with_average(sums.map(|x| x / count as f64));
    let at: Vec<AtSamples> = counts
        .iter()
        .enumerate()
        .map(|(c, &samples)| AtSamples {
            samples,
            nll_bpd: latent.then(|| mean_of(&nll[c])),
            mse_min: mean_of(&mse_min[c]),
        })
        .collect();
    let (full, by_samples) = at.split_last().expect("counts ends with opts.samples");
    let per_draw = |sums: &[f64; 4]| with_average(sums.map(|x| x / (count * opts.samples) as f64));
    Ok(Row {
        label: label(cfg),
        parameters: graph::parameter_count(cfg)?,
        nll_bpd: full.nll_bpd,
        mse_min: full.mse_min,
        elbo: latent.then(|| ElboTerms { recon: per_draw(&recon), kl: per_draw(&kl) }),
        by_samples: by_samples.to_vec(),
    })
}

/// Graph runs of `evaluate` for one architecture (the progress bar's length).
pub fn graph_runs(cfg: &Config, opts: EvalOptions, tasks: usize) -> usize {
    let per_chunk = if cfg.arch.latent() { 2 * opts.samples } else { 1 };
    4 * tasks.div_ceil(opts.batch) * per_chunk
}

/// The table's name for a configuration: the architecture, plus the ablation
/// settings where they differ from FusionVAE's (Tables 5.5, 5.6).
pub fn label(cfg: &Config) -> String {
    let mut extra = Vec::new();
    if cfg.agg != super::Aggregation::MAX_ADD {
        extra.push(cfg.agg.name().to_string());
    }
    match cfg.posterior {
        super::Posterior::Target => {}
        super::Posterior::TargetAndViews => extra.push("q(x,y)".to_string()),
        super::Posterior::Residual => extra.push("residual q(y)".to_string()),
    }
    if extra.is_empty() { cfg.arch.label().to_string() } else { format!("{} {}", cfg.arch.label(), extra.join(" ")) }
}

/// The rows as a Table 5.2-style text table (values in 10^-2, as the dissertation prints them).
pub fn table(rows: &[Row], samples: usize, images: usize, dataset: &str) -> String {
    let lw = rows.iter().map(|r| r.label.len()).max().unwrap_or(0).max(10);
    let mut s = format!("{dataset}: {images} test targets, {samples} samples each; values in 10^-2\n");
    s.push_str(&format!("{:<lw$} {:>9} | {:^39} | {:^39}\n", "", "", "NLL (bits/dim)", "MSE_min"));
    s.push_str(&format!("{:<lw$} {:>9} |", "model", "params"));
    push_k_headers(&mut s);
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
    s.push_str(&elbo_table(rows, samples));
    s.push_str(&by_samples_table(rows, samples));
    s
}

/// The headers of a table's two per-K column blocks (K = 0..3 and their
/// average; NLL and MSE_min, or the two ELBO terms), each closed by a bar,
/// then the end of the header line.
fn push_k_headers(s: &mut String) {
    for _ in 0..2 {
        for h in ["K=0", "K=1", "K=2", "K=3", "avg"] {
            s.push_str(&format!(" {h:>7}"));
        }
        s.push_str(" |");
    }
    s.push('\n');
}

/// The negative ELBO's terms of the latent models (empty without one).
fn elbo_table(rows: &[Row], samples: usize) -> String {
    let with: Vec<(&Row, &ElboTerms)> = rows.iter().filter_map(|r| r.elbo.as_ref().map(|e| (r, e))).collect();
    if with.is_empty() {
        return String::new();
    }
    let lw = rows.iter().map(|r| r.label.len()).max().unwrap_or(0).max(10);
    let mut s = format!(
        "negative ELBO terms, nats per image (mean of {samples} posterior samples): \
         -log p(y|z) | log q(z|y) - log p(z|x) (q(z|x,y) in rows marked q(x,y))\n"
    );
    s.push_str(&format!("{:<lw$} {:>9} |", "model", ""));
    push_k_headers(&mut s);
    for (r, e) in with {
        s.push_str(&format!("{:<lw$} {:>9} |", r.label, ""));
        for v in [&e.recon, &e.kl] {
            v.iter().for_each(|x| s.push_str(&format!(" {x:>7.1}")));
            s.push_str(" |");
        }
        s.push('\n');
    }
    s
}

/// The averages over K with the first 1, 10, ... samples beside the full
/// count: how far the table is from a larger S (empty for S = 1).
fn by_samples_table(rows: &[Row], samples: usize) -> String {
    let counts: Vec<usize> = prefix_counts(samples).into_iter().chain([samples]).collect();
    if counts.len() < 2 {
        return String::new();
    }
    let lw = rows.iter().map(|r| r.label.len()).max().unwrap_or(0).max(10);
    let mut s = String::from("averages over K with the first S samples of each task:\n");
    s.push_str(&format!("{:<lw$} {:<8}", "model", "metric"));
    counts.iter().for_each(|c| s.push_str(&format!(" {:>8}", format!("S={c}"))));
    s.push('\n');
    for r in rows {
        let at: Vec<(Option<[f64; 5]>, [f64; 5])> =
            r.by_samples.iter().map(|a| (a.nll_bpd, a.mse_min)).chain([(r.nll_bpd, r.mse_min)]).collect();
        if r.nll_bpd.is_some() {
            s.push_str(&format!("{:<lw$} {:<8}", r.label, "NLL"));
            at.iter().for_each(|(n, _)| s.push_str(&format!(" {:>8.2}", n.map_or(f64::NAN, |v| v[4]) * 100.0)));
            s.push('\n');
        }
        s.push_str(&format!("{:<lw$} {:<8}", r.label, "MSE_min"));
        at.iter().for_each(|(_, m)| s.push_str(&format!(" {:>8.2}", m[4] * 100.0)));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::fusion::FusionKind;
    use crate::models::fusionvae::{Aggregation, Arch, Posterior, Size};

    #[test]
    fn labels_name_the_ablation_settings_that_differ_from_fusionvae() {
        let mut cfg = Config::new(FusionKind::Mnist, Arch::FusionVae, Size::TINY, 10).unwrap();
        assert_eq!(label(&cfg), "FusionVAE");
        cfg.posterior = Posterior::TargetAndViews;
        assert_eq!(label(&cfg), "FusionVAE q(x,y)");
        cfg.agg = Aggregation::parse("mean-all").unwrap();
        assert_eq!(label(&cfg), "FusionVAE mean-all q(x,y)");
        cfg.posterior = Posterior::Residual;
        assert_eq!(label(&cfg), "FusionVAE mean-all residual q(y)");
        cfg.arch = Arch::Cvae;
        cfg.posterior = Posterior::Target;
        assert_eq!(label(&cfg), "CVAE mean-all");
    }
}
