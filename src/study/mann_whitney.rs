//! The two-sided Mann–Whitney U test, for "is one method's per-run value larger than the other's"
//! without assuming a distribution. U₁ = Σ ranks of x − n₁(n₁ + 1)/2 (ties take their mean rank),
//! U₁ + U₂ = n₁n₂, and the two-sided p is P(|U − n₁n₂/2| ≥ |U₁ − n₁n₂/2|) under the null that
//! every split of the pooled values into samples of n₁ and n₂ is equally likely.
//!
//! Exact, by counting those splits, whenever the pooled sample has at most [`EXACT_UP_TO`] values,
//! ties included: with the few seeds a study has, values often tie (a mode count of 4 on both
//! sides), and there the normal approximation is optimistic (3 against 5 seeds with one tie at
//! U = 14.5 of 15: p = 0.048 by the normal approximation, 4/56 = 0.071 exactly). Without ties the
//! exact p is SciPy's `mannwhitneyu(method="exact")`; with ties it is SciPy's `permutation_test`
//! of |U₁ − n₁n₂/2| (`alternative="greater"`). Ties can make U's law lopsided, and then a tail
//! that no split reaches adds nothing: SciPy's default two-sided `permutation_test` of U doubles
//! the smaller tail instead, and gives twice this p there. Larger samples get the normal
//! approximation with the tie and continuity corrections, as SciPy's `method="asymptotic"`:
//! z = (max(U₁, U₂) − n₁n₂/2 − 1/2) / σ,
//! σ² = n₁n₂/12 · (n + 1 − Σ(t³ − t) / (n(n − 1))), p = erfc(z / √2).

/// The largest pooled sample whose p is exact: its C(n, n₁) ≤ C(60, 30) ≈ 1.2·10¹⁷ splits are
/// counted without rounding in u128, and beyond it the normal approximation is close.
pub const EXACT_UP_TO: usize = 60;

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

/// One run of equal values in the sorted pooled sample.
struct TieGroup {
    /// Twice the group's mean rank, an integer where the mean itself may end in a half.
    doubled_rank: u64,
    /// How many values it holds.
    size: usize,
    /// How many of them are the first sample's.
    in_x: usize,
}

/// The test of `x` against `y`; `None` when either is empty or a value is not finite.
pub fn mann_whitney(x: &[f64], y: &[f64]) -> Option<MannWhitney> {
    let (n1, n2) = (x.len(), y.len());
    if n1 == 0 || n2 == 0 || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    let groups = tie_groups(x, y);
    let n = n1 + n2;
    // 2U₁ = 2 Σ ranks of x − n₁(n₁ + 1), in integers.
    let doubled_ranks_x: u64 = groups.iter().map(|g| g.doubled_rank * g.in_x as u64).sum();
    let doubled_u1 = doubled_ranks_x - (n1 * (n1 + 1)) as u64;
    let u1 = doubled_u1 as f64 / 2.0;
    if n <= EXACT_UP_TO {
        return Some(MannWhitney {
            u: u1,
            p: exact_p(&groups, n1, n2, doubled_u1),
            exact: true,
        });
    }
    let tie_term: f64 = groups
        .iter()
        .map(|g| {
            let t = g.size as f64;
            t * t * t - t
        })
        .sum();
    let (a, b, nf) = (n1 as f64, n2 as f64, n as f64);
    let big = u1.max(a * b - u1);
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

/// The pooled values' tie groups, in increasing order.
fn tie_groups(x: &[f64], y: &[f64]) -> Vec<TieGroup> {
    let mut pooled: Vec<(f64, bool)> = x
        .iter()
        .map(|&v| (v, true))
        .chain(y.iter().map(|&v| (v, false)))
        .collect();
    pooled.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut groups = Vec::new();
    let mut i = 0;
    while i < pooled.len() {
        let mut j = i;
        while j + 1 < pooled.len() && pooled[j + 1].0 == pooled[i].0 {
            j += 1;
        }
        // Ranks i + 1 ..= j + 1 share their mean (i + j + 2) / 2.
        groups.push(TieGroup {
            doubled_rank: (i + j + 2) as u64,
            size: j - i + 1,
            in_x: pooled[i..=j].iter().filter(|p| p.1).count(),
        });
        i = j + 1;
    }
    groups
}

/// P(|2U − n₁n₂| ≥ |2U₁ − n₁n₂|) over the C(n₁ + n₂, n₁) equally likely splits of the pooled
/// values, by counting how many splits give each rank sum of the first sample: a knapsack over the
/// tie groups, where taking k of a group's t values adds k times its mean rank in C(t, k) ways.
fn exact_p(groups: &[TieGroup], n1: usize, n2: usize, doubled_u1: u64) -> f64 {
    // Every value's doubled rank: 2 · n(n + 1)/2.
    let max_sum = (n1 + n2) * (n1 + n2 + 1);
    // ways[c][s]: the splits of the groups so far that put c values, of doubled rank sum s, in x.
    let mut ways = vec![vec![0u128; max_sum + 1]; n1 + 1];
    ways[0][0] = 1;
    for g in groups {
        let r = g.doubled_rank as usize;
        let choose = binomials(g.size);
        // From the largest count down, so that each group is taken once.
        for c in (1..=n1).rev() {
            for k in 1..=g.size.min(c) {
                let (low, high) = ways.split_at_mut(c);
                let (from, to) = (&low[c - k], &mut high[0]);
                for s in 0..=max_sum - k * r {
                    if from[s] != 0 {
                        to[s + k * r] += from[s] * choose[k];
                    }
                }
            }
        }
    }
    let offset = (n1 * (n1 + 1)) as i128;
    let centre = (n1 * n2) as i128;
    let observed = (doubled_u1 as i128 - centre).abs();
    let (mut total, mut as_far) = (0u128, 0u128);
    for (s, &count) in ways[n1].iter().enumerate() {
        total += count;
        if (s as i128 - offset - centre).abs() >= observed {
            as_far += count;
        }
    }
    as_far as f64 / total as f64
}

/// C(t, 0), …, C(t, t).
fn binomials(t: usize) -> Vec<u128> {
    let mut row = vec![1u128; t + 1];
    for k in 1..=t {
        row[k] = row[k - 1] * (t + 1 - k) as u128 / k as u128;
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The two-sided p by listing every split of the pooled values (2ⁿ subsets, the right-sized
    /// ones kept), to check the count against.
    fn p_by_listing(x: &[f64], y: &[f64]) -> f64 {
        let pooled: Vec<f64> = x.iter().chain(y).copied().collect();
        let (n1, n) = (x.len(), pooled.len());
        let centre = (n1 * y.len()) as f64 / 2.0;
        let u = |a: &[f64], b: &[f64]| -> f64 {
            a.iter()
                .flat_map(|&p| {
                    b.iter()
                        .map(move |&q| (p > q) as u8 as f64 + (p == q) as u8 as f64 / 2.0)
                })
                .sum()
        };
        let observed = (u(x, y) - centre).abs();
        let (mut total, mut as_far) = (0, 0);
        for mask in 0u32..1 << n {
            if mask.count_ones() as usize != n1 {
                continue;
            }
            let (a, b): (Vec<_>, Vec<_>) = (0..n).partition(|i| mask >> i & 1 == 1);
            let a: Vec<f64> = a.iter().map(|&i| pooled[i]).collect();
            let b: Vec<f64> = b.iter().map(|&i| pooled[i]).collect();
            total += 1;
            if (u(&a, &b) - centre).abs() >= observed {
                as_far += 1;
            }
        }
        as_far as f64 / total as f64
    }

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
        // 9 and 9 separated: 2 / C(18, 9), SciPy's method="exact".
        let x: Vec<f64> = (1..=9).map(f64::from).collect();
        let y: Vec<f64> = (10..=18).map(f64::from).collect();
        let t = mann_whitney(&y, &x).unwrap();
        assert_eq!((t.u, t.exact), (81.0, true));
        assert!((t.p - 2.0 / 48620.0).abs() < 1e-15);
        assert!(
            (t.p - 4.113_533_525_298_231e-5).abs() < 1e-18,
            "SciPy's: {}",
            t.p
        );
    }

    #[test]
    fn exact_p_values_with_ties_count_the_splits() {
        // The paper code's decoupled modes at 400 against fragflow's: one tie at 4, U = 14.5 of
        // 15; 4 of C(8, 3) = 56 splits are as far from 7.5 (the normal approximation: 0.048).
        let t = mann_whitney(&[23.0, 7.0, 4.0], &[2.0, 1.0, 1.0, 4.0, 2.0]).unwrap();
        assert_eq!((t.u, t.exact), (14.5, true));
        assert!((t.p - 4.0 / 56.0).abs() < 1e-15);
        // SciPy's permutation_test of |U₁ − n₁n₂/2| on each.
        for (x, y, u, scipy) in [
            (
                &[1.0, 2.0][..],
                &[2.0, 3.0][..],
                0.5,
                0.666_666_666_666_666_6,
            ),
            (
                &[1.0, 1.0, 2.0, 2.0, 3.0],
                &[2.0, 3.0, 3.0, 4.0],
                3.0,
                0.103_174_603_174_603_17,
            ),
            (
                &[0.0, 0.0, 0.0, 1.0],
                &[0.0, 1.0, 1.0, 1.0, 2.0, 2.0],
                4.0,
                0.109_523_809_523_809_52,
            ),
        ] {
            let t = mann_whitney(x, y).unwrap();
            assert_eq!((t.u, t.exact), (u, true));
            assert!((t.p - scipy).abs() < 1e-12, "{x:?} {y:?}: {}", t.p);
        }
        // A lopsided law: 1 1 2 2 4 against 7 9 31 has U = 0 in 1 of 56 splits, while U = 15 is
        // out of reach (the 2 tie at the boundary caps it at 14.5), so p = 1/56; doubling the
        // smaller tail, as SciPy's default two-sided permutation_test of U does, would say 2/56.
        let t = mann_whitney(&[2.0, 1.0, 1.0, 4.0, 2.0], &[31.0, 9.0, 7.0]).unwrap();
        assert_eq!((t.u, t.exact), (0.0, true));
        assert!((t.p - 1.0 / 56.0).abs() < 1e-15);
        // All values equal says nothing.
        assert_eq!(mann_whitney(&[1.0; 4], &[1.0; 5]).unwrap().p, 1.0);
    }

    proptest! {
        /// Small integer-valued samples (many ties, uneven sizes) against listing every split.
        #[test]
        fn the_count_agrees_with_listing_every_split(
            x in prop::collection::vec(0u8..6, 1..7),
            y in prop::collection::vec(0u8..6, 1..9),
        ) {
            let (x, y): (Vec<f64>, Vec<f64>) =
                (x.into_iter().map(f64::from).collect(), y.into_iter().map(f64::from).collect());
            let (p, listed) = (mann_whitney(&x, &y).unwrap().p, p_by_listing(&x, &y));
            prop_assert!((p - listed).abs() < 1e-12, "{x:?} {y:?}: {p} against {listed}");
        }
    }

    #[test]
    fn the_normal_approximation_beyond_the_exact_count() {
        // 31 against 31 separated: U = 961, σ² = 961/12 · 63, z = (961 − 480.5 − 0.5) / σ.
        let x: Vec<f64> = (1..=31).map(f64::from).collect();
        let y: Vec<f64> = (32..=62).map(f64::from).collect();
        let t = mann_whitney(&y, &x).unwrap();
        let z = 480.0 / (961.0 / 12.0 * 63.0f64).sqrt();
        assert_eq!((t.u, t.exact), (961.0, false));
        assert!((t.p - libm::erfc(z / std::f64::consts::SQRT_2)).abs() < 1e-20);
        assert!(
            (t.p / 1.401_846_318_434_728_6e-11 - 1.0).abs() < 1e-9,
            "SciPy's: {}",
            t.p
        );
        // With ties (pairs of equal values): SciPy's method="asymptotic".
        let x: Vec<f64> = (0..31).map(|i| f64::from(i / 2)).collect();
        let y: Vec<f64> = (0..31).map(|i| f64::from(i / 2 + 3)).collect();
        let t = mann_whitney(&y, &x).unwrap();
        assert_eq!((t.u, t.exact), (648.0, false));
        assert!(
            (t.p - 0.018_525_203_720_491_497).abs() < 1e-12,
            "SciPy's: {}",
            t.p
        );
        assert!(mann_whitney(&[], &[1.0]).is_none());
        assert!(mann_whitney(&[f64::NAN], &[1.0]).is_none());
    }
}
