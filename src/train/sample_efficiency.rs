//! Sample efficiency over oracle calls, as the PMO benchmark measures it (Gao et al. 2022, "Sample
//! efficiency matters"; `top_auc` of their code): a run's calls are its distinct valid molecules,
//! in the order first scored, each with its reward. After every `FREQ_LOG` calls the mean reward of
//! the best k so far is a point of the top-k curve (from 0 at no call); the area under that curve,
//! by trapezoids, up to the last call, is extended flat at the last top-k mean to the budget when
//! the run stopped short of it, and divided by the budget:
//!
//!   AUC_k = (Σ_j FREQ_LOG · (m_j + m_{j−1}) / 2 + (n − c) · (m_n + m_c) / 2 + (B − n) · m_n) / B
//!
//! with m_j the top-k mean after j · FREQ_LOG calls, n the calls, c the last multiple of FREQ_LOG
//! below n, and B the budget (`max_oracle_calls`; the calls themselves for a run without one). With
//! fewer than k calls the mean is over those there are.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use serde::Serialize;

/// PMO's logging interval: a point of the curve every this many calls.
pub const FREQ_LOG: usize = 100;

/// The k of the top-k curves.
pub const TOP_K: [usize; 3] = [1, 10, 100];

/// The three AUCs of a run so far, as if it ended now.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Auc {
    pub auc_top1: f64,
    pub auc_top10: f64,
    pub auc_top100: f64,
}

/// One top-k curve, built call by call.
#[derive(Debug, Clone)]
struct Curve {
    k: usize,
    /// The best k rewards so far (a min-heap on their bits: rewards are non-negative and finite).
    best: BinaryHeap<Reverse<u64>>,
    best_sum: f64,
    /// The area up to the last point, and the curve's value there.
    area: f64,
    last: f64,
}

impl Curve {
    fn new(k: usize) -> Self {
        Curve {
            k,
            best: BinaryHeap::new(),
            best_sum: 0.0,
            area: 0.0,
            last: 0.0,
        }
    }

    fn offer(&mut self, reward: f64) {
        let bits = reward.max(0.0).to_bits();
        if self.best.len() < self.k {
            self.best.push(Reverse(bits));
            self.best_sum += f64::from_bits(bits);
        } else if let Some(&Reverse(low)) = self.best.peek() {
            if bits > low {
                self.best.pop();
                self.best.push(Reverse(bits));
                self.best_sum += f64::from_bits(bits) - f64::from_bits(low);
            }
        }
    }

    fn mean(&self) -> f64 {
        self.best_sum / self.best.len().max(1) as f64
    }
}

/// The top-1, top-10 and top-100 curves of a run's calls.
#[derive(Debug, Clone)]
pub struct SampleEfficiency {
    calls: usize,
    curves: [Curve; 3],
}

impl Default for SampleEfficiency {
    fn default() -> Self {
        SampleEfficiency {
            calls: 0,
            curves: TOP_K.map(Curve::new),
        }
    }
}

impl SampleEfficiency {
    /// A new call (a distinct molecule, first scored now) and its reward.
    pub fn call(&mut self, reward: f64) {
        self.calls += 1;
        for curve in &mut self.curves {
            curve.offer(reward);
            if self.calls.is_multiple_of(FREQ_LOG) {
                let now = curve.mean();
                curve.area += FREQ_LOG as f64 * (now + curve.last) / 2.0;
                curve.last = now;
            }
        }
    }

    pub fn calls(&self) -> usize {
        self.calls
    }

    /// The AUCs as if the run ended now, over `budget` calls (None: over the calls made); None
    /// before the first call.
    pub fn auc(&self, budget: Option<usize>) -> Option<Auc> {
        if self.calls == 0 {
            return None;
        }
        let n = self.calls;
        let budget = budget.unwrap_or(n).max(n) as f64;
        let since = (n % FREQ_LOG) as f64;
        let [a1, a10, a100] = self.curves.each_ref().map(|c| {
            let now = c.mean();
            (c.area + since * (now + c.last) / 2.0 + (budget - n as f64) * now) / budget
        });
        Some(Auc {
            auc_top1: a1,
            auc_top10: a10,
            auc_top100: a100,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve_of(rewards: &[f64]) -> SampleEfficiency {
        let mut s = SampleEfficiency::default();
        for &r in rewards {
            s.call(r);
        }
        s
    }

    /// 250 calls of rewards r_i = i / 250 (i = 1..250), by hand: top-1 after 100, 200 calls is
    /// 0.4, 0.8 and at 250 it is 1; the trapezoids 100 · 0.4 / 2 + 100 · 1.2 / 2 + 50 · 1.8 / 2 =
    /// 20 + 60 + 45 = 125, over 250 calls 0.5, over a budget of 500 (125 + 250 · 1) / 500 = 0.75.
    /// Top-10 after 100 calls: the mean of 91..100 over 250 = 95.5 / 250; after 200, 195.5 / 250;
    /// at 250, 245.5 / 250.
    #[test]
    fn a_hand_computed_example() {
        let rewards: Vec<f64> = (1..=250).map(|i| i as f64 / 250.0).collect();
        let s = curve_of(&rewards);
        let own = s.auc(None).unwrap();
        assert!((own.auc_top1 - 0.5).abs() < 1e-12, "{own:?}");
        let budget = s.auc(Some(500)).unwrap();
        assert!((budget.auc_top1 - 0.75).abs() < 1e-12, "{budget:?}");
        let (m1, m2, m3) = (95.5 / 250.0, 195.5 / 250.0, 245.5 / 250.0);
        let top10 = (100.0 * m1 / 2.0 + 100.0 * (m1 + m2) / 2.0 + 50.0 * (m2 + m3) / 2.0) / 250.0;
        assert!((own.auc_top10 - top10).abs() < 1e-12, "{own:?} {top10}");
        // Top-100 after 100 calls: the mean of all of them, 50.5 / 250.
        let (t1, t2, t3) = (50.5 / 250.0, 150.5 / 250.0, 200.5 / 250.0);
        let top100 = (100.0 * t1 / 2.0 + 100.0 * (t1 + t2) / 2.0 + 50.0 * (t2 + t3) / 2.0) / 250.0;
        assert!((own.auc_top100 - top100).abs() < 1e-12);
    }

    /// Exactly at a multiple of FREQ_LOG, the last point is that multiple's (no empty segment), and
    /// fewer calls than k average over those there are.
    #[test]
    fn edges() {
        assert_eq!(SampleEfficiency::default().auc(None), None);
        let s = curve_of(&vec![0.5; 200]);
        let a = s.auc(None).unwrap();
        // 100 · 0.5 / 2 + 100 · 0.5 = 75, over 200.
        assert!((a.auc_top100 - 0.375).abs() < 1e-12);
        let s = curve_of(&[0.2, 0.4]);
        let a = s.auc(None).unwrap();
        // 2 · (m + 0) / 2 / 2 with m the mean of what there is.
        assert!((a.auc_top1 - 0.2).abs() < 1e-12);
        assert!((a.auc_top10 - 0.15).abs() < 1e-12);
    }
}
