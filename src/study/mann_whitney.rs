//! The two-sided Mann–Whitney U test, for "is one method's per-run value larger than the other's"
//! without assuming a distribution. U₁ = Σ ranks of x − n₁(n₁ + 1)/2 (ties take their mean rank).
//! As SciPy's `mannwhitneyu` (method "auto") computes it, so that a figure can be checked there:
//! exactly (U's distribution over all splits of the pooled values) when the smaller sample has at
//! most 8 values and there are no ties (and, here only, the larger at most 200: the count grows
//! with n₁²n₂²), else by the normal approximation with the tie and continuity corrections,
//! z = (max(U₁, U₂) − n₁n₂/2 − 1/2) / σ,
//! σ² = n₁n₂/12 · (n + 1 − Σ(t³ − t) / (n(n − 1))), p = erfc(z / √2).

/// A test's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MannWhitney {
    /// U of the first sample: how many (x, y) pairs have x > y, ties counting one half.
    pub u: f64,
    /// The two-sided p-value.
    pub p: f64,
    /// Whether `p` is exact (else the normal approximation's).
    pub exact: bool,
}

/// The report's line for the test of `a`'s values against `b`'s (None when there is no test):
/// `* A against B: U = u of n₁n₂, two-sided p = p (how)`.
pub fn report_line(a: (&str, &[f64]), b: (&str, &[f64])) -> Option<String> {
    let t = mann_whitney(a.1, b.1)?;
    Some(format!(
        "* {} against {}: U = {:.1} of {}, two-sided p = {:.3} ({})",
        a.0,
        b.0,
        t.u,
        a.1.len() * b.1.len(),
        t.p,
        if t.exact {
            "exact"
        } else {
            "normal approximation with tie and continuity corrections"
        }
    ))
}

/// The test of `x` against `y`; `None` when either is empty or a value is not finite.
pub fn mann_whitney(x: &[f64], y: &[f64]) -> Option<MannWhitney> {
    let (n1, n2) = (x.len(), y.len());
    if n1 == 0 || n2 == 0 || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    let mut pooled: Vec<(f64, bool)> = x
        .iter()
        .map(|&v| (v, true))
        .chain(y.iter().map(|&v| (v, false)))
        .collect();
    pooled.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = pooled.len();
    let (mut rank_sum, mut tie_term, mut i) = (0.0, 0.0, 0);
    while i < n {
        let mut j = i;
        while j + 1 < n && pooled[j + 1].0 == pooled[i].0 {
            j += 1;
        }
        // Ranks i + 1 ..= j + 1 share their mean.
        let rank = (i + j + 2) as f64 / 2.0;
        rank_sum += rank * pooled[i..=j].iter().filter(|p| p.1).count() as f64;
        let t = (j - i + 1) as f64;
        tie_term += t * t * t - t;
        i = j + 1;
    }
    let u1 = rank_sum - (n1 * (n1 + 1)) as f64 / 2.0;
    let u2 = (n1 * n2) as f64 - u1;
    let big = u1.max(u2);
    if n1.min(n2) <= 8 && n1.max(n2) <= 200 && tie_term == 0.0 {
        // P(U ≥ big) under the null, by counting: c[k] splits give U = k.
        let counts = u_counts(n1, n2);
        let total: f64 = counts.iter().sum();
        let at_least: f64 = counts[big as usize..].iter().sum();
        return Some(MannWhitney {
            u: u1,
            p: (2.0 * at_least / total).min(1.0),
            exact: true,
        });
    }
    let (a, b, nf) = (n1 as f64, n2 as f64, n as f64);
    let sigma = (a * b / 12.0 * ((nf + 1.0) - tie_term / (nf * (nf - 1.0)))).sqrt();
    let p = if sigma == 0.0 {
        1.0
    } else {
        let z = (big - a * b / 2.0 - 0.5) / sigma;
        libm::erfc(z / std::f64::consts::SQRT_2).min(1.0)
    };
    Some(MannWhitney {
        u: u1,
        p,
        exact: false,
    })
}

/// How many of the C(n₁ + n₂, n₁) orderings of two samples without ties give each U, 0 ..= n₁n₂:
/// c(n₁, n₂, u) = c(n₁ − 1, n₂, u − n₂) + c(n₁, n₂ − 1, u) (the largest value is in x or in y).
fn u_counts(n1: usize, n2: usize) -> Vec<f64> {
    // table[i][j] = the counts for sizes (i, j).
    let mut table: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); n2 + 1]; n1 + 1];
    for i in 0..=n1 {
        for j in 0..=n2 {
            table[i][j] = if i == 0 || j == 0 {
                vec![1.0]
            } else {
                let mut c = vec![0.0; i * j + 1];
                for (u, v) in table[i - 1][j].iter().enumerate() {
                    c[u + j] += v;
                }
                for (u, v) in table[i][j - 1].iter().enumerate() {
                    c[u] += v;
                }
                c
            };
        }
    }
    std::mem::take(&mut table[n1][n2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_p_values_count_the_splits() {
        // Complete separation of 3 and 3: U = 9 or 0 in 1 of C(6, 3) = 20 splits each, p = 2/20.
        let t = mann_whitney(&[4.0, 5.0, 6.0], &[1.0, 2.0, 3.0]).unwrap();
        assert_eq!((t.u, t.exact), (9.0, true));
        assert!((t.p - 0.1).abs() < 1e-12);
        // 5 and 5 separated: p = 2 / C(10, 5) = 2/252.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [6.0, 7.0, 8.0, 9.0, 10.0];
        let t = mann_whitney(&x, &y).unwrap();
        assert_eq!(t.u, 0.0);
        assert!((t.p - 2.0 / 252.0).abs() < 1e-12);
        // Interleaved 1 3 5 | 2 4 6: U₁ = 3 of 9; P(U ≥ 6) = 7/20 (U = 6, 7, 8, 9: 3 + 2 + 1 + 1).
        let t = mann_whitney(&[1.0, 3.0, 5.0], &[2.0, 4.0, 6.0]).unwrap();
        assert_eq!(t.u, 3.0);
        assert!((t.p - 0.7).abs() < 1e-12);
        let counts = u_counts(3, 3);
        assert_eq!(counts, [1.0, 1.0, 2.0, 3.0, 3.0, 3.0, 3.0, 2.0, 1.0, 1.0]);
    }

    #[test]
    fn the_normal_approximation_with_ties() {
        // 8 against 8 separated: exact, 2 / C(16, 8) (SciPy: 0.0001554001554).
        let x: Vec<f64> = (1..=8).map(f64::from).collect();
        let y: Vec<f64> = (9..=16).map(f64::from).collect();
        let t = mann_whitney(&y, &x).unwrap();
        assert_eq!((t.u, t.exact), (64.0, true));
        assert!((t.p - 2.0 / 12870.0).abs() < 1e-15);
        // 9 against 9 separated: U = 81, σ² = 81/12 · 19, z = (81 − 40.5 − 0.5) / σ (SciPy's p).
        let x: Vec<f64> = (1..=9).map(f64::from).collect();
        let y: Vec<f64> = (10..=18).map(f64::from).collect();
        let t = mann_whitney(&y, &x).unwrap();
        let z = 40.0 / (81.0 / 12.0 * 19.0f64).sqrt();
        assert_eq!((t.u, t.exact), (81.0, false));
        assert!((t.p - libm::erfc(z / std::f64::consts::SQRT_2)).abs() < 1e-15);
        assert!(
            (t.p - 0.000_412_294_802_061_691_3).abs() < 1e-15,
            "SciPy's: {}",
            t.p
        );
        // Ties: a tie counts one half (SciPy: p = 0.4142161782425252), and all values equal says
        // nothing.
        let t = mann_whitney(&[1.0, 2.0], &[2.0, 3.0]).unwrap();
        assert_eq!((t.u, t.exact), (0.5, false));
        assert!((t.p - 0.414_216_178_242_525_2).abs() < 1e-12, "{}", t.p);
        assert_eq!(mann_whitney(&[1.0; 4], &[1.0; 5]).unwrap().p, 1.0);
        assert!(mann_whitney(&[], &[1.0]).is_none());
        assert!(mann_whitney(&[f64::NAN], &[1.0]).is_none());
    }
}
