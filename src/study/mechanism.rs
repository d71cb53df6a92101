//! The mechanism in a study's report (runs that logged `train::Mechanism`): per group, where the
//! sampler goes (ln |A(s)| of the states it visits and of those where it takes each kind of
//! action), when it stops and how its entropy grows with ln |A(s)|, late in training.

use std::fmt::Write as _;

use super::report::{iqm, mean, spread, Group, RunData};
use super::Report;
use crate::train::Mechanism;

/// The share of a run's last iterations that its late numbers average over.
const TAIL: f64 = 0.25;

impl Report {
    /// Whether every run logged the mechanism metrics at every step.
    pub fn has_mechanism(&self) -> bool {
        !self.runs.is_empty()
            && self
                .runs
                .iter()
                .all(|r| r.metrics.iter().all(|m| m.mechanism.is_some()))
    }

    /// Per group, the last quarter's mean of each scalar mechanism metric: IQM across seeds
    /// [min, max].
    pub fn mechanism_table(&self) -> String {
        let mut md = String::from(
            "## Mechanism, last 25% of training (IQM across seeds [min, max])\n\n\
             Mean ln |A(s)| over the states the sampler visits, and over the states where it took \
             Stop, AddNode and SetEdgeAttr; the sampling policy's entropy H (nats) and H / ln |A(s)| \
             (1: uniform).\n\n\
             | method | ln \\|A(s)\\| visited | at Stop | at AddNode | at SetEdgeAttr | H | H / ln \\|A(s)\\| |\n\
             |---|---|---|---|---|---|---|\n",
        );
        let metrics: [fn(&Mechanism) -> Option<f64>; 6] = [
            |m| m.ln_actions,
            |m| m.ln_actions_stop,
            |m| m.ln_actions_add_node,
            |m| m.ln_actions_set_edge,
            |m| m.entropy,
            |m| m.entropy_ratio,
        ];
        for g in self.groups() {
            let _ = write!(md, "| {} |", g.name);
            for metric in metrics {
                let per_run: Vec<f64> = g.runs.iter().map(|r| late_mean(r, metric)).collect();
                let _ = write!(md, " {} |", spread(&per_run, 3));
            }
            md.push('\n');
        }
        md
    }
}

/// A run's mean of `metric` over its last quarter of iterations (steps where it is null left out;
/// NaN when it is null throughout).
pub fn late_mean(run: &RunData, metric: impl Fn(&Mechanism) -> Option<f64>) -> f64 {
    let from = run.metrics.len() - ((run.metrics.len() as f64 * TAIL).ceil() as usize);
    let v: Vec<f64> = run.metrics[from..]
        .iter()
        .filter_map(|m| m.mechanism.as_ref().and_then(&metric))
        .collect();
    if v.is_empty() {
        f64::NAN
    } else {
        mean(&v)
    }
}

/// A group's late profile of a per-index metric (π(Stop) per tree size, entropy per ln |A(s)|
/// bin): per index, the IQM across seeds of each run's last-quarter mean, as (index + `first`,
/// value) points; indices no run visited late are left out.
pub fn late_profile(
    group: &Group,
    first: usize,
    metric: impl Fn(&Mechanism) -> &[Option<f64>],
) -> Vec<(f64, f64)> {
    let len = group
        .runs
        .iter()
        .flat_map(|r| r.metrics.iter())
        .filter_map(|m| m.mechanism.as_ref().map(|m| metric(m).len()))
        .max()
        .unwrap_or(0);
    (0..len)
        .filter_map(|i| {
            let per_run: Vec<f64> = group
                .runs
                .iter()
                .map(|r| late_mean(r, |m| metric(m).get(i).copied().flatten()))
                .filter(|v| !v.is_nan())
                .collect();
            (!per_run.is_empty()).then(|| ((i + first) as f64, iqm(&per_run)))
        })
        .collect()
}
