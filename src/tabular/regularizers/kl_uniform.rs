//! KL divergence to the uniform policy (its conjugate is mellowmax).

use super::entropy::{log_sum_exp, softmax};
use super::{legal_count, Regularizer};

/// KL divergence to the uniform policy, Ω(π) = Σ π_a ln(n π_a) = negative entropy + ln n.
/// Ω*_τ(q) = τ ln((1/n) Σ exp(q_a / τ)) (mellowmax), ∇Ω*_τ = softmax(q / τ); sup ln n, min 0,
/// range ln n.
#[derive(Debug, Clone, Copy, Default)]
pub struct KlUniform;

impl Regularizer for KlUniform {
    fn omega(&self, pi: &[f64]) -> f64 {
        let n = pi.len() as f64;
        pi.iter()
            .filter(|&&p| p > 0.0)
            .map(|p| p * (n * p).ln())
            .sum()
    }

    fn policy(&self, q: &[f64], tau: f64) -> Vec<f64> {
        softmax(q, tau)
    }

    fn conjugate(&self, q: &[f64], tau: f64) -> f64 {
        let n = legal_count(q);
        if n <= 1 || tau == 0.0 {
            return log_sum_exp(q, tau);
        }
        if tau.is_infinite() {
            // Mellowmax tends to the mean as τ → ∞.
            return q.iter().filter(|v| v.is_finite()).sum::<f64>() / n as f64;
        }
        log_sum_exp(q, tau) - tau * (n as f64).ln()
    }

    fn sup(&self, n: usize) -> f64 {
        (n as f64).ln()
    }

    fn min(&self, _n: usize) -> f64 {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::super::checks;
    use super::*;

    #[test]
    fn mellowmax_closed_forms() {
        let r = KlUniform;
        let q = [0.3f64, -1.2, 2.0];
        for tau in [0.05f64, 0.4, 1.0, 7.0] {
            let closed = tau * (q.iter().map(|v| (v / tau).exp()).sum::<f64>() / 3.0).ln();
            assert!((r.conjugate(&q, tau) - closed).abs() < 1e-12);
            checks::gradient_matches_policy(&r, &q, tau);
            checks::conjugate_is_value_of_policy(&r, &q, tau);
        }
        // Mellowmax lies between the mean and the max.
        assert!((r.conjugate(&q, 1e9) - (0.3 - 1.2 + 2.0) / 3.0).abs() < 1e-6);
        assert!((r.conjugate(&q, 1e-9) - 2.0).abs() < 1e-6);
        assert!((r.range(7) - 7f64.ln()).abs() < 1e-15);
        checks::ranges_grow(&r);
        checks::robust(&r);
    }
}
