//! Regularisers of the policy simplex and their decoupled forms (paper §3-5, toy-and-hypergrid.md §1).
//!
//! A regularised Bellman backup is V(s) = Ω*_τ(Q(s, ·)) = max_π ⟨π, Q(s, ·)⟩ − τ Ω(π), with the
//! regularised policy π = ∇Ω*_τ(Q(s, ·)). The *range* L(Ω, A) = sup_Δ Ω − min_Δ Ω grows with the number
//! of actions for every standard regulariser (Theorem 1), so states with more actions are regularised
//! more; the decoupled regulariser Ω / L(Ω, A(s)) — equivalently the temperature τ / L(Ω, A(s)) — has
//! range 1 in every state.
//!
//! Plain f64 slices, no tensor library. Masked (illegal) actions are entries equal to −∞ in `q`; |A| is
//! the number of finite entries. All functions are free of NaN for masked actions, a single legal
//! action, and τ from 0 (hard max) to +∞.

mod decoupled;
mod entropy;
mod kl_uniform;
mod tsallis;

pub use decoupled::Decoupled;
pub use entropy::NegativeEntropy;
pub use kl_uniform::KlUniform;
pub use tsallis::Tsallis2;

/// A strictly convex regulariser Ω of the simplex over the legal actions.
pub trait Regularizer {
    /// Ω(π) for a distribution over the legal actions.
    fn omega(&self, pi: &[f64]) -> f64;
    /// The regularised policy ∇Ω*_τ(q): zero on masked actions.
    fn policy(&self, q: &[f64], tau: f64) -> Vec<f64>;
    /// sup of Ω over the simplex of `n` actions (attained at deterministic policies).
    fn sup(&self, n: usize) -> f64;
    /// min of Ω over the simplex of `n` actions (attained at the uniform policy).
    fn min(&self, n: usize) -> f64;

    /// The convex conjugate Ω*_τ(q) = max_π ⟨π, q⟩ − τ Ω(π): the soft value of a state.
    /// Computed from the maximiser; regularisers with a closed form override it.
    fn conjugate(&self, q: &[f64], tau: f64) -> f64 {
        let n = legal_count(q);
        if n == 0 {
            return f64::NEG_INFINITY;
        }
        if tau == 0.0 {
            return max_finite(q);
        }
        let pi = self.policy(q, tau);
        let expectation: f64 = pi
            .iter()
            .zip(q)
            .filter(|(&p, _)| p > 0.0)
            .map(|(p, q)| p * q)
            .sum();
        let legal: Vec<f64> = pi
            .iter()
            .zip(q)
            .filter(|(_, q)| q.is_finite())
            .map(|(p, _)| *p)
            .collect();
        if tau.is_infinite() {
            // ⟨π, q⟩ − τ Ω(π) with Ω(π) > min Ω unless π is the uniform minimiser.
            return if n == 1 { expectation } else { f64::INFINITY };
        }
        expectation - tau * self.omega(&legal)
    }

    /// L(Ω, A) = sup Ω − min Ω over `n` actions (0 for a single action: the simplex is a point).
    fn range(&self, n: usize) -> f64 {
        self.sup(n) - self.min(n)
    }
}

/// Number of legal (finite) entries of `q`.
pub fn legal_count(q: &[f64]) -> usize {
    q.iter().filter(|v| v.is_finite()).count()
}

/// The largest finite entry of `q` (−∞ if there is none).
pub(crate) fn max_finite(q: &[f64]) -> f64 {
    q.iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The policy of τ = 0: uniform over the maximisers (zero elsewhere).
pub(crate) fn argmax_policy(q: &[f64]) -> Vec<f64> {
    let m = max_finite(q);
    let ties = q
        .iter()
        .filter(|&&v| v == m && v.is_finite())
        .count()
        .max(1);
    q.iter()
        .map(|&v| {
            if v == m && v.is_finite() {
                1.0 / ties as f64
            } else {
                0.0
            }
        })
        .collect()
}

/// The policy of τ = ∞: uniform over the legal actions.
pub(crate) fn uniform_policy(q: &[f64]) -> Vec<f64> {
    let n = legal_count(q).max(1) as f64;
    q.iter()
        .map(|v| if v.is_finite() { 1.0 / n } else { 0.0 })
        .collect()
}

#[cfg(test)]
pub(crate) mod checks {
    //! Shared checks of every regulariser: the conjugate's gradient is the policy (finite differences),
    //! the conjugate is the value of the policy, ranges grow with |A|.
    use super::*;

    pub fn gradient_matches_policy(r: &dyn Regularizer, q: &[f64], tau: f64) {
        let pi = r.policy(q, tau);
        let h = 1e-6;
        for a in 0..q.len() {
            if !q[a].is_finite() {
                assert_eq!(pi[a], 0.0);
                continue;
            }
            let (mut up, mut down) = (q.to_vec(), q.to_vec());
            up[a] += h;
            down[a] -= h;
            let numeric = (r.conjugate(&up, tau) - r.conjugate(&down, tau)) / (2.0 * h);
            assert!(
                (numeric - pi[a]).abs() < 1e-6,
                "action {a}: {numeric} vs {}",
                pi[a]
            );
        }
        assert!((pi.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    pub fn conjugate_is_value_of_policy(r: &dyn Regularizer, q: &[f64], tau: f64) {
        let pi = r.policy(q, tau);
        let legal: Vec<f64> = pi
            .iter()
            .zip(q)
            .filter(|(_, q)| q.is_finite())
            .map(|(p, _)| *p)
            .collect();
        let value: f64 = pi
            .iter()
            .zip(q)
            .filter(|(&p, _)| p > 0.0)
            .map(|(p, q)| p * q)
            .sum::<f64>()
            - tau * r.omega(&legal);
        assert!(
            (r.conjugate(q, tau) - value).abs() < 1e-9,
            "{} vs {value}",
            r.conjugate(q, tau)
        );
        // No other distribution does better (a few perturbations).
        for k in 0..legal.len() {
            let mut other: Vec<f64> = legal.iter().map(|p| 0.9 * p).collect();
            other[k] += 0.1;
            let lq: Vec<f64> = q.iter().copied().filter(|v| v.is_finite()).collect();
            let v: f64 =
                other.iter().zip(&lq).map(|(p, q)| p * q).sum::<f64>() - tau * r.omega(&other);
            assert!(v <= r.conjugate(q, tau) + 1e-12);
        }
    }

    pub fn ranges_grow(r: &dyn Regularizer) {
        for n in 1..200 {
            assert!(r.range(n + 1) > r.range(n), "n = {n}");
        }
        assert_eq!(r.range(1), 0.0);
    }

    pub fn robust(r: &dyn Regularizer) {
        let masked = [1.0, f64::NEG_INFINITY, -2.0];
        for tau in [0.0, 1e-300, 1e-12, 0.3, 1e12, 1e300, f64::INFINITY] {
            for q in [
                &masked[..],
                &[5.0][..],
                &[f64::NEG_INFINITY, 3.0][..],
                &[1e300, -1e300][..],
            ] {
                let pi = r.policy(q, tau);
                assert!(
                    pi.iter().all(|p| p.is_finite() && *p >= 0.0),
                    "{q:?} τ={tau}: {pi:?}"
                );
                assert!(
                    (pi.iter().sum::<f64>() - 1.0).abs() < 1e-9,
                    "{q:?} τ={tau}: {pi:?}"
                );
                assert!(!r.conjugate(q, tau).is_nan(), "{q:?} τ={tau}");
            }
            // A single legal action: its value is its q, whatever τ.
            assert_eq!(r.conjugate(&[f64::NEG_INFINITY, 2.5], tau), 2.5, "τ={tau}");
            assert_eq!(r.policy(&[f64::NEG_INFINITY, 2.5], tau), vec![0.0, 1.0]);
        }
        assert_eq!(r.conjugate(&[f64::NEG_INFINITY; 3], 1.0), f64::NEG_INFINITY);
    }
}
