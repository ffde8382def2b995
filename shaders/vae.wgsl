// Latent-variable and likelihood kernels for VAEs (src/ops/vae.rs):
// reparameterised Gaussian sampling from Philox, the analytic Gaussian KL,
// the Bernoulli likelihood and the discretised logistic mixture (Salimans et
// al. 2017), each with its backward. All elementwise or per pixel.
//!include common
//!include philox

struct Params {
    n: u32,        // elements (sample, kl, bernoulli) or pixels (mixture)
    stream: u32,
    seed_lo: u32,
    seed_hi: u32,
    one: f32,      // 1.0 that the compiler cannot fold (see src/rng.rs)
    mix: u32,      // mixture components M
    chans: u32,    // image channels C (1 or 3)
    plane: u32,    // H * W
    bins: f32,     // discretisation bins (256 for 8-bit images)
}
@group(0) @binding(0) var<uniform> p: Params;

const WG: u32 = 64u;

fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + log(1.0 + exp(-abs(x)));
}
fn sigmoid(x: f32) -> f32 {
    let e = exp(-abs(x));
    return select(e / (1.0 + e), 1.0 / (1.0 + e), x >= 0.0);
}

// ---- gaussian_sample: z = mu + exp(log_sigma) * eps, eps from Philox ----
@group(0) @binding(1) var<storage, read> s_mu: array<f32>;
@group(0) @binding(2) var<storage, read> s_ls: array<f32>;
@group(0) @binding(3) var<storage, read> s_off: array<u32>;
@group(0) @binding(4) var<storage, read_write> s_z: array<f32>;

// One invocation per Philox block: element i takes word i % 4 of block i / 4,
// exactly as random_normal, so the noise equals the CPU reference's bits.
@compute @workgroup_size(WG)
fn gaussian_sample(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = linear_index(gid, nwg, WG);
    if (4u * b >= p.n) { return; }
    let w = philox4x32_10(vec4<u32>(b, p.stream, s_off[0], s_off[1]), vec2<u32>(p.seed_lo, p.seed_hi));
    let z01 = philox_box_muller(w.x, w.y, p.one);
    let z23 = philox_box_muller(w.z, w.w, p.one);
    let eps = vec4<f32>(z01.x, z01.y, z23.x, z23.y);
    for (var j = 0u; j < 4u; j = j + 1u) {
        let i = 4u * b + j;
        if (i < p.n) { s_z[i] = s_mu[i] + (exp(s_ls[i]) * eps[j]) * p.one; }
    }
}

// ---- gaussian_kl: KL(N(mq, e^lq) || N(mp, e^lp)) per element ----
@group(0) @binding(1) var<storage, read> k_mq: array<f32>;
@group(0) @binding(2) var<storage, read> k_lq: array<f32>;
@group(0) @binding(3) var<storage, read> k_mp: array<f32>;
@group(0) @binding(4) var<storage, read> k_lp: array<f32>;
@group(0) @binding(5) var<storage, read_write> k_out: array<f32>;
@group(0) @binding(5) var<storage, read> k_dy: array<f32>;
@group(0) @binding(6) var<storage, read_write> k_dmq: array<f32>;
@group(0) @binding(7) var<storage, read_write> k_dlq: array<f32>;
@group(0) @binding(8) var<storage, read_write> k_dmp: array<f32>;
@group(0) @binding(9) var<storage, read_write> k_dlp: array<f32>;

@compute @workgroup_size(WG)
fn gaussian_kl(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let d = k_mq[i] - k_mp[i];
    let r = exp(2.0 * (k_lq[i] - k_lp[i]));
    let t = (d * d) * exp(-2.0 * k_lp[i]);
    k_out[i] = 0.5 * (r + t - 1.0) - (k_lq[i] - k_lp[i]);
}

@compute @workgroup_size(WG)
fn gaussian_kl_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    let g = k_dy[i];
    let inv_vp = exp(-2.0 * k_lp[i]);
    let d = k_mq[i] - k_mp[i];
    let r = exp(2.0 * (k_lq[i] - k_lp[i]));
    let t = (d * d) * inv_vp;
    k_dmq[i] = g * (d * inv_vp);
    k_dmp[i] = -g * (d * inv_vp);
    k_dlq[i] = g * (r - 1.0);
    k_dlp[i] = g * (1.0 - r - t);
}

// ---- bernoulli_nll: -log p(x | logits) = softplus(l) - x l ----
@group(0) @binding(1) var<storage, read> b_l: array<f32>;
@group(0) @binding(2) var<storage, read> b_x: array<f32>;
@group(0) @binding(3) var<storage, read_write> b_out: array<f32>;
@group(0) @binding(3) var<storage, read> b_dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> b_dl: array<f32>;
@group(0) @binding(5) var<storage, read_write> b_dx: array<f32>;

@compute @workgroup_size(WG)
fn bernoulli_nll(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    b_out[i] = softplus(b_l[i]) - b_x[i] * b_l[i];
}

@compute @workgroup_size(WG)
fn bernoulli_nll_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg, WG);
    if (i >= p.n) { return; }
    b_dl[i] = b_dy[i] * (sigmoid(b_l[i]) - b_x[i]);
    b_dx[i] = -b_dy[i] * b_l[i];
}

// ---- logistic_mixture_nll: discretised logistic mixture per pixel ----
// params [N, P, H, W] with P = M (logits) + C*M (means) + C*M (log scales)
// [+ 3*M coefficients when C = 3]; x [N, C, H, W] in [0, 1]; out [N, H, W].
@group(0) @binding(1) var<storage, read> m_par: array<f32>;
@group(0) @binding(2) var<storage, read> m_x: array<f32>;
@group(0) @binding(3) var<storage, read_write> m_out: array<f32>;
@group(0) @binding(3) var<storage, read> m_dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> m_dpar: array<f32>;

const MAX_MIX: u32 = 32u;
const LOG_SCALE_MIN: f32 = -7.0;
const LOG_MASS_MIN: f32 = -11.512925;

fn one_minus_exp_neg(w: f32) -> f32 {
    if (w < 0.05) { return w * (1.0 - w * (0.5 - w * (1.0 / 6.0 - w * (1.0 / 24.0)))); }
    return 1.0 - exp(-w);
}

fn par_count() -> u32 {
    return p.mix * (1u + 2u * p.chans + select(0u, 3u, p.chans == 3u));
}
fn par_at(pix: u32, k: u32) -> u32 {
    let n = pix / p.plane;
    return (n * par_count() + k) * p.plane + pix % p.plane;
}
fn x_at(pix: u32, c: u32) -> f32 {
    let n = pix / p.plane;
    return 2.0 * m_x[(n * p.chans + c) * p.plane + pix % p.plane] - 1.0;
}

// The mean of channel c of component m, shifted by the earlier channels
// through tanh-squashed coefficients (PixelCNN++).
fn mix_mean(pix: u32, c: u32, m: u32) -> f32 {
    let M = p.mix;
    var mu = m_par[par_at(pix, M + c * M + m)];
    let base = M + 2u * p.chans * M;
    if (c == 1u) { mu = mu + tanh(m_par[par_at(pix, base + m)]) * x_at(pix, 0u); }
    if (c == 2u) {
        mu = mu + tanh(m_par[par_at(pix, base + M + m)]) * x_at(pix, 0u) + tanh(m_par[par_at(pix, base + 2u * M + m)]) * x_at(pix, 1u);
    }
    return mu;
}

// log p of one channel value under one logistic, and its derivatives with
// respect to the mean and the (clamped) log scale: vec3(l, dl/dmu, dl/dls).
fn channel_logp(xc: f32, mu: f32, ls_raw: f32) -> vec3<f32> {
    let ls = max(ls_raw, LOG_SCALE_MIN);
    let inv = exp(-ls);
    let cen = xc - mu;
    let half_bin = 1.0 / (p.bins - 1.0);
    let pin = inv * (cen + half_bin);
    let mn = inv * (cen - half_bin);
    var l = 0.0;
    var d_pin = 0.0;
    var d_min = 0.0;
    var d_mid = 0.0;
    var d_ls = 0.0;
    let mid = inv * cen;
    if (xc < -0.999) {
        l = pin - softplus(pin);
        d_pin = 1.0 - sigmoid(pin);
    } else if (xc > 0.999) {
        l = -softplus(mn);
        d_min = -sigmoid(mn);
    } else {
        // log(sigmoid(pin) - sigmoid(mn)) without cancellation (see src/ops/vae.rs).
        let w = 2.0 * inv * half_bin;
        let om = one_minus_exp_neg(w);
        let log_delta = -softplus(-pin) - softplus(mn) + log(om);
        if (log_delta > LOG_MASS_MIN) {
            l = log_delta;
            let ratio = exp(-w) / om;
            d_pin = sigmoid(-pin) + ratio;
            d_min = -sigmoid(mn) - ratio;
        } else {
            l = mid - ls - 2.0 * softplus(mid) - log(0.5 * (p.bins - 1.0));
            d_mid = 1.0 - 2.0 * sigmoid(mid);
            d_ls = -1.0;
        }
    }
    let dmu = -inv * (d_pin + d_min + d_mid);
    var dls = d_ls - (pin * d_pin + mn * d_min + mid * d_mid);
    if (ls_raw < LOG_SCALE_MIN) { dls = 0.0; }
    return vec3<f32>(l, dmu, dls);
}

fn logit_lse(pix: u32) -> f32 {
    var mx = -3.4e38;
    for (var m = 0u; m < p.mix; m = m + 1u) { mx = max(mx, m_par[par_at(pix, m)]); }
    var s = 0.0;
    for (var m = 0u; m < p.mix; m = m + 1u) { s = s + exp(m_par[par_at(pix, m)] - mx); }
    return mx + log(s);
}

fn component_logp(pix: u32, m: u32, lse: f32) -> f32 {
    var lp = m_par[par_at(pix, m)] - lse;
    for (var c = 0u; c < p.chans; c = c + 1u) {
        lp = lp + channel_logp(x_at(pix, c), mix_mean(pix, c, m), m_par[par_at(pix, p.mix + p.chans * p.mix + c * p.mix + m)]).x;
    }
    return lp;
}

@compute @workgroup_size(WG)
fn logistic_mixture_nll(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let pix = linear_index(gid, nwg, WG);
    if (pix >= p.n) { return; }
    let lse = logit_lse(pix);
    var comp: array<f32, MAX_MIX>;
    var mx = -3.4e38;
    for (var m = 0u; m < p.mix; m = m + 1u) {
        comp[m] = component_logp(pix, m, lse);
        mx = max(mx, comp[m]);
    }
    var s = 0.0;
    for (var m = 0u; m < p.mix; m = m + 1u) { s = s + exp(comp[m] - mx); }
    m_out[pix] = -(mx + log(s));
}

@compute @workgroup_size(WG)
fn logistic_mixture_nll_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let pix = linear_index(gid, nwg, WG);
    if (pix >= p.n) { return; }
    let M = p.mix;
    let C = p.chans;
    let g = m_dy[pix];
    let lse = logit_lse(pix);
    var comp: array<f32, MAX_MIX>;
    var mx = -3.4e38;
    for (var m = 0u; m < M; m = m + 1u) {
        comp[m] = component_logp(pix, m, lse);
        mx = max(mx, comp[m]);
    }
    var s = 0.0;
    for (var m = 0u; m < M; m = m + 1u) { s = s + exp(comp[m] - mx); }
    let total = mx + log(s);
    let base = M + 2u * C * M;
    for (var m = 0u; m < M; m = m + 1u) {
        // r: the component's responsibility; d nll / d comp_m = -r.
        let r = exp(comp[m] - total);
        let pi = exp(m_par[par_at(pix, m)] - lse);
        m_dpar[par_at(pix, m)] = g * (pi - r);
        for (var c = 0u; c < C; c = c + 1u) {
            let k_ls = M + C * M + c * M + m;
            let d = channel_logp(x_at(pix, c), mix_mean(pix, c, m), m_par[par_at(pix, k_ls)]);
            let dmu = -g * r * d.y;
            m_dpar[par_at(pix, M + c * M + m)] = dmu;
            m_dpar[par_at(pix, k_ls)] = -g * r * d.z;
            if (c == 1u) {
                let t = tanh(m_par[par_at(pix, base + m)]);
                m_dpar[par_at(pix, base + m)] = dmu * (1.0 - t * t) * x_at(pix, 0u);
            }
            if (c == 2u) {
                let t1 = tanh(m_par[par_at(pix, base + M + m)]);
                let t2 = tanh(m_par[par_at(pix, base + 2u * M + m)]);
                m_dpar[par_at(pix, base + M + m)] = dmu * (1.0 - t1 * t1) * x_at(pix, 0u);
                m_dpar[par_at(pix, base + 2u * M + m)] = dmu * (1.0 - t2 * t2) * x_at(pix, 1u);
            }
        }
    }
}
