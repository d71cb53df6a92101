//! The paper's two toy MDPs (Figure 1) and their closed forms (toy-and-hypergrid.md §2-3).

use super::{FiniteMdp, Transition};

/// Toy MDP 1, "n + 1 paths": from s1 (state 0) action a0 goes straight to the end and action 1 to s2
/// (state 1), both with reward r; s2 has n actions to the end with reward 0.
pub fn paths(n: usize, r: f64) -> FiniteMdp {
    FiniteMdp {
        actions: vec![
            vec![Transition::to(None, r), Transition::to(Some(1), r)],
            (0..n).map(|_| Transition::to(None, 0.0)).collect(),
        ],
    }
}

/// Toy MDP 2, "n self-loops": s1 (state 0) has action a0 to the end and n self-loops, all with
/// reward r.
pub fn self_loops(n: usize, r: f64) -> FiniteMdp {
    let mut actions = vec![Transition::to(None, r)];
    actions.extend((0..n).map(|_| Transition::to(Some(0), r)));
    FiniteMdp {
        actions: vec![actions],
    }
}

/// Closed forms of toy MDP 1: (V(s1), π(a0 | s1)) for SQL: (r + τ ln(n + 1), 1 / (n + 1)).
pub fn paths_sql(n: usize, r: f64, tau: f64) -> (f64, f64) {
    (r + tau * ((n + 1) as f64).ln(), 1.0 / (n + 1) as f64)
}

/// ... and for decoupled SQL (n ≥ 2): (r + τ ln 3 / ln 2, 1 / 3), whatever n.
pub fn paths_decoupled(r: f64, tau: f64) -> (f64, f64) {
    (r + tau * 3f64.ln() / 2f64.ln(), 1.0 / 3.0)
}

/// Closed forms of toy MDP 2 for SQL: V = r − τ ln(1 − n e^{r/τ}), π(a0) = 1 − n e^{r/τ};
/// `None` when n e^{r/τ} ≥ 1 (no finite solution).
pub fn self_loops_sql(n: usize, r: f64, tau: f64) -> Option<(f64, f64)> {
    let loops = n as f64 * (r / tau).exp();
    (loops < 1.0).then(|| (r - tau * (1.0 - loops).ln(), 1.0 - loops))
}

/// ... and for decoupled SQL (τ' = τ / ln(n + 1)): V = r − τ' ln(1 − n (n+1)^{r/τ}),
/// π(a0) = 1 − n (n+1)^{r/τ}; `None` when n (n+1)^{r/τ} ≥ 1 ⇔ r/τ ≥ −ln n / ln(n + 1).
pub fn self_loops_decoupled(n: usize, r: f64, tau: f64) -> Option<(f64, f64)> {
    let tau1 = tau / ((n + 1) as f64).ln();
    let loops = n as f64 * ((n + 1) as f64).powf(r / tau);
    (loops < 1.0).then(|| (r - tau1 * (1.0 - loops).ln(), 1.0 - loops))
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::super::{soft_q_learning, soft_value_iteration, SolveOptions};
    use super::*;
    use crate::tabular::regularizers::{Decoupled, NegativeEntropy, Regularizer};

    fn opts(tau: f64) -> SolveOptions {
        SolveOptions {
            tau,
            tolerance: 1e-13,
            ..SolveOptions::default()
        }
    }

    #[test]
    fn paths_match_the_closed_forms() {
        let (r, tau) = (0.7, 0.5);
        for n in 1..=50 {
            let mdp = paths(n, r);
            let sql = soft_value_iteration(&mdp, &NegativeEntropy, opts(tau));
            let (v, p) = paths_sql(n, r, tau);
            assert!(sql.converged);
            assert!((sql.v[0] - v).abs() < 1e-9, "n={n}");
            assert!(
                (NegativeEntropy.policy(&sql.q[0], tau)[0] - p).abs() < 1e-9,
                "n={n}"
            );
            if n >= 2 {
                let reg = Decoupled(NegativeEntropy);
                let dec = soft_value_iteration(&mdp, &reg, opts(tau));
                let (v, p) = paths_decoupled(r, tau);
                assert!((dec.v[0] - v).abs() < 1e-9, "n={n}");
                assert!((reg.policy(&dec.q[0], tau)[0] - p).abs() < 1e-9, "n={n}");
            }
        }
    }

    /// KL to uniform (mellowmax) and Tsallis (q = 2, k = 1/2) on toy MDP 1. Mellowmax of n equal
    /// values is that value, so V(s2) = 0 and π(a0) = 1/2 for every n. Tsallis: V(s2) = τ (1 − 1/n) / 2,
    /// and sparsemax of a gap d < 1 gives π(a0) = (1 − d) / 2 = (1 + 1/n) / 4; decoupled, V(s2) = τ and
    /// τ1 = τ / L(2) = 4τ give π(a0) = 3/8 for every n.
    #[test]
    fn paths_with_kl_and_tsallis() {
        use crate::tabular::regularizers::{KlUniform, Tsallis2};
        let (r, tau) = (0.7, 0.5);
        for n in 2..=50 {
            let mdp = paths(n, r);
            for reg in [&KlUniform as &dyn Regularizer, &Decoupled(KlUniform)] {
                let s = soft_value_iteration(&mdp, reg, opts(tau));
                assert!(s.v[1].abs() < 1e-12 && (s.v[0] - r).abs() < 1e-12, "n={n}");
                assert!((reg.policy(&s.q[0], tau)[0] - 0.5).abs() < 1e-12);
            }
            let ts = Tsallis2::default();
            let s = soft_value_iteration(&mdp, &ts, opts(tau));
            let inv = 1.0 / n as f64;
            assert!((s.v[1] - tau * (1.0 - inv) / 2.0).abs() < 1e-12, "n={n}");
            assert!(
                (ts.policy(&s.q[0], tau)[0] - (1.0 + inv) / 4.0).abs() < 1e-12,
                "n={n}"
            );
            let dec = Decoupled(ts);
            let s = soft_value_iteration(&mdp, &dec, opts(tau));
            assert!((s.v[1] - tau).abs() < 1e-12, "n={n}");
            assert!(
                (dec.policy(&s.q[0], tau)[0] - 3.0 / 8.0).abs() < 1e-12,
                "n={n}"
            );
        }
    }

    #[test]
    fn self_loops_match_the_closed_forms_and_diverge_where_they_should() {
        let (r, tau) = (-1.0, 0.4);
        for n in 1..=50 {
            let mdp = self_loops(n, r);
            let sql = soft_value_iteration(&mdp, &NegativeEntropy, opts(tau));
            match self_loops_sql(n, r, tau) {
                Some((v, p)) => {
                    assert!(sql.converged, "n={n}");
                    assert!((sql.v[0] - v).abs() < 1e-9, "n={n}: {} vs {v}", sql.v[0]);
                    assert!((NegativeEntropy.policy(&sql.q[0], tau)[0] - p).abs() < 1e-9);
                }
                None => assert!(!sql.converged, "n={n}: n e^(r/τ) ≥ 1 must diverge"),
            }
        }
        // n e^{-2.5} crosses 1 between n = 12 and 13.
        assert!(self_loops_sql(12, r, tau).is_some() && self_loops_sql(13, r, tau).is_none());

        // Decoupled: r ≤ −τ converges for every n (and matches the closed form).
        let reg = Decoupled(NegativeEntropy);
        for (r, tau) in [(-1.0, 1.0), (-1.0, 0.4), (-2.0, 1.5)] {
            for n in 1..=50 {
                let dec = soft_value_iteration(&self_loops(n, r), &reg, opts(tau));
                let (v, p) = self_loops_decoupled(n, r, tau).expect("r ≤ −τ always converges");
                assert!(dec.converged, "n={n}");
                assert!((dec.v[0] - v).abs() < 1e-9, "n={n}: {} vs {v}", dec.v[0]);
                assert!((reg.policy(&dec.q[0], tau)[0] - p).abs() < 1e-9);
            }
        }
        // Above the threshold r/τ ≥ −ln n / ln(n+1) the decoupled equation has no solution either.
        let (n, tau) = (5, 1.0);
        let r = -0.95 * (n as f64).ln() / ((n + 1) as f64).ln();
        assert!(self_loops_decoupled(n, r, tau).is_none());
        assert!(!soft_value_iteration(&self_loops(n, r), &reg, opts(tau)).converged);
    }

    /// Proposition 1: with decoupled entropy, max reward < −τ guarantees a solution, however many
    /// actions; plain entropy fails on the same MDPs once n e^{r/τ} ≥ 1.
    #[test]
    fn proposition_1() {
        let tau = 0.8;
        let r = -tau * 1.01;
        for n in [2, 10, 100, 1000] {
            let dec =
                soft_value_iteration(&self_loops(n, r), &Decoupled(NegativeEntropy), opts(tau));
            assert!(dec.converged, "n={n}");
        }
        assert!(!soft_value_iteration(&self_loops(10, r), &NegativeEntropy, opts(tau)).converged);
    }

    #[test]
    fn algorithm_1_reaches_the_exact_soft_values() {
        let (r, tau) = (0.3, 0.5);
        let mdp = paths(6, r);
        let reg = Decoupled(NegativeEntropy);
        let exact = soft_value_iteration(&mdp, &reg, opts(tau));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let q = soft_q_learning(&mdp, &reg, tau, 1.0, 1.0, 0, 500, 10, &mut rng);
        for (a, b) in q.iter().flatten().zip(exact.q.iter().flatten()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        let v = reg.conjugate(&q[0], tau);
        assert!((v - paths_decoupled(r, tau).0).abs() < 1e-12);
    }
}
