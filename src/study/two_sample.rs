//! Two-sample tests of whether two sets of draws come from one distribution: Pearson's chi-square
//! test of homogeneity for categories (trajectory lengths, fragment counts, first actions), and
//! the Kolmogorov–Smirnov test for real values (rewards).
//!
//! Chi-square: with counts a_k, b_k (totals A, B, N = A + B), E(a_k) = (a_k + b_k) A / N and
//! X² = Σ_k (a_k − E(a_k))² / E(a_k) + (b_k − E(b_k))² / E(b_k), chi-square with (bins − 1) degrees
//! of freedom. The approximation needs every expected count ≥ 5 (Cochran), so the categories
//! below it are pooled into one bin, and that bin, if still below, into the smallest other.
//!
//! Kolmogorov–Smirnov: D = sup |F_a − F_b| over the empirical distribution functions, and the
//! asymptotic p = Q(√(AB / N) · D), Q(λ) = 2 Σ_{k≥1} (−1)^(k−1) e^(−2k²λ²) (the limiting
//! Kolmogorov distribution, scipy's `kstwobign.sf`), fine for samples of thousands.

use std::collections::BTreeMap;

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// A chi-square test's statistic, degrees of freedom (bins − 1 after pooling) and p-value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChiSquare {
    pub statistic: f64,
    pub dof: usize,
    pub p: f64,
}

/// Pearson's test that the categories of `a` and `b` (a count per category each) have one
/// distribution; None when fewer than two bins are left after pooling (nothing to compare) or a
/// side is empty.
pub fn chi_square_homogeneity<K: Ord>(counts: &BTreeMap<K, (usize, usize)>) -> Option<ChiSquare> {
    let (total_a, total_b) = counts
        .values()
        .fold((0, 0), |(x, y), &(a, b)| (x + a, y + b));
    if total_a == 0 || total_b == 0 {
        return None;
    }
    let n = (total_a + total_b) as f64;
    let smaller = total_a.min(total_b) as f64;
    let large_enough = |(a, b): (usize, usize)| (a + b) as f64 * smaller / n >= 5.0;
    let mut bins: Vec<(usize, usize)> = Vec::new();
    let mut pooled = (0, 0);
    for &(a, b) in counts.values() {
        if large_enough((a, b)) {
            bins.push((a, b));
        } else {
            pooled = (pooled.0 + a, pooled.1 + b);
        }
    }
    if pooled.0 + pooled.1 > 0 {
        if large_enough(pooled) || bins.is_empty() {
            bins.push(pooled);
        } else {
            let smallest = (0..bins.len()).min_by_key(|&i| bins[i].0 + bins[i].1)?;
            bins[smallest] = (bins[smallest].0 + pooled.0, bins[smallest].1 + pooled.1);
        }
    }
    if bins.len() < 2 {
        return None;
    }
    let statistic: f64 = bins
        .iter()
        .map(|&(a, b)| {
            let t = (a + b) as f64;
            let (ea, eb) = (t * total_a as f64 / n, t * total_b as f64 / n);
            (a as f64 - ea).powi(2) / ea + (b as f64 - eb).powi(2) / eb
        })
        .sum();
    let dof = bins.len() - 1;
    let p = ChiSquared::new(dof as f64).ok()?.sf(statistic);
    Some(ChiSquare { statistic, dof, p })
}

/// The two-sample Kolmogorov–Smirnov statistic D and its asymptotic p-value; None if a side is
/// empty or holds a NaN.
pub fn kolmogorov_smirnov(a: &[f64], b: &[f64]) -> Option<(f64, f64)> {
    if a.is_empty() || b.is_empty() || a.iter().chain(b).any(|x| x.is_nan()) {
        return None;
    }
    let sorted = |x: &[f64]| {
        let mut x = x.to_vec();
        x.sort_by(f64::total_cmp);
        x
    };
    let (a, b) = (sorted(a), sorted(b));
    let (na, nb) = (a.len() as f64, b.len() as f64);
    // Walk both sorted samples, stepping past every copy of the next value on both sides before
    // comparing the two distribution functions (ties move both at once).
    let (mut i, mut j, mut d) = (0, 0, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / na - j as f64 / nb).abs());
    }
    let lambda = (na * nb / (na + nb)).sqrt() * d;
    Some((d, kolmogorov_q(lambda)))
}

/// Q(λ) = P(K > λ) for Kolmogorov's distribution K.
fn kolmogorov_q(lambda: f64) -> f64 {
    if lambda < 0.2 {
        // The series converges slowly here, where Q is 1 to 15 digits.
        return 1.0;
    }
    let sum: f64 = (1..=100)
        .map(|k| {
            let k = k as f64;
            let sign = if k as i64 % 2 == 1 { 1.0 } else { -1.0 };
            sign * (-2.0 * k * k * lambda * lambda).exp()
        })
        .sum();
    (2.0 * sum).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(a: &[usize], b: &[usize]) -> BTreeMap<usize, (usize, usize)> {
        a.iter()
            .zip(b)
            .enumerate()
            .map(|(k, (&x, &y))| (k, (x, y)))
            .collect()
    }

    /// Against scipy 1.10's chi2_contingency(correction=False) on the same tables.
    #[test]
    fn chi_square_agrees_with_scipy() {
        let t = chi_square_homogeneity(&table(&[30, 20, 10, 8], &[25, 28, 12, 9])).unwrap();
        assert_eq!(t.dof, 3);
        assert!((t.statistic - 1.778_174_053_260_559_4).abs() < 1e-12);
        assert!((t.p - 0.619_695_984_781_904_8).abs() < 1e-9);
    }

    /// A category expected below 5 is pooled, and the pooled bin, still below 5, goes into the
    /// smallest other: [30 20 10 5 | 25 28 12 4] is tested as [30 20 15 | 25 28 16], whose
    /// scipy figures are X² = 1.70225 with 2 degrees of freedom, p = 0.42693.
    #[test]
    fn small_categories_are_pooled() {
        let t = chi_square_homogeneity(&table(&[30, 20, 10, 5], &[25, 28, 12, 4])).unwrap();
        let direct = chi_square_homogeneity(&table(&[30, 20, 15], &[25, 28, 16])).unwrap();
        assert_eq!(t.dof, 2);
        assert_eq!(t, direct);
        assert!((t.statistic - 1.702_250_686_822_918).abs() < 1e-12);
        assert!((t.p - 0.426_934_213_908_270_47).abs() < 1e-9);
    }

    #[test]
    fn one_bin_or_an_empty_side_is_no_test() {
        assert_eq!(chi_square_homogeneity(&table(&[40], &[50])), None);
        assert_eq!(chi_square_homogeneity(&table(&[0, 0], &[5, 9])), None);
    }

    /// Against scipy 1.10: ks_2samp(a, b).statistic, and kstwobign.sf(√(7·8/15) D) and at other λ.
    #[test]
    fn kolmogorov_smirnov_agrees_with_scipy() {
        let a = [0.1, 0.4, 0.35, 0.8, 0.9, 0.2, 0.55];
        let b = [0.3, 0.6, 0.65, 0.7, 0.95, 0.99, 0.85, 0.75];
        let (d, p) = kolmogorov_smirnov(&a, &b).unwrap();
        assert!((d - 0.589_285_714_285_714_3).abs() < 1e-12);
        assert!((p - 0.149_549_377_153_491_95).abs() < 1e-9);
        for (lambda, q) in [
            (0.5, 9.639_452_44e-1),
            (1.0, 2.699_996_72e-1),
            (1.36, 4.948_587_68e-2),
            (2.0, 6.709_252_56e-4),
        ] {
            assert!((kolmogorov_q(lambda) - q).abs() < 1e-9, "Q({lambda})");
        }
    }

    #[test]
    fn identical_samples_have_d_zero_and_ties_step_together() {
        let x = [1.0, 2.0, 2.0, 3.0];
        assert_eq!(kolmogorov_smirnov(&x, &x), Some((0.0, 1.0)));
        let (d, _) = kolmogorov_smirnov(&[1.0, 1.0], &[1.0, 2.0]).unwrap();
        assert!((d - 0.5).abs() < 1e-15);
    }
}
