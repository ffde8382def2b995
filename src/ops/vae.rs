//! Latent-variable ops for VAEs (FusionVAE, ch. 5): reparameterised Gaussian
//! sampling with Philox noise, the analytic Gaussian KL, and two image
//! likelihoods, the Bernoulli (MNIST-like data) and the discretised logistic
//! mixture of Salimans et al. 2017 (PixelCNN++). Kernels: shaders/vae.wgsl.
//!
//! Gaussians are parameterised by mean and log standard deviation. The
//! likelihood ops return the negative log-likelihood in nats per element
//! (Bernoulli) or per pixel (mixture), so losses sum them.

use super::kernel::u32_of;
use super::testdata::{normal, uniform};
use super::uniforms::VaeKernelParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::rng::RngStream;
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// The mixture kernel keeps one log-probability per component in registers.
pub const MAX_MIXTURE: usize = 32;
/// PixelCNN++'s lower bound on log scales (keeps the logistic from collapsing).
pub const LOG_SCALE_MIN: f32 = -7.0;
/// Below this log bin mass (ln 1e-5, PixelCNN++'s threshold) the density at
/// the bin centre stands in for the mass.
pub const LOG_MASS_MIN: f32 = -11.512_925;

/// 1 - e^-w for w > 0, accurate for small w (a series below 0.05).
fn one_minus_exp_neg(w: f32) -> f32 {
    if w < 0.05 { w * (1.0 - w * (0.5 - w * (1.0 / 6.0 - w * (1.0 / 24.0)))) } else { 1.0 - (-w).exp() }
}

fn same_f32(op: &str, inputs: &[TensorInfo], names: &[&str]) -> Result<()> {
    let first = &inputs[0];
    for (t, name) in inputs.iter().zip(names) {
        if t.dtype != DType::F32 || t.shape != first.shape {
            return Err(shape_err!("{op}: input {name} is {t}, expected f32 {}", first.shape));
        }
    }
    u32_of(first.shape.numel(), "elements")?;
    Ok(())
}

/// The uniforms of every vae.wgsl kernel (its `Params` struct): `n`
/// elements or pixels, the Philox key and stream (sampling), the mixture's
/// components, channels, plane size and bins (likelihood).
struct VaeParams {
    n: usize,
    stream: u32,
    seed: u64,
    mix: usize,
    chans: usize,
    plane: usize,
    bins: u32,
}

impl VaeParams {
    fn elementwise(n: usize) -> VaeParams {
        VaeParams { n, stream: 0, seed: 0, mix: 0, chans: 0, plane: 1, bins: 0 }
    }
    fn build(&self) -> Result<VaeKernelParams> {
        Ok(VaeKernelParams {
            n: u32_of(self.n, "elements")?,
            stream: self.stream,
            seed_lo: self.seed as u32,
            seed_hi: (self.seed >> 32) as u32,
            one: 1.0,
            mix: self.mix as u32,
            chans: self.chans as u32,
            plane: u32_of(self.plane, "plane")?,
            bins: self.bins as f32,
        })
    }
}

fn elementwise_params(n: usize) -> Result<VaeKernelParams> {
    VaeParams::elementwise(n).build()
}

fn softplus(x: f32) -> f32 {
    x.max(0.0) + (1.0 + (-x.abs()).exp()).ln()
}

fn sigmoid(x: f32) -> f32 {
    crate::ops::elementwise::sigmoid_ref(x)
}

// ---------------------------------------------------------------- sampling

/// z = mu + exp(log_sigma) * eps with eps ~ N(0, 1) from Philox (seed,
/// stream, offset): the same stream layout as `random_normal`, so the noise
/// is bit-identical on CPU and GPU. Inputs: mu, log_sigma (same shape), offset
/// u32[2] (advanced by the caller per run). Gradients: dmu = dz,
/// dlog_sigma = dz (z - mu).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussianSample {
    pub seed: u64,
    pub stream: u32,
}

impl GaussianSample {
    /// The standard normal noise this op adds for `n` elements at run offset `offset`.
    pub fn noise(&self, n: usize, offset: u64) -> Vec<f32> {
        RngStream { seed: self.seed, stream: self.stream, offset }.normal(n)
    }
}

fn offset_of(t: &Tensor) -> Result<u64> {
    let w = t.as_u32()?;
    Ok(w[0] as u64 | (w[1] as u64) << 32)
}

impl Op for GaussianSample {
    fn name(&self) -> &'static str {
        "gaussian_sample"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("gaussian_sample", inputs, 3, 3)?;
        same_f32("gaussian_sample", &inputs[..2], &["mu", "log_sigma"])?;
        let o = &inputs[2];
        if o.dtype != DType::U32 || o.shape.dims() != [2] {
            return Err(shape_err!("gaussian_sample: input offset is {o}, expected u32[2] (low word, high word)"));
        }
        u32_of(inputs[0].shape.numel().div_ceil(4), "Philox blocks")?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (mu, ls) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let eps = self.noise(mu.len(), offset_of(inputs[2])?);
        // The product feeds a sum: the GPU multiplies it by `one` (see src/rng.rs).
        let z = mu.iter().zip(ls).zip(&eps).map(|((&m, &l), &e)| m + (l.exp() * e) * 1.0).collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), z)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.numel();
        let params = VaeParams { stream: self.stream, seed: self.seed, ..VaeParams::elementwise(n) }.build()?;
        Ok(vec![
            Dispatch::new("vae", "gaussian_sample")
                .uniforms(params)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .groups(cx.grid(n.div_ceil(4), 64)),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dz) = d[0] else { return Ok(vec![None, None, None]) };
        // z - mu = sigma * eps: the noise need not be kept.
        let scaled = g.sub(outputs[0], inputs[0])?;
        let dls = g.mul(dz, scaled)?;
        Ok(vec![Some(dz), Some(dls), None])
    }
}

// ---------------------------------------------------------------- KL

/// KL(N(mu_q, e^{2 lq}) || N(mu_p, e^{2 lp})) per element:
/// lp - lq + (e^{2 lq} + (mu_q - mu_p)^2) / (2 e^{2 lp}) - 1/2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GaussianKl;

/// The terms both KL kernels share: (mu_q - mu_p, sigma_q^2 / sigma_p^2, (mu_q - mu_p)^2 / sigma_p^2).
fn kl_terms(mq: f32, lq: f32, mp: f32, lp: f32) -> (f32, f32, f32) {
    let d = mq - mp;
    (d, (2.0 * (lq - lp)).exp(), (d * d) * (-2.0 * lp).exp())
}

impl Op for GaussianKl {
    fn name(&self) -> &'static str {
        "gaussian_kl"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("gaussian_kl", inputs, 4, 4)?;
        same_f32("gaussian_kl", inputs, &["mu_q", "log_sigma_q", "mu_p", "log_sigma_p"])?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let v: Vec<&[f32]> = inputs.iter().map(|t| t.as_f32()).collect::<Result<_>>()?;
        let out = (0..v[0].len())
            .map(|i| {
                let (_, r, t) = kl_terms(v[0][i], v[1][i], v[2][i], v[3][i]);
                0.5 * (r + t - 1.0) - (v[1][i] - v[3][i])
            })
            .collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.numel();
        let mut d = Dispatch::new("vae", "gaussian_kl").uniforms(elementwise_params(n)?);
        for i in 0..4 {
            d = d.read(Slot::In(i));
        }
        Ok(vec![d.write(Slot::Out(0)).groups(cx.grid(n, 64))])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None; 4]) };
        let grads = g.apply(Arc::new(GaussianKlBackward), &[inputs[0], inputs[1], inputs[2], inputs[3], dy])?;
        Ok(grads.into_iter().map(Some).collect())
    }
}

/// Gradients of gaussian_kl for its four inputs from (mu_q, lq, mu_p, lp, dy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GaussianKlBackward;

impl Op for GaussianKlBackward {
    fn name(&self) -> &'static str {
        "gaussian_kl_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("gaussian_kl_backward", inputs, 5, 5)?;
        same_f32("gaussian_kl_backward", inputs, &["mu_q", "log_sigma_q", "mu_p", "log_sigma_p", "dy"])?;
        Ok(vec![inputs[0].clone(); 4])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let v: Vec<&[f32]> = inputs.iter().map(|t| t.as_f32()).collect::<Result<_>>()?;
        let n = v[0].len();
        let mut out: Vec<Vec<f32>> = (0..4).map(|_| Vec::with_capacity(n)).collect();
        for i in 0..n {
            let g = v[4][i];
            let (d, r, t) = kl_terms(v[0][i], v[1][i], v[2][i], v[3][i]);
            let inv_vp = (-2.0 * v[3][i]).exp();
            out[0].push(g * (d * inv_vp));
            out[1].push(g * (r - 1.0));
            out[2].push(-g * (d * inv_vp));
            out[3].push(g * (1.0 - r - t));
        }
        out.into_iter().map(|o| Tensor::from_f32(inputs[0].shape().clone(), o)).collect()
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.numel();
        let mut d = Dispatch::new("vae", "gaussian_kl_backward").uniforms(elementwise_params(n)?);
        for i in 0..5 {
            d = d.read(Slot::In(i));
        }
        // Kernel outputs are (dmq, dlq, dmp, dlp) in binding order.
        for o in 0..4 {
            d = d.write(Slot::Out(o));
        }
        Ok(vec![d.groups(cx.grid(n, 64))])
    }
}

// ---------------------------------------------------------------- Bernoulli

/// -log Bernoulli(x | sigmoid(logits)) = softplus(l) - x l per element, stable;
/// x may be any value in [0, 1] (continuous relaxation, as NVAE uses for MNIST).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BernoulliNll;

impl Op for BernoulliNll {
    fn name(&self) -> &'static str {
        "bernoulli_nll"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("bernoulli_nll", inputs, 2, 2)?;
        same_f32("bernoulli_nll", inputs, &["logits", "x"])?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (l, x) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let out = l.iter().zip(x).map(|(&l, &x)| softplus(l) - x * l).collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.numel();
        Ok(vec![
            Dispatch::new("vae", "bernoulli_nll")
                .uniforms(elementwise_params(n)?)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 64)),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let grads = g.apply(Arc::new(BernoulliNllBackward), &[inputs[0], inputs[1], dy])?;
        Ok(grads.into_iter().map(Some).collect())
    }
}

/// Gradients of bernoulli_nll from (logits, x, dy): (sigmoid(l) - x) dy and -l dy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BernoulliNllBackward;

impl Op for BernoulliNllBackward {
    fn name(&self) -> &'static str {
        "bernoulli_nll_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("bernoulli_nll_backward", inputs, 3, 3)?;
        same_f32("bernoulli_nll_backward", inputs, &["logits", "x", "dy"])?;
        Ok(vec![inputs[0].clone(); 2])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (l, x, dy) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let dl = (0..l.len()).map(|i| dy[i] * (sigmoid(l[i]) - x[i])).collect();
        let dx = (0..l.len()).map(|i| -dy[i] * l[i]).collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dl)?, Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.numel();
        Ok(vec![
            Dispatch::new("vae", "bernoulli_nll_backward")
                .uniforms(elementwise_params(n)?)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups(cx.grid(n, 64)),
        ])
    }
}

// ---------------------------------------------------------------- logistic mixture

/// The discretised logistic mixture likelihood (Salimans et al. 2017) per
/// pixel. params [N, P, H, W] with P = M logits, C*M means, C*M log scales
/// and, for C = 3, 3*M channel coefficients (tanh-squashed; the green mean
/// moves with red, blue with red and green); x [N, C, H, W] in [0, 1],
/// mapped to [-1, 1] and discretised into `bins` levels. Output: -log p per
/// pixel [N, H, W] in nats. Log scales below -7 are clamped (no gradient).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogisticMixtureNll {
    pub mixtures: usize,
    pub bins: u32,
}

/// Parameter channels of a mixture with `m` components over `c` image channels.
pub fn mixture_params(m: usize, c: usize) -> usize {
    m * (1 + 2 * c + if c == 3 { 3 } else { 0 })
}

fn mixture_dims(
    op: &str,
    mixtures: usize,
    bins: u32,
    params: &TensorInfo,
    x: &TensorInfo,
) -> Result<(usize, usize, usize)> {
    if mixtures == 0 || mixtures > MAX_MIXTURE {
        return Err(Error::Attr(format!("{op}: mixtures must be 1..={MAX_MIXTURE}, got {mixtures}")));
    }
    if bins < 2 {
        return Err(Error::Attr(format!("{op}: bins must be at least 2, got {bins}")));
    }
    let xd = x.shape.dims();
    if x.dtype != DType::F32 || xd.len() != 4 || !(xd[1] == 1 || xd[1] == 3) {
        return Err(shape_err!("{op}: x is {x}, expected f32 [N, C, H, W] with C = 1 or 3"));
    }
    let (n, c, h, w) = (xd[0], xd[1], xd[2], xd[3]);
    let want = [n, mixture_params(mixtures, c), h, w];
    if params.dtype != DType::F32 || params.shape.dims() != want {
        return Err(shape_err!(
            "{op}: params are {params}, expected f32 {want:?} for {mixtures} components over {c} channels"
        ));
    }
    u32_of(params.shape.numel(), "parameter elements")?;
    Ok((n, c, h * w))
}

/// One pixel's view of the mixture parameters and data (the CPU reference).
struct MixPixel<'a> {
    par: &'a [f32],
    x: &'a [f32],
    m: usize,
    c: usize,
    plane: usize,
    n: usize,
    at: usize,
    bins: f32,
}

impl MixPixel<'_> {
    fn par(&self, k: usize) -> f32 {
        self.par[(self.n * mixture_params(self.m, self.c) + k) * self.plane + self.at]
    }
    fn par_index(&self, k: usize) -> usize {
        (self.n * mixture_params(self.m, self.c) + k) * self.plane + self.at
    }
    fn x(&self, ch: usize) -> f32 {
        2.0 * self.x[(self.n * self.c + ch) * self.plane + self.at] - 1.0
    }
    fn coeff_base(&self) -> usize {
        self.m + 2 * self.c * self.m
    }
    fn mean(&self, ch: usize, k: usize) -> f32 {
        let (m, base) = (self.m, self.coeff_base());
        let mut mu = self.par(m + ch * m + k);
        if ch == 1 {
            mu += self.par(base + k).tanh() * self.x(0);
        }
        if ch == 2 {
            mu = mu + self.par(base + m + k).tanh() * self.x(0) + self.par(base + 2 * m + k).tanh() * self.x(1);
        }
        mu
    }
    fn log_scale_index(&self, ch: usize, k: usize) -> usize {
        self.m + self.c * self.m + ch * self.m + k
    }
    /// (log p, d/dmu, d/dlog_scale) of channel `ch` under component `k`.
    fn channel(&self, ch: usize, k: usize) -> (f32, f32, f32) {
        channel_logp(self.x(ch), self.mean(ch, k), self.par(self.log_scale_index(ch, k)), self.bins)
    }
    fn logit_lse(&self) -> f32 {
        let mx = (0..self.m).map(|k| self.par(k)).fold(-3.4e38f32, f32::max);
        mx + (0..self.m).map(|k| (self.par(k) - mx).exp()).sum::<f32>().ln()
    }
    fn components(&self) -> (Vec<f32>, f32, f32) {
        let lse = self.logit_lse();
        let comp: Vec<f32> =
            (0..self.m).map(|k| self.par(k) - lse + (0..self.c).map(|ch| self.channel(ch, k).0).sum::<f32>()).collect();
        let mx = comp.iter().copied().fold(-3.4e38f32, f32::max);
        let total = mx + comp.iter().map(|v| (v - mx).exp()).sum::<f32>().ln();
        (comp, lse, total)
    }
}

/// log p of one discretised logistic and its derivatives in the mean and the
/// raw log scale; the branches of PixelCNN++ (edge bins, tiny mass fallback).
fn channel_logp(xc: f32, mu: f32, ls_raw: f32, bins: f32) -> (f32, f32, f32) {
    let ls = ls_raw.max(LOG_SCALE_MIN);
    let inv = (-ls).exp();
    let cen = xc - mu;
    let half_bin = 1.0 / (bins - 1.0);
    let pin = inv * (cen + half_bin);
    let mn = inv * (cen - half_bin);
    let mid = inv * cen;
    let (mut d_pin, mut d_min, mut d_mid, mut d_ls) = (0.0, 0.0, 0.0, 0.0);
    let l;
    if xc < -0.999 {
        l = pin - softplus(pin);
        d_pin = 1.0 - sigmoid(pin);
    } else if xc > 0.999 {
        l = -softplus(mn);
        d_min = -sigmoid(mn);
    } else {
        // log(sigmoid(pin) - sigmoid(mn)) without the cancellation of the
        // difference: sigmoid(a) - sigmoid(b) = sigmoid(a) sigmoid(-b) (1 - e^-(a-b)),
        // and a - b = 2 inv / (bins - 1) is known exactly.
        let w = 2.0 * inv * half_bin;
        let om = one_minus_exp_neg(w);
        let log_delta = -softplus(-pin) - softplus(mn) + om.ln();
        if log_delta > LOG_MASS_MIN {
            l = log_delta;
            let ratio = (-w).exp() / om;
            d_pin = sigmoid(-pin) + ratio;
            d_min = -sigmoid(mn) - ratio;
        } else {
            l = mid - ls - 2.0 * softplus(mid) - (0.5 * (bins - 1.0)).ln();
            d_mid = 1.0 - 2.0 * sigmoid(mid);
            d_ls = -1.0;
        }
    }
    let dmu = -inv * (d_pin + d_min + d_mid);
    let dls = if ls_raw < LOG_SCALE_MIN { 0.0 } else { d_ls - (pin * d_pin + mn * d_min + mid * d_mid) };
    (l, dmu, dls)
}

fn mixture_encode(
    cx: &EncodeCtx,
    mixtures: usize,
    bins: u32,
    entry: &'static str,
    reads: usize,
) -> Result<Vec<Dispatch>> {
    let (n, c, plane) = mixture_dims(entry, mixtures, bins, &cx.inputs[0], &cx.inputs[1])?;
    let pixels = n * plane;
    let params = VaeParams { mix: mixtures, chans: c, plane, bins, ..VaeParams::elementwise(pixels) }.build()?;
    let mut d = Dispatch::new("vae", entry).uniforms(params);
    for i in 0..reads {
        d = d.read(Slot::In(i));
    }
    Ok(vec![d.write(Slot::Out(0)).groups(cx.grid(pixels, 64))])
}

fn for_each_pixel(params: &Tensor, x: &Tensor, m: usize, bins: u32, mut f: impl FnMut(&MixPixel, usize)) -> Result<()> {
    let (par, xv) = (params.as_f32()?, x.as_f32()?);
    let d = x.dims();
    let (n, c, plane) = (d[0], d[1], d[2] * d[3]);
    for ni in 0..n {
        for at in 0..plane {
            let px = MixPixel { par, x: xv, m, c, plane, n: ni, at, bins: bins as f32 };
            f(&px, ni * plane + at);
        }
    }
    Ok(())
}

impl Op for LogisticMixtureNll {
    fn name(&self) -> &'static str {
        "logistic_mixture_nll"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("logistic_mixture_nll", inputs, 2, 2)?;
        mixture_dims("logistic_mixture_nll", self.mixtures, self.bins, &inputs[0], &inputs[1])?;
        let d = inputs[1].shape.dims();
        Ok(vec![TensorInfo::new(DType::F32, [d[0], d[2], d[3]])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = inputs[1].dims();
        let mut out = vec![0.0f32; d[0] * d[2] * d[3]];
        for_each_pixel(inputs[0], inputs[1], self.mixtures, self.bins, |px, i| out[i] = -px.components().2)?;
        Ok(vec![Tensor::from_f32([d[0], d[2], d[3]], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        mixture_encode(cx, self.mixtures, self.bins, "logistic_mixture_nll", 2)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let dp = g.apply1(
            Arc::new(LogisticMixtureNllBackward { mixtures: self.mixtures, bins: self.bins }),
            &[inputs[0], inputs[1], dy],
        )?;
        // The data is discretised: no gradient flows to it.
        Ok(vec![Some(dp), None])
    }
}

/// d params of logistic_mixture_nll from (params, x, dy [N, H, W]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogisticMixtureNllBackward {
    pub mixtures: usize,
    pub bins: u32,
}

impl Op for LogisticMixtureNllBackward {
    fn name(&self) -> &'static str {
        "logistic_mixture_nll_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let op = "logistic_mixture_nll_backward";
        expect_inputs(op, inputs, 3, 3)?;
        mixture_dims(op, self.mixtures, self.bins, &inputs[0], &inputs[1])?;
        let d = inputs[1].shape.dims();
        let want = [d[0], d[2], d[3]];
        if inputs[2].dtype != DType::F32 || inputs[2].shape.dims() != want {
            return Err(shape_err!("{op}: dy is {}, expected f32 {want:?}", inputs[2]));
        }
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let dy = inputs[2].as_f32()?;
        let mut out = vec![0.0f32; inputs[0].numel()];
        for_each_pixel(inputs[0], inputs[1], self.mixtures, self.bins, |px, i| {
            let g = dy[i];
            let (comp, lse, total) = px.components();
            let (m, c, base) = (px.m, px.c, px.coeff_base());
            for k in 0..m {
                let r = (comp[k] - total).exp();
                let pi = (px.par(k) - lse).exp();
                out[px.par_index(k)] = g * (pi - r);
                for ch in 0..c {
                    let (_, dmu, dls) = px.channel(ch, k);
                    let dmu = -g * r * dmu;
                    out[px.par_index(m + ch * m + k)] = dmu;
                    out[px.par_index(px.log_scale_index(ch, k))] = -g * r * dls;
                    if ch == 1 {
                        let t = px.par(base + k).tanh();
                        out[px.par_index(base + k)] = dmu * (1.0 - t * t) * px.x(0);
                    }
                    if ch == 2 {
                        let t1 = px.par(base + m + k).tanh();
                        let t2 = px.par(base + 2 * m + k).tanh();
                        out[px.par_index(base + m + k)] = dmu * (1.0 - t1 * t1) * px.x(0);
                        out[px.par_index(base + 2 * m + k)] = dmu * (1.0 - t2 * t2) * px.x(1);
                    }
                }
            }
        })?;
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        mixture_encode(cx, self.mixtures, self.bins, "logistic_mixture_nll_backward", 3)
    }
}

// ---------------------------------------------------------------- graph helpers

impl Graph {
    /// mu + exp(log_sigma) * eps, eps from Philox (seed, stream) at the run's `offset` (u32[2]).
    pub fn gaussian_sample(
        &mut self,
        mu: ValueId,
        log_sigma: ValueId,
        offset: ValueId,
        seed: u64,
        stream: u32,
    ) -> Result<ValueId> {
        self.apply1(Arc::new(GaussianSample { seed, stream }), &[mu, log_sigma, offset])
    }
    /// Elementwise KL(q || p) of diagonal Gaussians given by means and log standard deviations.
    pub fn gaussian_kl(
        &mut self,
        mu_q: ValueId,
        log_sigma_q: ValueId,
        mu_p: ValueId,
        log_sigma_p: ValueId,
    ) -> Result<ValueId> {
        self.apply1(Arc::new(GaussianKl), &[mu_q, log_sigma_q, mu_p, log_sigma_p])
    }
    /// Elementwise -log Bernoulli(x | sigmoid(logits)).
    pub fn bernoulli_nll(&mut self, logits: ValueId, x: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(BernoulliNll), &[logits, x])
    }
    /// Per-pixel -log p(x) under a discretised logistic mixture (see LogisticMixtureNll).
    pub fn logistic_mixture_nll(&mut self, params: ValueId, x: ValueId, mixtures: usize, bins: u32) -> Result<ValueId> {
        self.apply1(Arc::new(LogisticMixtureNll { mixtures, bins }), &[params, x])
    }
}

// ---------------------------------------------------------------- registry

const MIX_ATTRS: &[AttrSpec] = &[
    AttrSpec { name: "mixtures", doc: "integer (required): components M" },
    AttrSpec { name: "bins", doc: "integer = 256: discretisation levels" },
];

fn mix_attrs(a: &Attrs) -> Result<(usize, u32)> {
    let m = a.u64("mixtures", 0)? as usize;
    let bins = u32::try_from(a.u64("bins", 256)?).map_err(|_| Error::Attr("bins must fit in 32 bits".into()))?;
    Ok((m, bins))
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "gaussian_sample",
            summary: "reparameterised z = mu + exp(log_sigma) * eps, eps from Philox",
            inputs: &["mu", "log_sigma", "offset"],
            outputs: &["z"],
            attrs: &[AttrSpec { name: "seed", doc: "integer = 0" }, AttrSpec { name: "stream", doc: "integer = 0" }],
            build: |a: &Attrs| -> Result<OpRef> {
                let stream = u32::try_from(a.u64("stream", 0)?)
                    .map_err(|_| Error::Attr("gaussian_sample: stream must fit in 32 bits".into()))?;
                Ok(Arc::new(GaussianSample { seed: a.u64("seed", 0)?, stream }))
            },
        },
        OpSpec {
            name: "gaussian_kl",
            summary: "KL(N(mu_q, e^lq) || N(mu_p, e^lp)) per element, analytic",
            inputs: &["mu_q", "log_sigma_q", "mu_p", "log_sigma_p"],
            outputs: &["kl"],
            attrs: &[],
            build: |_| Ok(Arc::new(GaussianKl)),
        },
        OpSpec {
            name: "gaussian_kl_backward",
            summary: "gradients of gaussian_kl for its four inputs",
            inputs: &["mu_q", "log_sigma_q", "mu_p", "log_sigma_p", "dy"],
            outputs: &["d_mu_q", "d_log_sigma_q", "d_mu_p", "d_log_sigma_p"],
            attrs: &[],
            build: |_| Ok(Arc::new(GaussianKlBackward)),
        },
        OpSpec {
            name: "bernoulli_nll",
            summary: "-log Bernoulli(x | sigmoid(logits)) per element, stable",
            inputs: &["logits", "x"],
            outputs: &["nll"],
            attrs: &[],
            build: |_| Ok(Arc::new(BernoulliNll)),
        },
        OpSpec {
            name: "bernoulli_nll_backward",
            summary: "gradients of bernoulli_nll (logits and x)",
            inputs: &["logits", "x", "dy"],
            outputs: &["d_logits", "d_x"],
            attrs: &[],
            build: |_| Ok(Arc::new(BernoulliNllBackward)),
        },
        OpSpec {
            name: "logistic_mixture_nll",
            summary: "discretised logistic mixture -log p per pixel (PixelCNN++)",
            inputs: &["params", "x"],
            outputs: &["nll"],
            attrs: MIX_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> {
                let (mixtures, bins) = mix_attrs(a)?;
                Ok(Arc::new(LogisticMixtureNll { mixtures, bins }))
            },
        },
        OpSpec {
            name: "logistic_mixture_nll_backward",
            summary: "d params of logistic_mixture_nll",
            inputs: &["params", "x", "dy"],
            outputs: &["d_params"],
            attrs: MIX_ATTRS,
            build: |a: &Attrs| -> Result<OpRef> {
                let (mixtures, bins) = mix_attrs(a)?;
                Ok(Arc::new(LogisticMixtureNllBackward { mixtures, bins }))
            },
        },
    ]
}

/// Pixel values on the 8-bit grid (what the likelihood discretises), with
/// both edge bins present.
fn image_data(shape: [usize; 4], seed: u64) -> Tensor {
    let u = uniform(shape, 0.0, 1.0, seed);
    let v: Vec<f32> = u
        .as_f32()
        .expect("f32")
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            if i % 7 == 0 {
                0.0
            } else if i % 11 == 0 {
                1.0
            } else {
                (x * 255.0).round() / 255.0
            }
        })
        .collect();
    Tensor::from_f32(shape, v).expect("numel")
}

fn scaled(t: Tensor, s: f32, shift: f32) -> Tensor {
    let v = t.as_f32().expect("f32").iter().map(|x| x * s + shift).collect();
    Tensor::from_f32(t.shape().clone(), v).expect("numel")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let tol = Tol::new(1e-5, 1e-5);
    for (shape, seed) in
        [(vec![7], 1u64), (vec![4, 10, 4, 4], 2), (vec![2, 10, 8, 8], 3), (vec![0], 4), (vec![100_001], 5)]
    {
        let n = shape.iter().product::<usize>();
        let mu = normal(shape.clone(), 60 + seed);
        let ls = scaled(normal(shape.clone(), 70 + seed), 0.5, -0.3);
        let off = Tensor::from_u32([2], vec![seed as u32 * 1000, (seed == 3) as u32]).expect("2 words");
        v.push(Sample {
            name: format!("gaussian_sample {shape:?} seed={seed}"),
            op: Arc::new(GaussianSample { seed: 0xFACE + seed, stream: seed as u32 }),
            inputs: vec![mu.clone(), ls.clone(), off],
            tol,
            edge_case: false,
        });
        let mp = normal(shape.clone(), 80 + seed);
        let lp = scaled(normal(shape.clone(), 90 + seed), 0.5, 0.1);
        v.push(Sample {
            name: format!("gaussian_kl {shape:?}"),
            op: Arc::new(GaussianKl),
            inputs: vec![mu.clone(), ls.clone(), mp.clone(), lp.clone()],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        if n < 10_000 {
            let dy = normal(shape.clone(), 95 + seed);
            v.push(Sample {
                name: format!("gaussian_kl_backward {shape:?}"),
                op: Arc::new(GaussianKlBackward),
                inputs: vec![mu.clone(), ls.clone(), mp, lp, dy.clone()],
                tol,
                edge_case: false,
            });
            let logits = scaled(normal(shape.clone(), 99 + seed), 4.0, 0.0);
            let x = uniform(shape.clone(), 0.0, 1.0, 98 + seed);
            v.push(Sample {
                name: format!("bernoulli_nll {shape:?}"),
                op: Arc::new(BernoulliNll),
                inputs: vec![logits.clone(), x.clone()],
                tol,
                edge_case: false,
            });
            v.push(Sample {
                name: format!("bernoulli_nll_backward {shape:?}"),
                op: Arc::new(BernoulliNllBackward),
                inputs: vec![logits, x, dy],
                tol,
                edge_case: false,
            });
        }
    }
    // Saturated logits: softplus must neither overflow nor lose the linear part.
    let big = Tensor::from_f32([6], vec![-100.0, -30.0, 0.0, 30.0, 100.0, 1e-8]).expect("6");
    let x = Tensor::from_f32([6], vec![0.0, 1.0, 0.5, 0.0, 1.0, 0.5]).expect("6");
    v.push(Sample {
        name: "bernoulli_nll large logits".into(),
        op: Arc::new(BernoulliNll),
        inputs: vec![big, x],
        tol: Tol::new(1e-5, 1e-6),
        edge_case: true,
    });
    for (m, c, shape, seed, bins) in [
        (1, 1, [1, 1, 3, 3], 1u64, 256),
        (5, 1, [2, 1, 8, 8], 2, 256),
        (3, 3, [2, 3, 4, 5], 3, 256),
        (10, 3, [1, 3, 8, 8], 4, 256),
        (4, 1, [1, 1, 6, 6], 5, 16),
    ] {
        let x = image_data(shape, 110 + seed);
        let p = mixture_params(m, c);
        let mut par = scaled(normal([shape[0], p, shape[2], shape[3]], 120 + seed), 0.8, 0.0);
        if seed == 2 {
            // Very sharp components: the tiny-mass fallback branch and the clamp at -7.
            let pv: Vec<f32> = par
                .as_f32()
                .expect("f32")
                .iter()
                .enumerate()
                .map(|(i, &v)| if (i / 64) % p >= m + m { v * 4.0 - 6.0 } else { v })
                .collect();
            par = Tensor::from_f32(par.shape().clone(), pv).expect("numel");
        }
        let dy = normal([shape[0], shape[2], shape[3]], 130 + seed);
        let tol = Tol::new(2e-4, 2e-4);
        v.push(Sample {
            name: format!("logistic_mixture_nll M={m} C={c} {shape:?} bins={bins}"),
            op: Arc::new(LogisticMixtureNll { mixtures: m, bins }),
            inputs: vec![par.clone(), x.clone()],
            tol,
            edge_case: false,
        });
        v.push(Sample {
            name: format!("logistic_mixture_nll_backward M={m} C={c} {shape:?} bins={bins}"),
            op: Arc::new(LogisticMixtureNllBackward { mixtures: m, bins }),
            inputs: vec![par, x, dy],
            tol,
            edge_case: false,
        });
    }
    v
}
