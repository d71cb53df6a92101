//! Decoupled<R>: a regulariser divided by its range on the state's action set (Definition 2).

use super::{legal_count, Regularizer};

/// The decoupled form Ω / L(Ω, A) of a regulariser (Definition 2): range 1 for every |A| ≥ 2, hence
/// the temperature τ / L(Ω, A(s)) in each state. With a single action the simplex is a point and
/// nothing is regularised; the divisor is then 1.
#[derive(Debug, Clone, Copy, Default)]
pub struct Decoupled<R>(pub R);

impl<R: Regularizer> Decoupled<R> {
    /// L(Ω, A) for `n` actions, or 1 when n ≤ 1.
    pub fn divisor(&self, n: usize) -> f64 {
        if n <= 1 {
            1.0
        } else {
            self.0.range(n)
        }
    }

    /// The decoupled temperature τ / L(Ω, A): τ / ln n for entropy and KL.
    pub fn temperature(&self, tau: f64, n: usize) -> f64 {
        tau / self.divisor(n)
    }
}

impl<R: Regularizer> Regularizer for Decoupled<R> {
    fn omega(&self, pi: &[f64]) -> f64 {
        self.0.omega(pi) / self.divisor(pi.len())
    }

    fn policy(&self, q: &[f64], tau: f64) -> Vec<f64> {
        self.0.policy(q, self.temperature(tau, legal_count(q)))
    }

    fn conjugate(&self, q: &[f64], tau: f64) -> f64 {
        self.0.conjugate(q, self.temperature(tau, legal_count(q)))
    }

    fn sup(&self, n: usize) -> f64 {
        self.0.sup(n) / self.divisor(n)
    }

    fn min(&self, n: usize) -> f64 {
        self.0.min(n) / self.divisor(n)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{checks, KlUniform, NegativeEntropy, Tsallis2};
    use super::*;

    fn check<R: Regularizer>(r: Decoupled<R>) {
        for n in 2..300 {
            assert!((r.range(n) - 1.0).abs() < 1e-12, "n = {n}: {}", r.range(n));
        }
        let q = [0.3, -1.2, 2.0, f64::NEG_INFINITY, 0.1];
        for tau in [0.1, 1.0, 3.0] {
            checks::gradient_matches_policy(&r, &q, tau);
            checks::conjugate_is_value_of_policy(&r, &q, tau);
            // Decoupling is a temperature change: τ / L(Ω, A) with |A| = 4 legal actions here.
            let expected = r.0.conjugate(&q, tau / r.0.range(4));
            assert!((r.conjugate(&q, tau) - expected).abs() < 1e-12);
        }
        checks::robust(&r);
    }

    #[test]
    fn decoupled_ranges_are_one() {
        check(Decoupled(NegativeEntropy));
        check(Decoupled(KlUniform));
        check(Decoupled(Tsallis2::default()));
        check(Decoupled(Tsallis2 { k: 2.0 }));
        assert!((Decoupled(NegativeEntropy).temperature(0.4, 8) - 0.4 / 8f64.ln()).abs() < 1e-15);
    }
}
