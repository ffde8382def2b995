//! FusionVAE and its baselines as graphs (Fig. 5.2). One builder serves
//! every architecture and three modes:
//!
//! - `Train`: posterior sampling, batch-statistics BN, the objective of eq.
//!   5.5 (KL warm-up beta, KL balancing alpha_l), AdaMax updates in place.
//! - `Score`: posterior sampling with running BN statistics; per sample the
//!   importance weight log p(y|z) + log p(z|x) - log q(z|y) (for the NLL).
//! - `Generate`: prior sampling; the decoder's mean image.
//!
//! Shapes are static, so the number of views K is not: every graph takes
//! three view slots and a `present` mask [B, 3, 1, 1, 1]. Absent views are
//! excluded from the aggregation (max: a -1e4 bias; mean: weights 0); with
//! no view at all the aggregate is 0 and the first prior is N(0, I), as the
//! dissertation sets it. The absent slots still pass through the context
//! encoder, so they hold real views (job.rs::task_inputs): its batch
//! statistics must not depend on K.
//!
//! Scales: 32x32 (width/2 channels), 16x16, 8x8 and 4x4 (width channels).
//! Latent groups sit at 4x4 and 8x8 (Table 5.1).
//!
//! Fig. 5.2's boxes by function: `encoder` (the context encoder shared by
//! the views, and the target encoder), `aggregate` and `bayes_prior` (the
//! aggregation of the views), `generator_top` (h), `latent_group` with its
//! `prior` p_l(z_l | x, z_<l) and `posterior` q_l(z_l | y, z_<l), the NVAE
//! cells `encoder_cell` and `decoder_cell` (net.rs), `generator_tail`, and
//! the loss `objective_eq_5_5` with `kl_balancing_alpha`.

use super::{AggKind, Arch, Config, Likelihood, Posterior};
use crate::Result;
use crate::data::fusion::MAX_VIEWS;
use crate::data::mnist::{PIXELS, SIDE};
use crate::graph::{Graph, ValueId};
use crate::nn::Net;
use crate::tensor::{DType, Shape, Tensor};
use crate::train::Optimizer;

pub const VIEWS: &str = "views";
pub const TARGET: &str = "target";
pub const PRESENT: &str = "present";
pub const OFFSET: &str = "offset";
pub const BETA: &str = "beta";
pub const BALANCE: &str = "balance";

/// Absent views get (present - 1) * ABSENT_GAP = -1e4 added before a max aggregation.
const ABSENT_GAP: f64 = 1e4;
/// Log standard deviations are squashed into (-BOUND, BOUND) by BOUND tanh(x / BOUND).
const LOG_SIGMA_BOUND: f64 = 4.0;

/// Gradients (of the per-dimension loss) are clipped to this global norm:
/// a stray batch early in training cannot throw the KL terms off.
pub const GRAD_CLIP: f32 = 1.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Train,
    Score,
    Generate,
}

/// A built graph with the model's parameters and their initial values.
pub struct Built {
    pub graph: Graph,
    pub parameters: usize,
    pub init: Vec<(String, Tensor)>,
}

/// The seed of the latent noise in evaluation graphs (the run offset varies it).
pub const EVAL_NOISE_SEED: u64 = 0x05A3_B1E5;

struct Inputs {
    views: ValueId,
    present: ValueId,
    /// [B, 1, 1, 1]: 1 where the sample has at least one view.
    any: ValueId,
    offset: ValueId,
    target: Option<ValueId>,
}

struct Forward {
    out: ValueId,
    /// Per latent group, KL(q || p) summed over its elements: [B].
    kls: Vec<ValueId>,
    /// Sum over groups of log q(z) - log p(z) at the sampled z: [B].
    log_ratio: Option<ValueId>,
}

fn widths(width: usize) -> [usize; 4] {
    // 32x32, 16x16, 8x8, 4x4
    [(width / 2).max(1), width, width, width]
}

fn encoder(net: &mut Net, name: &str, x: ValueId, width: usize) -> Result<[ValueId; 4]> {
    let w = widths(width);
    net.scoped(name, |net| {
        let f32_ = net.conv("stem", x, w[0], 3, 1, 1)?;
        let f32_ = net.encoder_cell("cell32", f32_)?;
        let f16 = net.conv("down16", f32_, w[1], 3, 2, 1)?;
        let f16 = net.encoder_cell("cell16", f16)?;
        let f8 = net.conv("down8", f16, w[2], 3, 2, 1)?;
        let f8 = net.encoder_cell("cell8", f8)?;
        let f4 = net.conv("down4", f8, w[3], 3, 2, 1)?;
        let f4 = net.encoder_cell("cell4", f4)?;
        Ok([f32_, f16, f8, f4])
    })
}

fn dims_i64(g: &Graph, v: ValueId) -> Vec<i64> {
    g.shape(v).dims().iter().map(|&d| d as i64).collect()
}

/// [B*3, C, h, w] -> [B, 3, C, h, w].
fn per_view(g: &mut Graph, f: ValueId) -> Result<ValueId> {
    let d = dims_i64(g, f);
    g.reshape(f, &[d[0] / MAX_VIEWS as i64, MAX_VIEWS as i64, d[1], d[2], d[3]])
}

/// Max or mean over the present views: [B*3, C, h, w] -> [B, C, h, w].
/// Without `with`: 0 where no view is present. With the generator's
/// features `with` (the `All` variants): they join the views as one more,
/// always present, member of the aggregate.
fn aggregate(g: &mut Graph, kind: AggKind, f: ValueId, with: Option<ValueId>, inp: &Inputs) -> Result<ValueId> {
    let pv = per_view(g, f)?;
    let one = g.scalar(1.0)?;
    match kind {
        AggKind::Max | AggKind::Bayes => {
            let absent = g.scalar(ABSENT_GAP)?;
            let missing = g.sub(inp.present, one)?;
            let bias = g.mul(missing, absent)?;
            let pv = g.add(pv, bias)?;
            let m = g.reduce_max(pv, 1, false)?;
            match with {
                Some(feat) => g.maximum(m, feat),
                None => g.mul(m, inp.any),
            }
        }
        AggKind::Mean => {
            let w = g.mul(pv, inp.present)?;
            let s = g.sum(w, 1, false)?;
            let count = g.sum(inp.present, 1, false)?;
            match with {
                Some(feat) => {
                    let s = g.add(s, feat)?;
                    let count = g.add(count, one)?;
                    g.div(s, count)
                }
                None => {
                    let count = g.maximum(count, one)?;
                    g.div(s, count)
                }
            }
        }
    }
}

/// Splits [.., 2Z, ..] (axis `axis`) into a mean and a bounded log sigma.
fn gaussian_params(g: &mut Graph, raw: ValueId, axis: i64) -> Result<(ValueId, ValueId)> {
    let (mu, ls) = halves(g, raw, axis)?;
    Ok((mu, bounded(g, ls)?))
}

/// Splits [.., 2Z, ..] (axis `axis`) into its first and second Z channels.
fn halves(g: &mut Graph, raw: ValueId, axis: i64) -> Result<(ValueId, ValueId)> {
    let two_z = g.shape(raw).dims()[axis as usize] as i64;
    let first = g.slice(raw, axis, 0, two_z / 2, 1)?;
    let second = g.slice(raw, axis, two_z / 2, two_z, 1)?;
    Ok((first, second))
}

/// A log sigma squashed into (-BOUND, BOUND): BOUND tanh(x / BOUND).
fn bounded(g: &mut Graph, log_sigma: ValueId) -> Result<ValueId> {
    let inv = g.scalar(1.0 / LOG_SIGMA_BOUND)?;
    let bound = g.scalar(LOG_SIGMA_BOUND)?;
    let ls = g.mul(log_sigma, inv)?;
    let ls = g.tanh(ls)?;
    g.mul(ls, bound)
}

/// log N(z; mu, sigma) up to the constant -0.5 ln(2 pi), summed per sample: [B].
fn log_density(g: &mut Graph, z: ValueId, mu: ValueId, ls: ValueId) -> Result<ValueId> {
    let d = g.sub(z, mu)?;
    let nls = g.neg(ls)?;
    let inv = g.exp(nls)?;
    let e = g.mul(d, inv)?;
    let e2 = g.mul(e, e)?;
    let half = g.scalar(-0.5)?;
    let q = g.mul(e2, half)?;
    let q = g.sub(q, ls)?;
    per_sample_sum(g, q)
}

fn per_sample_sum(g: &mut Graph, x: ValueId) -> Result<ValueId> {
    let b = g.shape(x).dims()[0] as i64;
    let flat = g.reshape(x, &[b, -1])?;
    g.sum(flat, 1, false)
}

/// Bayesian aggregation (Volpp et al. 2021) of per-view Gaussians with a base
/// Gaussian (mu0, ls0; N(0, I) when None): precisions add, means are
/// precision-weighted. Per-view params come from one conv applied to every view.
fn bayes_prior(
    net: &mut Net,
    name: &str,
    per_view_in: ValueId,
    base: Option<(ValueId, ValueId)>,
    inp: &Inputs,
    z: usize,
) -> Result<(ValueId, ValueId)> {
    let t = net.g.silu(per_view_in)?;
    let raw = net.conv(name, t, 2 * z, 3, 1, 1)?;
    let raw = per_view(net.g, raw)?;
    let g = &mut *net.g;
    let (mu_i, ls_i) = gaussian_params(g, raw, 2)?;
    let m2 = g.scalar(-2.0)?;
    let t = g.mul(ls_i, m2)?;
    let prec_i = g.exp(t)?;
    let prec_i = g.mul(prec_i, inp.present)?;
    let weighted = g.mul(prec_i, mu_i)?;
    let mut prec = g.sum(prec_i, 1, false)?;
    let mut num = g.sum(weighted, 1, false)?;
    match base {
        Some((mu0, ls0)) => {
            let t = g.mul(ls0, m2)?;
            let p0 = g.exp(t)?;
            prec = g.add(prec, p0)?;
            let w0 = g.mul(p0, mu0)?;
            num = g.add(num, w0)?;
        }
        None => {
            let one = g.scalar(1.0)?;
            prec = g.add(prec, one)?;
        }
    }
    let mu = g.div(num, prec)?;
    let lp = g.log(prec)?;
    let mhalf = g.scalar(-0.5)?;
    let ls = g.mul(lp, mhalf)?;
    Ok((mu, ls))
}

/// g [B, C, h, w] added to every view's features [B*3, C, h, w].
fn add_to_views(g: &mut Graph, f: ValueId, feat: ValueId) -> Result<ValueId> {
    let d = dims_i64(g, feat);
    let gv = g.reshape(feat, &[d[0], 1, d[1], d[2], d[3]])?;
    let pv = per_view(g, f)?;
    let s = g.add(pv, gv)?;
    g.reshape(s, &[d[0] * MAX_VIEWS as i64, d[1], d[2], d[3]])
}

/// A diagonal Gaussian over one latent group's elements.
#[derive(Clone, Copy)]
struct Gaussian {
    mu: ValueId,
    log_sigma: ValueId,
}

/// Fig. 5.2 from left to right: the context encoder over the views (and,
/// where the model has a posterior, the target encoder), the top of the
/// generator, one latent group after the other, then the generator's
/// upsampling path to the output distribution's parameters.
fn forward(net: &mut Net, cfg: &Config, mode: Mode, inp: &Inputs, noise_seed: u64) -> Result<Forward> {
    let width = cfg.width;
    let batch = net.g.shape(inp.present).dims()[0];
    let ctx = encoder(net, "context", inp.views, width)?;
    let tgt = match (mode, inp.target) {
        (Mode::Train | Mode::Score, Some(t)) if cfg.arch.latent() => Some(encoder(net, "target", t, width)?),
        _ => None,
    };
    let mut feat = generator_top(net, cfg, inp, &ctx, batch)?;
    let mut fwd = Forward { out: feat, kls: Vec::new(), log_ratio: None };
    let mut side = 4;
    for (l, &gside) in cfg.groups().iter().enumerate() {
        if gside != side {
            feat = generator_up8(net, cfg, feat)?;
            side = gside;
        }
        let fi = if side == 4 { 3 } else { 2 };
        let group = LatentGroup { index: l, z_ch: cfg.size.latent, stream: 1 + l as u32 };
        feat = net.scoped(&format!("group{l}"), |net| {
            latent_group(net, cfg, mode, inp, &group, ctx[fi], tgt.map(|t| t[fi]), feat, noise_seed, &mut fwd)
        })?;
    }
    if side == 4 {
        feat = generator_up8(net, cfg, feat)?;
    }
    fwd.out = generator_tail(net, cfg, inp, &ctx, feat)?;
    Ok(fwd)
}

/// The generator's first feature map: the learned 4x4 vector h, and for the
/// baselines (no latent groups to carry the views) the aggregated views.
fn generator_top(net: &mut Net, cfg: &Config, inp: &Inputs, ctx: &[ValueId; 4], batch: usize) -> Result<ValueId> {
    let width = cfg.width;
    let h = net.zeros_parameter("h", &[1, width, 4, 4])?;
    let feat = net.g.expand(h, &Shape::new([batch, width, 4, 4]))?;
    if cfg.arch == Arch::FusionVae {
        return Ok(feat);
    }
    let a = aggregate(net.g, AggKind::Max, ctx[3], None, inp)?;
    net.g.add(feat, a)
}

/// From the 4x4 groups to the 8x8 ones: a generator cell, then 2x up.
fn generator_up8(net: &mut Net, cfg: &Config, feat: ValueId) -> Result<ValueId> {
    let feat = net.decoder_cell("gen.cell4", feat, 2)?;
    net.up("gen.up8", feat, widths(cfg.width)[2])
}

/// One latent group l of the hierarchy.
struct LatentGroup {
    index: usize,
    /// Latent channels.
    z_ch: usize,
    /// The Philox stream of its noise.
    stream: u32,
}

impl LatentGroup {
    fn first(&self) -> bool {
        self.index == 0
    }
}

/// Latent group l (inside its name scope `group<l>`): the prior
/// p_l(z_l | x, z_<l) from the aggregated views and the generator's features,
/// z_l sampled from the posterior q_l(z_l | y, z_<l) where there is a target
/// (recording KL(q_l || p_l), and for scoring log q - log p), else from the
/// prior; then z_l joins the generator's features through a 1x1 conv and a
/// generator cell.
#[allow(clippy::too_many_arguments)]
fn latent_group(
    net: &mut Net,
    cfg: &Config,
    mode: Mode,
    inp: &Inputs,
    group: &LatentGroup,
    ctx_f: ValueId,
    tgt_f: Option<ValueId>,
    feat: ValueId,
    noise_seed: u64,
    fwd: &mut Forward,
) -> Result<ValueId> {
    let views = aggregate(net.g, cfg.agg.kind, ctx_f, None, inp)?;
    let p = prior(net, cfg, inp, group, ctx_f, views, feat)?;
    let z = match tgt_f {
        Some(tf) => {
            let q = posterior(net, cfg, group, tf, views, feat, p)?;
            let z = net.g.gaussian_sample(q.mu, q.log_sigma, inp.offset, noise_seed, group.stream)?;
            let kl = net.g.gaussian_kl(q.mu, q.log_sigma, p.mu, p.log_sigma)?;
            fwd.kls.push(per_sample_sum(net.g, kl)?);
            if mode == Mode::Score {
                let lq = log_density(net.g, z, q.mu, q.log_sigma)?;
                let lp = log_density(net.g, z, p.mu, p.log_sigma)?;
                let r = net.g.sub(lq, lp)?;
                fwd.log_ratio = Some(match fwd.log_ratio {
                    Some(acc) => net.g.add(acc, r)?,
                    None => r,
                });
            }
            z
        }
        None => {
            // Temperature t: sigma -> t sigma, as log sigma + ln t (no node at t = 1, so the bits stay).
            let log_sigma = if cfg.temperature == 1.0 {
                p.log_sigma
            } else {
                let ln_t = net.g.scalar(f64::from(cfg.temperature).ln())?;
                net.g.add(p.log_sigma, ln_t)?
            };
            net.g.gaussian_sample(p.mu, log_sigma, inp.offset, noise_seed, group.stream)?
        }
    };
    let zf = net.conv("z", z, cfg.width, 1, 1, 1)?;
    let feat = net.g.add(feat, zf)?;
    net.decoder_cell("cell", feat, 2)
}

/// The prior p_l(z_l | x, z_<l) (sec. 5.3.2). With Bayesian aggregation
/// each view gives a Gaussian and they are fused with a base Gaussian (the
/// generator's, for the `All` variants after the first group). Otherwise one
/// conv reads the aggregated views (`views`), plus the generator's features
/// after the first group: added (`Add`) or as one more member of the
/// aggregate (`All`). Without any view the first prior is N(0, I).
fn prior(
    net: &mut Net,
    cfg: &Config,
    inp: &Inputs,
    group: &LatentGroup,
    ctx_f: ValueId,
    views: ValueId,
    feat: ValueId,
) -> Result<Gaussian> {
    let (first, z_ch) = (group.first(), group.z_ch);
    if cfg.agg.kind == AggKind::Bayes {
        // Add: each view's features plus the generator's; All (and the first group): the views alone.
        let per_view_in = if first || cfg.agg.all { ctx_f } else { add_to_views(net.g, ctx_f, feat)? };
        let base = if !first && cfg.agg.all {
            let t = net.g.silu(feat)?;
            let raw = net.conv("prior_gen", t, 2 * z_ch, 3, 1, 1)?;
            Some(gaussian_params(net.g, raw, 1)?)
        } else {
            None
        };
        let (mu, log_sigma) = bayes_prior(net, "prior", per_view_in, base, inp, z_ch)?;
        return Ok(Gaussian { mu, log_sigma });
    }
    let prior_in = if first {
        views
    } else if cfg.agg.all {
        aggregate(net.g, cfg.agg.kind, ctx_f, Some(feat), inp)?
    } else {
        net.g.add(views, feat)?
    };
    let t = net.g.silu(prior_in)?;
    let raw = net.conv("prior", t, 2 * z_ch, 3, 1, 1)?;
    let (mu, ls) = gaussian_params(net.g, raw, 1)?;
    if first {
        // No view: p_1 = N(0, I).
        return Ok(Gaussian { mu: net.g.mul(mu, inp.any)?, log_sigma: net.g.mul(ls, inp.any)? });
    }
    Ok(Gaussian { mu, log_sigma: ls })
}

/// The approximate posterior q_l(z_l | y, z_<l) from the target's features
/// and the generator's (after the first group); `TargetAndViews` (Table
/// 5.5's ablation) adds the aggregated views: q(z | x, y). `Residual`
/// reads what q(z | y) reads but states it relative to the prior `p`
/// (NVAE's residual normal): the conv gives the shift of the prior's mean
/// and log sigma, and the sum is bounded as every log sigma is.
fn posterior(
    net: &mut Net,
    cfg: &Config,
    group: &LatentGroup,
    tgt_f: ValueId,
    views: ValueId,
    feat: ValueId,
    p: Gaussian,
) -> Result<Gaussian> {
    let mut post_in = if group.first() { tgt_f } else { net.g.add(tgt_f, feat)? };
    if cfg.posterior == Posterior::TargetAndViews {
        post_in = net.g.add(post_in, views)?;
    }
    let t = net.g.silu(post_in)?;
    let raw = net.conv("posterior", t, 2 * group.z_ch, 3, 1, 1)?;
    if cfg.posterior == Posterior::Residual {
        let (d_mu, d_ls) = halves(net.g, raw, 1)?;
        let mu = net.g.add(p.mu, d_mu)?;
        let ls = net.g.add(p.log_sigma, d_ls)?;
        return Ok(Gaussian { mu, log_sigma: bounded(net.g, ls)? });
    }
    let (mu, log_sigma) = gaussian_params(net.g, raw, 1)?;
    Ok(Gaussian { mu, log_sigma })
}

/// The generator from 8x8 up to 32x32 (with the `+S` baselines' skip
/// connections from the aggregated views at every scale), then the output
/// distribution's parameters.
fn generator_tail(net: &mut Net, cfg: &Config, inp: &Inputs, ctx: &[ValueId; 4], feat: ValueId) -> Result<ValueId> {
    let w = widths(cfg.width);
    let mut feat = feat;
    if cfg.arch.skips() {
        let a = aggregate(net.g, AggKind::Max, ctx[2], None, inp)?;
        feat = net.g.add(feat, a)?;
    }
    feat = net.decoder_cell("gen.cell8", feat, 2)?;
    for (fi, res) in [(1usize, 16), (0, 32)] {
        feat = net.up(&format!("gen.up{res}"), feat, w[fi])?;
        if cfg.arch.skips() {
            let a = aggregate(net.g, AggKind::Max, ctx[fi], None, inp)?;
            feat = net.g.add(feat, a)?;
        }
        feat = net.decoder_cell(&format!("gen.cell{res}"), feat, 2)?;
    }
    let t = net.bn("out.bn", feat)?;
    let t = net.g.silu(t)?;
    net.conv("out.conv", t, cfg.likelihood.channels(), 3, 1, 1)
}

/// -log p(target | decoder output) summed per sample: [B] (nats).
fn reconstruction(g: &mut Graph, likelihood: Likelihood, out: ValueId, target: ValueId) -> Result<ValueId> {
    let nll = match likelihood {
        Likelihood::Bernoulli => g.bernoulli_nll(out, target)?,
        Likelihood::Logistic(m) => g.logistic_mixture_nll(out, target, m, 256)?,
    };
    per_sample_sum(g, nll)
}

/// The decoder's mean image in [0, 1]: [B, 1, 32, 32].
fn mean_image(g: &mut Graph, likelihood: Likelihood, out: ValueId) -> Result<ValueId> {
    match likelihood {
        Likelihood::Bernoulli => g.sigmoid(out),
        Likelihood::Logistic(m) => {
            let m = m as i64;
            let logits = g.slice(out, 1, 0, m, 1)?;
            let means = g.slice(out, 1, m, 2 * m, 1)?;
            let pi = g.softmax(logits, 1)?;
            let e = g.mul(pi, means)?;
            let e = g.sum(e, 1, true)?;
            let (one, half, zero) = (g.scalar(1.0)?, g.scalar(0.5)?, g.scalar(0.0)?);
            let e = g.add(e, one)?;
            let e = g.mul(e, half)?;
            let e = g.maximum(e, zero)?;
            g.minimum(e, one)
        }
    }
}

/// The training objective, eq. 5.5, per data dimension: the reconstruction
/// NLL plus beta times the alpha_l-weighted KL terms of the latent groups,
/// averaged over the batch. beta (the KL warm-up) and the blend of the KL
/// balancing (NVAE's alpha_l, normalised to mean 1, without gradient) are
/// inputs, so one graph serves the whole schedule. Also outputs the
/// reconstruction, the KL and each group's KL (per dimension) for the log.
fn objective_eq_5_5(g: &mut Graph, cfg: &Config, fwd: &Forward, target: ValueId, batch: usize) -> Result<ValueId> {
    let recon = reconstruction(g, cfg.likelihood, fwd.out, target)?;
    let per_dim = g.scalar(1.0 / PIXELS as f64)?;
    let mut total = recon;
    let recon_mean = g.mean(recon, 0, false)?;
    let recon_dim = g.mul(recon_mean, per_dim)?;
    g.output("recon", recon_dim)?;
    if !fwd.kls.is_empty() {
        let beta = g.input(BETA, DType::F32, Shape::scalar())?;
        let balance = g.input(BALANCE, DType::F32, Shape::scalar())?;
        let cols: Vec<ValueId> = fwd.kls.iter().map(|&k| g.reshape(k, &[batch as i64, 1])).collect::<Result<_>>()?;
        let kl = g.concat(&cols, 1)?;
        let kl_mean = g.mean(kl, 0, false)?;
        let alpha = kl_balancing_alpha(g, cfg, kl_mean, balance)?;
        let weighted = g.mul(kl, alpha)?;
        let weighted = g.sum(weighted, 1, false)?;
        let weighted = g.mul(weighted, beta)?;
        total = g.add(total, weighted)?;
        let kl_total = g.sum(kl, 1, false)?;
        let kl_m = g.mean(kl_total, 0, false)?;
        let kl_dim = g.mul(kl_m, per_dim)?;
        g.output("kl", kl_dim)?;
        g.output("kl_groups", kl_mean)?;
    }
    let mean_total = g.mean(total, 0, false)?;
    g.mul(mean_total, per_dim)
}

/// alpha_l of eq. 5.5: each group's share of the batch's KL (`kl_mean` [L])
/// relative to NVAE's size prior, normalised to mean 1, without gradient;
/// blended with 1 by `balance` (0 at the start of training, 1 after it).
fn kl_balancing_alpha(g: &mut Graph, cfg: &Config, kl_mean: ValueId, balance: ValueId) -> Result<ValueId> {
    let floor = g.scalar(0.01)?;
    let share = g.add(kl_mean, floor)?;
    let share = g.stop_gradient(share)?;
    let priors: Vec<ValueId> =
        balance_prior(cfg).into_iter().map(|p| g.fill(p, DType::F32, [1])).collect::<Result<_>>()?;
    let prior = g.concat(&priors, 0)?;
    let coeff = g.div(share, prior)?;
    let mc = g.mean(coeff, 0, false)?;
    let coeff = g.div(coeff, mc)?;
    let one = g.scalar(1.0)?;
    let coeff_m1 = g.sub(coeff, one)?;
    let shift = g.mul(coeff_m1, balance)?;
    g.add(shift, one)
}

/// NVAE's KL balancing weights per group before normalisation: bigger
/// spatial groups and scales with fewer groups get proportionally less.
fn balance_prior(cfg: &Config) -> Vec<f64> {
    let groups = cfg.groups();
    groups
        .iter()
        .map(|&side| {
            let at_scale = groups.iter().filter(|&&s| s == side).count() as f64;
            ((side / 4) * (side / 4)) as f64 / at_scale
        })
        .collect()
}

/// Builds one of the graphs for `batch` samples.
pub fn build(cfg: &Config, mode: Mode, batch: usize) -> Result<Built> {
    let mut g = Graph::new();
    let views = g.input(VIEWS, DType::F32, [batch * MAX_VIEWS, 1, SIDE, SIDE])?;
    let present = g.input(PRESENT, DType::F32, [batch, MAX_VIEWS, 1, 1, 1])?;
    let offset = g.input(OFFSET, DType::U32, [2])?;
    let target =
        if mode == Mode::Generate { None } else { Some(g.input(TARGET, DType::F32, [batch, 1, SIDE, SIDE])?) };
    let any = g.reduce_max(present, 1, false)?;
    let inp = Inputs { views, present, any, offset, target };
    let noise_seed = if mode == Mode::Train { cfg.seed } else { EVAL_NOISE_SEED };
    // Batch statistics when training, and when generating to readjust the running ones (temperature.rs).
    let batch_stats = mode == Mode::Train || (mode == Mode::Generate && cfg.bn_batch_stats);
    let mut net = Net::new(&mut g, batch_stats);
    let fwd = forward(&mut net, cfg, mode, &inp, noise_seed)?;
    let params = net.parameters();
    let init = net.init(cfg.seed)?;
    drop(net);
    let parameters = params.iter().map(|&p| g.shape(p).numel()).sum();
    match mode {
        Mode::Generate => {
            let mean = mean_image(&mut g, cfg.likelihood, fwd.out)?;
            g.output("mean", mean)?;
        }
        Mode::Score => {
            let recon = reconstruction(&mut g, cfg.likelihood, fwd.out, target.expect("score has a target"))?;
            let nr = g.neg(recon)?;
            let lw = match fwd.log_ratio {
                Some(r) => g.sub(nr, r)?,
                None => nr,
            };
            g.output("log_weight", lw)?;
            g.output("recon", recon)?;
        }
        Mode::Train => {
            let target = target.expect("train has a target");
            let loss = objective_eq_5_5(&mut g, cfg, &fwd, target, batch)?;
            g.output("loss", loss)?;
            Optimizer::adamax().with_clip_grad_norm(GRAD_CLIP).minimize(&mut g, loss, &params)?;
        }
    }
    Ok(Built { graph: g, parameters, init })
}

/// Trainable parameters of a configuration.
pub fn parameter_count(cfg: &Config) -> Result<usize> {
    // The scoring graph holds both encoders: every parameter.
    Ok(build(cfg, Mode::Score, 1)?.parameters)
}

/// The feature width of `cfg.arch` that gives about as many parameters as
/// FusionVAE at the size's width (the dissertation compares architectures
/// of similar size). FusionVAE itself keeps the size's width.
pub fn matched_width(cfg: &Config) -> Result<usize> {
    if cfg.arch == Arch::FusionVae {
        return Ok(cfg.size.width);
    }
    let reference = parameter_count(&Config { arch: Arch::FusionVae, width: cfg.size.width, ..cfg.clone() })?;
    let mut best = (usize::MAX, cfg.size.width);
    for width in (4..=4 * cfg.size.width).step_by(2) {
        let n = parameter_count(&Config { width, ..cfg.clone() })?;
        let diff = n.abs_diff(reference);
        if diff < best.0 {
            best = (diff, width);
        }
        if n > reference {
            break;
        }
    }
    Ok(best.1)
}
