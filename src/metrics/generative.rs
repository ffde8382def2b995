//! Metrics of generative models (FusionVAE, sec. 5.4.6): the negative
//! log-likelihood in bits per dimension from importance weights, and the
//! mean squared error of the best of several samples (MSE_min).

/// log sum_i e^{v_i}, stable; -inf for an empty or all -inf list.
pub fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// -log p(y) in bits per dimension from S importance log-weights
/// log p(y, z_s) - log q(z_s | y) (nats): -(logsumexp - ln S) / (D ln 2).
pub fn nll_bits_per_dim(log_weights: &[f64], dims: usize) -> f64 {
    let ll = log_sum_exp(log_weights) - (log_weights.len() as f64).ln();
    -ll * std::f64::consts::LOG2_E / dims as f64
}

/// Mean squared error of two images.
pub fn mse(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_sample_is_the_weight_itself_and_equal_weights_average() {
        let ln2 = std::f64::consts::LN_2;
        assert!((nll_bits_per_dim(&[-10.0 * ln2], 10) - 1.0).abs() < 1e-12);
        // S equal weights: the same estimate as one.
        assert!((nll_bits_per_dim(&[-3.0; 7], 4) - nll_bits_per_dim(&[-3.0], 4)).abs() < 1e-12);
        // The estimate is dominated by the best weight (and never worse than the mean).
        let w = [-100.0, -1.0];
        assert!(nll_bits_per_dim(&w, 1) < nll_bits_per_dim(&[-50.5], 1));
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
        assert_eq!(mse(&[1.0, 0.0], &[0.0, 0.0]), 0.5);
    }
}
