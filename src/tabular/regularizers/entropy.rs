//! Negative entropy, the regulariser of soft Q-learning.

use super::{argmax_policy, legal_count, max_finite, uniform_policy, Regularizer};

/// Negative entropy Ω(π) = Σ π_a ln π_a: soft Q-learning. Ω*_τ(q) = τ ln Σ exp(q_a / τ),
/// ∇Ω*_τ = softmax(q / τ); sup 0 (deterministic), min −ln n (uniform), range ln n.
#[derive(Debug, Clone, Copy, Default)]
pub struct NegativeEntropy;

/// τ ln Σ exp(q_a / τ) with the maximum taken out: m + τ ln Σ exp((q_a − m) / τ).
pub(crate) fn log_sum_exp(q: &[f64], tau: f64) -> f64 {
    let n = legal_count(q);
    let m = max_finite(q);
    if n == 0 || tau == 0.0 || n == 1 {
        return m;
    }
    if tau.is_infinite() {
        return f64::INFINITY;
    }
    let sum: f64 = q
        .iter()
        .filter(|v| v.is_finite())
        .map(|v| ((v - m) / tau).exp())
        .sum();
    m + tau * sum.ln()
}

/// softmax(q / τ) over the finite entries, zero on masked ones.
pub(crate) fn softmax(q: &[f64], tau: f64) -> Vec<f64> {
    if tau == 0.0 {
        return argmax_policy(q);
    }
    if tau.is_infinite() {
        return uniform_policy(q);
    }
    let m = max_finite(q);
    let w: Vec<f64> = q
        .iter()
        .map(|&v| {
            if v.is_finite() {
                ((v - m) / tau).exp()
            } else {
                0.0
            }
        })
        .collect();
    let z: f64 = w.iter().sum();
    w.into_iter().map(|x| x / z).collect()
}

impl Regularizer for NegativeEntropy {
    fn omega(&self, pi: &[f64]) -> f64 {
        pi.iter().filter(|&&p| p > 0.0).map(|p| p * p.ln()).sum()
    }

    fn policy(&self, q: &[f64], tau: f64) -> Vec<f64> {
        softmax(q, tau)
    }

    fn conjugate(&self, q: &[f64], tau: f64) -> f64 {
        log_sum_exp(q, tau)
    }

    fn sup(&self, _n: usize) -> f64 {
        0.0
    }

    fn min(&self, n: usize) -> f64 {
        -(n as f64).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::super::checks;
    use super::*;

    #[test]
    fn entropy_closed_forms() {
        let r = NegativeEntropy;
        let q = [0.3f64, -1.2, 2.0, 0.0];
        for tau in [0.05f64, 0.4, 1.0, 7.0] {
            let closed = tau * q.iter().map(|v| (v / tau).exp()).sum::<f64>().ln();
            assert!((r.conjugate(&q, tau) - closed).abs() < 1e-12);
            checks::gradient_matches_policy(&r, &q, tau);
            checks::conjugate_is_value_of_policy(&r, &q, tau);
        }
        assert!((r.range(5) - 5f64.ln()).abs() < 1e-15);
        assert!((r.omega(&[0.25; 4]) - r.min(4)).abs() < 1e-15);
        assert_eq!(r.omega(&[0.0, 1.0]), r.sup(2));
        checks::ranges_grow(&r);
        checks::robust(&r);
        checks::gradient_matches_policy(&r, &[1.0, f64::NEG_INFINITY, 0.5], 0.7);
    }
}
