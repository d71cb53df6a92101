//! The paper's hypergrid ("escape grid") experiment exactly as the reference computes it
//! (toy-and-hypergrid.md §6): states {0..3}^n, 2n actions (increment or decrement one coordinate,
//! clipped, so a move off the grid is a self-loop), reward −1 per step, the all-3 corner absorbing with
//! Q(goal, ·) forced to 0 while its predecessors still see V(goal) = t ln(2n) (the reference's quirk).
//! Soft value iteration from Q = 0 stops when ‖Q_{k+1} − Q_k‖_F < 1e-6 or after 10,000 iterations;
//! the expected time to exit is policy evaluation of softmax(Q / t) with the same rule.
//!
//! The solvers run in f64. The reference runs in float32, where the last iterations before the 1e-6
//! threshold are decided by rounding: its iteration counts (24, 40, 66, 131, 1189 for SQL at γ = 1,
//! n = 2..6) and ours (24, 40, 67, 134, 1284) differ slightly, while the expected lengths agree to
//! better than 1e-4 relative.
//!
//! Two solvers give the same numbers: `Dense` over all 4^n states (parallel over states), and
//! `Reduced`, which uses the grid's symmetry under permuting coordinates: values depend only on how
//! many coordinates hold each value, (c0, c1, c2, c3) with Σ c = n — C(n + 3, 3) classes (220 for
//! n = 9) — and the 2n actions of a state fall into 8 kinds (increment or decrement a coordinate of
//! value v) with multiplicity c_v. The Frobenius norms weigh each class by its number of states,
//! n! / (c0! c1! c2! c3!), and each kind by its multiplicity, so both stop at the same iteration.

use rayon::prelude::*;

/// Grid width (coordinate values 0..WIDTH).
pub const WIDTH: usize = 4;
/// The stopping rule of the reference.
pub const TOLERANCE: f64 = 1e-6;
pub const MAX_ITERATIONS: usize = 10_000;

/// Which solver to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    Dense,
    Reduced,
}

/// One solved configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct HypergridResult {
    pub n: usize,
    pub temperature: f64,
    /// E_{a ~ π(·|start)} L(start, a).
    pub expected_length: f64,
    /// Soft value iteration's iterations, and whether it met the tolerance before the cap.
    pub iterations: usize,
    pub converged: bool,
    /// Whether policy evaluation met the tolerance before the cap.
    pub evaluation_converged: bool,
}

/// SQL's temperature 0.4 and decoupled SQL's 0.4 / ln(2n) (|A(s)| = 2n everywhere).
pub fn decoupled_temperature(tau: f64, n: usize) -> f64 {
    tau / ((2 * n) as f64).ln()
}

/// Solves dimension `n` at temperature `t` and discount `gamma`.
pub fn solve(n: usize, t: f64, gamma: f64, solver: Solver) -> HypergridResult {
    let problem = match solver {
        Solver::Dense => Problem::dense(n),
        Solver::Reduced => Problem::reduced(n),
    };
    problem.solve(t, gamma)
}

/// A hypergrid as rows (states or classes) of weighted action kinds.
struct Problem {
    n: usize,
    /// For each row, its action kinds: (next row, multiplicity).
    kinds: Vec<Vec<(usize, f64)>>,
    /// Number of grid states each row stands for (the Frobenius weight).
    weight: Vec<f64>,
    start: usize,
    goal: usize,
}

impl Problem {
    fn dense(n: usize) -> Self {
        let states = WIDTH.pow(n as u32);
        let kinds = (0..states)
            .into_par_iter()
            .map(|s| {
                let mut out = Vec::with_capacity(2 * n);
                for (delta, clip) in [(1i64, WIDTH - 1), (-1, 0)] {
                    for i in 0..n {
                        let place = WIDTH.pow(i as u32);
                        let c = (s / place) % WIDTH;
                        let next = if c == clip {
                            s
                        } else {
                            (s as i64 + delta * place as i64) as usize
                        };
                        out.push((next, 1.0));
                    }
                }
                out
            })
            .collect();
        Problem {
            n,
            kinds,
            weight: vec![1.0; states],
            start: 0,
            goal: states - 1,
        }
    }

    fn reduced(n: usize) -> Self {
        let mut classes = Vec::new();
        for c0 in 0..=n {
            for c1 in 0..=n - c0 {
                for c2 in 0..=n - c0 - c1 {
                    classes.push([c0, c1, c2, n - c0 - c1 - c2]);
                }
            }
        }
        let index = |c: &[usize; 4]| {
            classes
                .iter()
                .position(|x| x == c)
                .expect("every class is listed")
        };
        let kinds = classes
            .iter()
            .map(|c| {
                let mut out = Vec::with_capacity(8);
                for (delta, clip) in [(1i64, WIDTH - 1), (-1, 0)] {
                    for v in 0..WIDTH {
                        if c[v] == 0 {
                            continue;
                        }
                        let next = if v == clip {
                            *c
                        } else {
                            let mut m = *c;
                            m[v] -= 1;
                            m[(v as i64 + delta) as usize] += 1;
                            m
                        };
                        out.push((index(&next), c[v] as f64));
                    }
                }
                out
            })
            .collect();
        let weight = classes.iter().map(|c| multinomial(n, c)).collect();
        Problem {
            n,
            kinds,
            weight,
            start: index(&[n, 0, 0, 0]),
            goal: index(&[0, 0, 0, n]),
        }
    }

    fn solve(&self, t: f64, gamma: f64) -> HypergridResult {
        let (q, iterations, converged) = self.value_iteration(t, gamma);
        let policy: Vec<Vec<f64>> = q
            .par_iter()
            .zip(&self.kinds)
            .map(|(row, k)| softmax(row, k, t))
            .collect();
        let (l, _, evaluation_converged) = self.evaluate(&policy);
        let expected_length = policy[self.start]
            .iter()
            .zip(&l[self.start])
            .zip(&self.kinds[self.start])
            .map(|((p, l), (_, m))| m * p * l)
            .sum();
        HypergridResult {
            n: self.n,
            temperature: t,
            expected_length,
            iterations,
            converged,
            evaluation_converged,
        }
    }

    /// Soft value iteration Q_{k+1}(s, a) = −1 + γ t ln Σ_a' exp(Q_k(s', a') / t); returns the last Q,
    /// its iterations and whether it converged.
    fn value_iteration(&self, t: f64, gamma: f64) -> (Vec<Vec<f64>>, usize, bool) {
        self.iterate(-1.0, gamma, |s, q| soft_value(q, &self.kinds[s], t))
    }

    /// Policy evaluation of the expected number of steps to the goal,
    /// L_{k+1}(s, a) = 1 + Σ_a' π(a'|s') L_k(s', a').
    fn evaluate(&self, policy: &[Vec<f64>]) -> (Vec<Vec<f64>>, usize, bool) {
        self.iterate(1.0, 1.0, |s, l| {
            l.iter()
                .zip(&policy[s])
                .zip(&self.kinds[s])
                .map(|((l, p), (_, m))| m * p * l)
                .sum()
        })
    }

    /// The fixed-point iteration both share: T_{k+1}(s, a) = c + f · x_k(next(s, a)) with
    /// x_k(s) = `summary`(s, T_k(s, ·)), the goal row held at 0, from T = 0 until
    /// ‖T_{k+1} − T_k‖_F < 1e-6 or the iteration cap.
    fn iterate(
        &self,
        c: f64,
        f: f64,
        summary: impl Fn(usize, &[f64]) -> f64 + Sync,
    ) -> (Vec<Vec<f64>>, usize, bool) {
        let mut table: Vec<Vec<f64>> = self.kinds.iter().map(|k| vec![0.0; k.len()]).collect();
        for iteration in 1..=MAX_ITERATIONS {
            let x: Vec<f64> = table
                .par_iter()
                .enumerate()
                .map(|(s, row)| summary(s, row))
                .collect();
            let next: Vec<Vec<f64>> = self
                .kinds
                .par_iter()
                .enumerate()
                .map(|(s, k)| {
                    if s == self.goal {
                        vec![0.0; k.len()]
                    } else {
                        k.iter().map(|&(to, _)| c + f * x[to]).collect()
                    }
                })
                .collect();
            let change = self.distance(&next, &table);
            table = next;
            if change < TOLERANCE {
                return (table, iteration, true);
            }
        }
        (table, MAX_ITERATIONS, false)
    }

    /// ‖a − b‖_F over the full grid table.
    fn distance(&self, a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
        a.par_iter()
            .zip(b)
            .zip(&self.kinds)
            .zip(&self.weight)
            .map(|(((a, b), k), w)| {
                w * a
                    .iter()
                    .zip(b)
                    .zip(k)
                    .map(|((a, b), (_, m))| m * (a - b) * (a - b))
                    .sum::<f64>()
            })
            .sum::<f64>()
            .sqrt()
    }
}

/// t ln Σ_kinds m exp(Q / t), with the maximum taken out.
fn soft_value(q: &[f64], kinds: &[(usize, f64)], t: f64) -> f64 {
    let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = q
        .iter()
        .zip(kinds)
        .map(|(q, (_, w))| w * ((q - m) / t).exp())
        .sum();
    m + t * sum.ln()
}

/// π(a) = exp(Q(a) / t) / Σ_kinds m exp(Q / t): the probability of each single action of a kind.
fn softmax(q: &[f64], kinds: &[(usize, f64)], t: f64) -> Vec<f64> {
    let m = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = q.iter().map(|q| ((q - m) / t).exp()).collect();
    let z: f64 = e.iter().zip(kinds).map(|(e, (_, w))| w * e).sum();
    e.into_iter().map(|e| e / z).collect()
}

/// n! / (c0! c1! c2! c3!), the number of grid states in a class.
fn multinomial(n: usize, c: &[usize; 4]) -> f64 {
    let ln_fact = |k: usize| (1..=k).map(|i| (i as f64).ln()).sum::<f64>();
    (ln_fact(n) - c.iter().map(|&k| ln_fact(k)).sum::<f64>())
        .exp()
        .round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_and_reduced_agree() {
        for n in 1..=5 {
            for t in [0.4, decoupled_temperature(0.4, n)] {
                for gamma in [1.0, 0.99] {
                    let d = solve(n, t, gamma, Solver::Dense);
                    let r = solve(n, t, gamma, Solver::Reduced);
                    assert!(
                        (d.expected_length - r.expected_length).abs() < 1e-9 * d.expected_length,
                        "{d:?} {r:?}"
                    );
                    assert!(d.iterations.abs_diff(r.iterations) <= 1, "{d:?} {r:?}");
                    assert_eq!(d.converged, r.converged);
                }
            }
        }
    }

    #[test]
    fn class_counts() {
        assert_eq!(Problem::reduced(9).kinds.len(), 220);
        let p = Problem::reduced(4);
        assert_eq!(p.weight.iter().sum::<f64>(), 256.0);
    }
}
