//! The hypergrid experiment against the spec's reference tables (toy-and-hypergrid.md §6).

use fragflow::tabular::hypergrid::{decoupled_temperature, solve, Solver, MAX_ITERATIONS};

fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-3 * want
}

#[test]
fn gamma_1_table() {
    let sql = [6.7333, 11.2501, 17.6233, 29.1864, 117.185];
    let decoupled = [
        6.1962, 9.1525, 12.1304, 15.1162, 18.1060, 21.0982, 24.0919, 27.0867,
    ];
    for n in 2..=8 {
        let r = solve(n, 0.4, 1.0, Solver::Reduced);
        match sql.get(n - 2) {
            Some(&want) => {
                assert!(
                    r.converged && close(r.expected_length, want),
                    "SQL n={n}: {r:?} vs {want}"
                );
            }
            None => {
                assert!(
                    !r.converged && r.iterations == MAX_ITERATIONS,
                    "SQL n={n} must hit the cap: {r:?}"
                );
                assert!(
                    r.expected_length > 0.9 * MAX_ITERATIONS as f64,
                    "SQL n={n}: {r:?}"
                );
            }
        }
        let d = solve(n, decoupled_temperature(0.4, n), 1.0, Solver::Reduced);
        assert!(
            d.converged && close(d.expected_length, decoupled[n - 2]),
            "decoupled n={n}: {d:?}"
        );
    }
    let iterations: Vec<usize> = (2..=6)
        .map(|n| solve(n, 0.4, 1.0, Solver::Reduced).iterations)
        .collect();
    // The reference's counts come from float32 arithmetic, where rounding decides the last steps
    // before the 1e-6 threshold (slowest near divergence, n = 6); ours are f64.
    for (got, want) in iterations.iter().zip([24, 40, 66, 131, 1189]) {
        assert!(
            got.abs_diff(want) as f64 <= 0.1 * want as f64,
            "iterations {iterations:?}"
        );
    }
}

#[test]
fn gamma_099_table() {
    let sql = [6.8119, 11.5803, 18.7637, 33.6487, 371.118];
    let decoupled = [6.2240, 9.1890, 12.1769, 15.1736, 18.1755, 21.1808];
    for n in 2..=7 {
        let r = solve(n, 0.4, 0.99, Solver::Reduced);
        match sql.get(n - 2) {
            Some(&want) => assert!(close(r.expected_length, want), "SQL n={n}: {r:?} vs {want}"),
            None => assert!(
                r.expected_length > 0.9 * MAX_ITERATIONS as f64,
                "SQL n={n}: {r:?}"
            ),
        }
        let d = solve(n, decoupled_temperature(0.4, n), 0.99, Solver::Reduced);
        assert!(
            close(d.expected_length, decoupled[n - 2]),
            "decoupled n={n}: {d:?}"
        );
    }
}
