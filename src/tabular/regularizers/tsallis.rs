//! Negative Tsallis entropy with q = 2 (its conjugate is sparsemax).

use super::{argmax_policy, legal_count, max_finite, uniform_policy, Regularizer};

/// Negative Tsallis entropy with q = 2: Ω(π) = k/(q − 1) · (Σ π_a^q − 1) = k (Σ π_a² − 1).
/// ∇Ω*_τ(q) = sparsemax(q / (2 k τ)); sup 0, min k (1/n − 1), range k (1 − 1/n) (the spec's
/// correction of the paper's 1/|A|^q). With k = 1/2 the conjugate is "spmax" (Lee et al. 2019).
#[derive(Debug, Clone, Copy)]
pub struct Tsallis2 {
    pub k: f64,
}

impl Default for Tsallis2 {
    fn default() -> Self {
        Tsallis2 { k: 0.5 }
    }
}

/// Sparsemax (Martins & Astudillo 2016): the Euclidean projection of z onto the simplex. Sort z
/// descending, K = max{ j : 1 + j z_(j) > Σ_{i≤j} z_(i) }, θ = (Σ_{i≤K} z_(i) − 1) / K,
/// p_a = max(z_a − θ, 0). Masked (−∞) entries get 0. Returns p and θ.
pub fn sparsemax(z: &[f64]) -> (Vec<f64>, f64) {
    let mut sorted: Vec<f64> = z.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let (mut cumulative, mut support_sum, mut k) = (0.0, 0.0, 0usize);
    for (j, &v) in sorted.iter().enumerate() {
        cumulative += v;
        if 1.0 + (j + 1) as f64 * v > cumulative {
            k = j + 1;
            support_sum = cumulative;
        }
    }
    let theta = (support_sum - 1.0) / k.max(1) as f64;
    let p = z
        .iter()
        .map(|&v| {
            if v.is_finite() {
                (v - theta).max(0.0)
            } else {
                0.0
            }
        })
        .collect();
    (p, theta)
}

impl Regularizer for Tsallis2 {
    fn omega(&self, pi: &[f64]) -> f64 {
        self.k * (pi.iter().map(|p| p * p).sum::<f64>() - 1.0)
    }

    fn policy(&self, q: &[f64], tau: f64) -> Vec<f64> {
        if tau == 0.0 || legal_count(q) <= 1 {
            return argmax_policy(q);
        }
        if tau.is_infinite() {
            return uniform_policy(q);
        }
        // Sparsemax is shift invariant: subtracting the maximum keeps z finite for tiny τ.
        let m = max_finite(q);
        let z: Vec<f64> = q.iter().map(|v| (v - m) / (2.0 * self.k * tau)).collect();
        sparsemax(&z).0
    }

    fn sup(&self, _n: usize) -> f64 {
        0.0
    }

    fn min(&self, n: usize) -> f64 {
        self.k * (1.0 / n as f64 - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::super::checks;
    use super::*;

    #[test]
    fn sparsemax_and_spmax() {
        let (p, _) = sparsemax(&[1.0, 0.5, -3.0]);
        assert!((p[0] - 0.75).abs() < 1e-15 && (p[1] - 0.25).abs() < 1e-15 && p[2] == 0.0);
        let r = Tsallis2::default();
        let q = [0.3, -0.2, 0.27, 0.0];
        for tau in [0.05f64, 0.4, 1.0, 7.0] {
            // spmax: τ (½ Σ_{a ∈ S} (z_a² − θ²) + ½) with z = q / τ.
            let z: Vec<f64> = q.iter().map(|v| v / tau).collect();
            let (p, theta) = sparsemax(&z);
            let spmax: f64 = tau
                * (0.5
                    * z.iter()
                        .zip(&p)
                        .filter(|(_, &p)| p > 0.0)
                        .map(|(z, _)| z * z - theta * theta)
                        .sum::<f64>()
                    + 0.5);
            assert!((r.conjugate(&q, tau) - spmax).abs() < 1e-12, "τ={tau}");
            checks::gradient_matches_policy(&r, &q, tau);
            checks::conjugate_is_value_of_policy(&r, &q, tau);
        }
        for k in [0.5, 1.0, 2.0] {
            let r = Tsallis2 { k };
            assert!((r.range(4) - k * (1.0 - 0.25)).abs() < 1e-15);
            checks::gradient_matches_policy(&r, &q, 0.3);
            checks::ranges_grow(&r);
        }
        checks::robust(&r);
    }
}
