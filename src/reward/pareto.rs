//! Several objectives at once: which molecules no other beats on every component (the Pareto
//! front, all components maximised), and how much of objective space the front covers (its
//! hypervolume above the origin, the multi-objective literature's measure of a front).

/// The indices of the non-dominated points of `points` (each a vector of the same length), in
/// input order. `a` dominates `b` when a ≥ b in every coordinate and a > b in one; of equal points
/// the first is kept. Points with a NaN coordinate are never on the front.
pub fn pareto_front(points: &[Vec<f64>]) -> Vec<usize> {
    let dominates = |a: &[f64], b: &[f64]| {
        a.iter().zip(b).all(|(x, y)| x >= y) && a.iter().zip(b).any(|(x, y)| x > y)
    };
    (0..points.len())
        .filter(|&i| {
            let p = &points[i];
            !p.iter().any(|x| x.is_nan())
                && !points
                    .iter()
                    .enumerate()
                    .any(|(j, q)| dominates(q, p) || (j < i && q == p))
        })
        .collect()
}

/// The hypervolume of `points` above the origin: the volume of ∪_i [0, p_i] (each coordinate
/// clamped at 0 below), exactly, by slicing along the last coordinate: between consecutive values
/// of it, the slab's volume is its thickness times the (d − 1)-dimensional hypervolume of the
/// points that reach through it. O(n^d) for n points in d dimensions: fronts of hundreds of points
/// in up to four or five dimensions.
pub fn hypervolume(points: &[Vec<f64>]) -> f64 {
    let clamped: Vec<Vec<f64>> = points
        .iter()
        .filter(|p| !p.iter().any(|x| x.is_nan()))
        .map(|p| p.iter().map(|x| x.max(0.0)).collect())
        .collect();
    let front: Vec<Vec<f64>> = pareto_front(&clamped)
        .into_iter()
        .map(|i| clamped[i].clone())
        .collect();
    slice_volume(front)
}

fn slice_volume(mut points: Vec<Vec<f64>>) -> f64 {
    let Some(d) = points.first().map(Vec::len) else {
        return 0.0;
    };
    if d == 0 {
        return 0.0;
    }
    if d == 1 {
        return points.iter().map(|p| p[0]).fold(0.0, f64::max);
    }
    // Highest last coordinate first: the slab [next, this] is covered by every point seen so far.
    points.sort_by(|a, b| b[d - 1].total_cmp(&a[d - 1]));
    let mut volume = 0.0;
    for k in 0..points.len() {
        let top = points[k][d - 1];
        let bottom = points.get(k + 1).map_or(0.0, |p| p[d - 1]);
        if top > bottom {
            let projected: Vec<Vec<f64>> =
                points[..=k].iter().map(|p| p[..d - 1].to_vec()).collect();
            let projected: Vec<Vec<f64>> = pareto_front(&projected)
                .into_iter()
                .map(|i| projected[i].clone())
                .collect();
            volume += (top - bottom) * slice_volume(projected);
        }
    }
    volume
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The same volume by inclusion-exclusion: Σ over non-empty subsets S of (−1)^(|S|+1) times the
    /// volume of the box their coordinate-wise minimum spans. Exponential, and independent of the
    /// slicing.
    fn by_inclusion_exclusion(points: &[Vec<f64>]) -> f64 {
        let n = points.len();
        let d = points.first().map_or(0, Vec::len);
        let mut total = 0.0;
        for mask in 1u32..(1 << n) {
            let members: Vec<&Vec<f64>> = (0..n)
                .filter(|i| mask >> i & 1 == 1)
                .map(|i| &points[i])
                .collect();
            let corner: f64 = (0..d)
                .map(|k| {
                    members
                        .iter()
                        .map(|p| p[k].max(0.0))
                        .fold(f64::INFINITY, f64::min)
                })
                .product();
            let sign = if members.len() % 2 == 1 { 1.0 } else { -1.0 };
            total += sign * corner;
        }
        total
    }

    #[test]
    fn fronts_keep_what_nothing_beats() {
        let points = vec![
            vec![0.8, 0.2],
            vec![0.2, 0.8],
            vec![0.5, 0.5],
            vec![0.4, 0.4],
            vec![0.5, 0.5],
            vec![0.8, 0.1],
            vec![f64::NAN, 1.0],
        ];
        assert_eq!(pareto_front(&points), [0, 1, 2]);
    }

    #[test]
    fn hypervolumes_by_hand() {
        // A staircase: 0.8·0.2 + 0.5·0.3 + 0.2·0.3.
        let two = vec![vec![0.8, 0.2], vec![0.2, 0.8], vec![0.5, 0.5]];
        assert!((hypervolume(&two) - 0.37).abs() < 1e-12);
        // Two boxes in 3-D: 0.5·0.5·0.5 + 1·0.2·0.2 − their overlap 0.5·0.2·0.2.
        let three = vec![vec![0.5, 0.5, 0.5], vec![1.0, 0.2, 0.2]];
        assert!((hypervolume(&three) - (0.125 + 0.04 - 0.02)).abs() < 1e-12);
        assert_eq!(hypervolume(&[]), 0.0);
        assert_eq!(hypervolume(&[vec![0.3, -1.0]]), 0.0);
    }

    proptest! {
        #[test]
        fn slicing_agrees_with_inclusion_exclusion(
            points in prop::collection::vec(prop::collection::vec(0.0f64..1.0, 4), 1..8)
        ) {
            let exact = by_inclusion_exclusion(&points);
            prop_assert!((hypervolume(&points) - exact).abs() < 1e-9, "{} vs {exact}", hypervolume(&points));
        }
    }
}
