//! Losses as graph functions: each appends ordinary ops, so its backward
//! comes from autodiff. Every loss returns a scalar f32 (shape []), the mean
//! over elements unless said otherwise.

use crate::graph::{Graph, ValueId};
use crate::tensor::DType;
use crate::{Result, shape_err};

/// What divides the negatives' sum in the focal loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FocalNorm {
    /// Eq. 3.4 as printed: positives by N_pos, negatives by N_neg.
    PerClass,
    /// RetinaNet, SECOND and OpenPCDet: both sums by N_pos, so that every hard
    /// negative weighs as much as a positive, however many anchors there are.
    Positives,
}

impl Graph {
    /// The sum of every element, as a scalar.
    pub fn sum_all(&mut self, x: ValueId) -> Result<ValueId> {
        let n = self.shape(x).numel() as i64;
        let flat = self.reshape(x, &[n])?;
        self.sum(flat, 0, false)
    }

    /// The mean of every element, as a scalar.
    pub fn mean_all(&mut self, x: ValueId) -> Result<ValueId> {
        let n = self.shape(x).numel() as i64;
        let flat = self.reshape(x, &[n])?;
        self.mean(flat, 0, false)
    }

    fn same_shape(&self, what: &str, a: ValueId, b: ValueId) -> Result<()> {
        if self.info(a) != self.info(b) {
            return Err(shape_err!("{what}: prediction is {} but target is {}", self.info(a), self.info(b)));
        }
        Ok(())
    }

    /// mean((pred - target)^2)
    pub fn mse_loss(&mut self, pred: ValueId, target: ValueId) -> Result<ValueId> {
        self.same_shape("mse_loss", pred, target)?;
        let d = self.sub(pred, target)?;
        let sq = self.mul(d, d)?;
        self.mean_all(sq)
    }

    /// mean(|pred - target|)
    pub fn l1_loss(&mut self, pred: ValueId, target: ValueId) -> Result<ValueId> {
        self.same_shape("l1_loss", pred, target)?;
        let d = self.sub(pred, target)?;
        let a = self.abs(d)?;
        self.mean_all(a)
    }

    /// Elementwise smooth L1 (Huber with slope 1): 0.5 d^2 / beta where |d| < beta,
    /// |d| - 0.5 beta elsewhere (torch.nn.SmoothL1Loss, reduction none).
    pub fn smooth_l1(&mut self, d: ValueId, beta: f32) -> Result<ValueId> {
        // With m = min(|d|, beta): 0.5 m^2 / beta + (|d| - m) is both branches at once.
        let a = self.abs(d)?;
        let b = self.scalar(beta as f64)?;
        let m = self.minimum(a, b)?;
        let m2 = self.mul(m, m)?;
        let half_over_beta = self.scalar(0.5 / beta as f64)?;
        let quad = self.mul(m2, half_over_beta)?;
        let lin = self.sub(a, m)?;
        self.add(quad, lin)
    }

    /// mean(smooth_l1(pred - target, beta))
    pub fn smooth_l1_loss(&mut self, pred: ValueId, target: ValueId, beta: f32) -> Result<ValueId> {
        self.same_shape("smooth_l1_loss", pred, target)?;
        let d = self.sub(pred, target)?;
        let e = self.smooth_l1(d, beta)?;
        self.mean_all(e)
    }

    /// Elementwise binary cross-entropy with logits, stable:
    /// max(x, 0) - x z + log(1 + e^-|x|) = softplus(x) - x z.
    pub fn bce_with_logits(&mut self, logits: ValueId, targets: ValueId) -> Result<ValueId> {
        self.same_shape("bce_with_logits", logits, targets)?;
        let sp = self.softplus(logits)?;
        let xz = self.mul(logits, targets)?;
        self.sub(sp, xz)
    }

    /// mean(bce_with_logits)
    pub fn bce_with_logits_loss(&mut self, logits: ValueId, targets: ValueId) -> Result<ValueId> {
        let e = self.bce_with_logits(logits, targets)?;
        self.mean_all(e)
    }

    /// Softmax cross-entropy of logits [N, C] against class indices [N]
    /// (u32 or i32; an out-of-range index, e.g. -1, contributes nothing and is
    /// still counted in N).
    pub fn softmax_cross_entropy(&mut self, logits: ValueId, labels: ValueId) -> Result<ValueId> {
        let s = self.shape(logits).clone();
        if s.rank() != 2 || self.shape(labels).dims() != [s.dims()[0]] {
            return Err(shape_err!(
                "softmax_cross_entropy: logits must be [N, C] and labels [N], got {} and {}",
                s,
                self.shape(labels)
            ));
        }
        let lp = self.log_softmax(logits, -1)?;
        let onehot = self.one_hot(labels, s.dims()[1])?;
        let picked = self.mul(lp, onehot)?;
        let total = self.sum_all(picked)?;
        let neg_mean = self.scalar(-1.0 / s.dims()[0].max(1) as f64)?;
        self.mul(total, neg_mean)
    }

    /// Focal loss of eq. 3.4 (Lin et al. 2017) for binary anchors:
    /// -alpha / N_pos sum_pos (1 - p)^gamma log p - (1 - alpha) / N_neg sum_neg p^gamma log(1 - p),
    /// with p = sigmoid(logit), targets 1 (positive) / 0 (negative) and a
    /// weight per anchor (1 to count it, 0 to ignore it). N_pos and N_neg are
    /// the weighted counts, at least 1.
    pub fn focal_loss(
        &mut self,
        logits: ValueId,
        targets: ValueId,
        weights: ValueId,
        alpha: f32,
        gamma: f32,
    ) -> Result<ValueId> {
        self.focal_loss_with(logits, targets, weights, alpha, gamma, FocalNorm::PerClass)
    }

    /// Focal loss with the choice of normaliser (see `FocalNorm`).
    pub fn focal_loss_with(
        &mut self,
        logits: ValueId,
        targets: ValueId,
        weights: ValueId,
        alpha: f32,
        gamma: f32,
        norm: FocalNorm,
    ) -> Result<ValueId> {
        self.same_shape("focal_loss", logits, targets)?;
        self.same_shape("focal_loss", logits, weights)?;
        let p = self.sigmoid(logits)?;
        let one = self.scalar(1.0)?;
        let q = self.sub(one, p)?;
        // log p = -softplus(-x), log(1 - p) = -softplus(x)
        let nx = self.neg(logits)?;
        let neg_log_p = self.softplus(nx)?;
        let neg_log_q = self.softplus(logits)?;
        let pos_w = self.mul(targets, weights)?;
        let not_t = self.sub(one, targets)?;
        let neg_w = self.mul(not_t, weights)?;
        let qg = self.pow(q, gamma)?;
        let pg = self.pow(p, gamma)?;
        let pos_terms = self.mul(qg, neg_log_p)?;
        let pos_terms = self.mul(pos_terms, pos_w)?;
        let neg_terms = self.mul(pg, neg_log_q)?;
        let neg_terms = self.mul(neg_terms, neg_w)?;
        let (sp, sn) = (self.sum_all(pos_terms)?, self.sum_all(neg_terms)?);
        let np = self.sum_all(pos_w)?;
        let np = self.maximum(np, one)?;
        let nn = match norm {
            FocalNorm::PerClass => {
                let nn = self.sum_all(neg_w)?;
                self.maximum(nn, one)?
            }
            FocalNorm::Positives => np,
        };
        let a = self.scalar(alpha as f64)?;
        let b = self.scalar(1.0 - alpha as f64)?;
        let lp = self.div(sp, np)?;
        let lp = self.mul(lp, a)?;
        let ln = self.div(sn, nn)?;
        let ln = self.mul(ln, b)?;
        self.add(lp, ln)
    }

    /// Eq. 3.2 (Kendall et al.): sum_i L_i / (2 sigma_i^2) + log prod_i sigma_i^2,
    /// with each sigma_i a learnable scalar parameter (initialise it to 1).
    pub fn uncertainty_weighted(&mut self, losses: &[ValueId], sigmas: &[ValueId]) -> Result<ValueId> {
        if losses.len() != sigmas.len() || losses.is_empty() {
            return Err(shape_err!(
                "uncertainty_weighted: needs one sigma per loss, got {} losses and {} sigmas",
                losses.len(),
                sigmas.len()
            ));
        }
        let mut total = self.scalar(0.0)?;
        let mut log_prod = self.scalar(0.0)?;
        for (&l, &s) in losses.iter().zip(sigmas) {
            if self.dtype(s) != DType::F32 || self.shape(s).numel() != 1 {
                return Err(shape_err!("uncertainty_weighted: sigma '{}' must be one f32", self.label(s)));
            }
            let s = self.reshape(s, &[])?;
            let l = self.reshape(l, &[])?;
            let s2 = self.mul(s, s)?;
            let two = self.scalar(2.0)?;
            let den = self.mul(s2, two)?;
            let term = self.div(l, den)?;
            total = self.add(total, term)?;
            let ls = self.log(s2)?;
            log_prod = self.add(log_prod, ls)?;
        }
        self.add(total, log_prod)
    }

    /// Softmax focal loss (Lin et al. 2017, multi-class as in PVN3D): the
    /// mean over rows of -(1 - p_t)^gamma log p_t, with p_t the softmax
    /// probability of the row's class; logits [N, C], labels [N] (u32).
    pub fn softmax_focal_loss(&mut self, logits: ValueId, labels: ValueId, gamma: f32) -> Result<ValueId> {
        let s = self.shape(logits).clone();
        if s.rank() != 2 || self.shape(labels).dims() != [s.dims()[0]] {
            return Err(shape_err!(
                "softmax_focal_loss: logits must be [N, C] and labels [N], got {} and {}",
                s,
                self.shape(labels)
            ));
        }
        let lp = self.log_softmax(logits, -1)?;
        let onehot = self.one_hot(labels, s.dims()[1])?;
        let picked = self.mul(lp, onehot)?;
        let log_pt = self.sum(picked, 1, false)?;
        let pt = self.exp(log_pt)?;
        let one = self.scalar(1.0)?;
        let q = self.sub(one, pt)?;
        // p_t <= 1, so q >= 0 but for rounding; relu keeps pow's base non-negative.
        let q = self.relu(q)?;
        let w = self.pow(q, gamma)?;
        let terms = self.mul(w, log_pt)?;
        let total = self.sum_all(terms)?;
        let neg_mean = self.scalar(-1.0 / s.dims()[0].max(1) as f64)?;
        self.mul(total, neg_mean)
    }
}
