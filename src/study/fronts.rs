//! The report's objective space, for studies whose runs have objectives of their own: each group's
//! Pareto front of its molecules' component values and that front's hypervolume (crate::reward),
//! per seed and for the seeds together, and per method over its groups (e.g. one group per weight
//! vector of a study whose `objective` is a grid axis).

use std::fmt::Write as _;

use super::mann_whitney::report_line;
use super::report::{spread, Report, RunData};
use crate::reward::{hypervolume, pareto_front};

/// A group name without its objective axis (`pcl-objective2` → `pcl`): the method it belongs to.
fn method_of(group: &str) -> String {
    group
        .split('-')
        .filter(|part| {
            !(part.len() > "objective".len()
                && part.starts_with("objective")
                && part["objective".len()..]
                    .bytes()
                    .all(|b| b.is_ascii_digit()))
        })
        .collect::<Vec<_>>()
        .join("-")
}

/// The Pareto front of several runs' fronts together.
fn union_front(runs: &[&RunData]) -> Vec<Vec<f64>> {
    let points: Vec<Vec<f64>> = runs.iter().flat_map(|r| r.summary.front_points()).collect();
    pareto_front(&points)
        .into_iter()
        .map(|i| points[i].clone())
        .collect()
}

/// A method's front over all its groups and seeds: its name, its components' names, the points.
pub struct MethodFront {
    pub method: String,
    pub components: Vec<String>,
    /// How many of the study's groups it gathers.
    pub groups: usize,
    pub points: Vec<Vec<f64>>,
    /// Each of its runs' own hypervolume (the values a test between methods compares).
    pub run_volumes: Vec<f64>,
}

impl Report {
    /// Each method's front (the study's groups without their objective axis), over the runs whose
    /// components are those of the method's first run with a front.
    pub fn method_fronts(&self) -> Vec<MethodFront> {
        let mut methods: Vec<(String, Vec<&RunData>)> = Vec::new();
        for r in self.runs.iter().filter(|r| !r.summary.front.is_empty()) {
            let method = method_of(&r.run.group);
            match methods.iter_mut().find(|(m, _)| *m == method) {
                Some((_, runs)) => runs.push(r),
                None => methods.push((method, vec![r])),
            }
        }
        methods
            .into_iter()
            .map(|(method, runs)| {
                let components = runs[0].summary.components.clone();
                let same: Vec<&RunData> = runs
                    .into_iter()
                    .filter(|r| r.summary.components == components)
                    .collect();
                let mut groups: Vec<&str> = same.iter().map(|r| r.run.group.as_str()).collect();
                groups.sort_unstable();
                groups.dedup();
                MethodFront {
                    method,
                    components,
                    groups: groups.len(),
                    points: union_front(&same),
                    run_volumes: same
                        .iter()
                        .map(|r| hypervolume(&r.summary.front_points()))
                        .collect(),
                }
            })
            .collect()
    }

    /// Whether any run has a front (an objective of its own).
    pub fn has_fronts(&self) -> bool {
        self.runs.iter().any(|r| !r.summary.front.is_empty())
    }

    /// The objective-space tables: per group, the front's size and hypervolume per seed (IQM
    /// [min, max]) and of the seeds' fronts together; per method, of its groups together. Runs
    /// compare only within one set of components: a run whose components differ from its group's
    /// first is left out of the unions.
    pub fn fronts_table(&self) -> String {
        let mut md = String::from(
            "## Objective space (Pareto fronts of the components' values)\n\n\
             A run's front: the distinct molecules it sampled that no other of its molecules beats \
             on every component's value. Hypervolume: the volume of objective space between the \
             origin and the front (all components maximised). Per seed: IQM across seeds \
             [min, max]; together: the front of the seeds' fronts.\n\n\
             | method | components | front size per seed | hypervolume per seed | front size together \
             | hypervolume together |\n|---|---|---|---|---|---|\n",
        );
        for g in self.groups() {
            let Some(first) = g.runs.iter().find(|r| !r.summary.front.is_empty()) else {
                continue;
            };
            let same: Vec<&RunData> = g
                .runs
                .iter()
                .copied()
                .filter(|r| r.summary.components == first.summary.components)
                .collect();
            let sizes: Vec<f64> = same.iter().map(|r| r.summary.front.len() as f64).collect();
            let volumes: Vec<f64> = same
                .iter()
                .map(|r| hypervolume(&r.summary.front_points()))
                .collect();
            let together = union_front(&same);
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {:.4} |",
                g.name,
                first.summary.components.join(", "),
                spread(&sizes, 0),
                spread(&volumes, 4),
                together.len(),
                hypervolume(&together),
            );
        }
        let methods = self.method_fronts();
        if methods.len() < self.groups().len() {
            md.push_str(
                "\nPer method, over all its groups (e.g. its weight vectors) and seeds: the front \
                 of all its runs' fronts, and each run's own hypervolume (IQM [min, max]).\n\n\
                 | method | groups | runs | front size | hypervolume | hypervolume per run |\n\
                 |---|---|---|---|---|---|\n",
            );
            for m in &methods {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.4} | {} |",
                    m.method,
                    m.groups,
                    m.run_volumes.len(),
                    m.points.len(),
                    hypervolume(&m.points),
                    spread(&m.run_volumes, 4),
                );
            }
            let mut tests = String::new();
            for (k, a) in methods.iter().enumerate() {
                for b in methods[k + 1..]
                    .iter()
                    .filter(|b| b.components == a.components)
                {
                    if let Some(line) =
                        report_line((&a.method, &a.run_volumes), (&b.method, &b.run_volumes))
                    {
                        let _ = writeln!(tests, "{line}");
                    }
                }
            }
            if !tests.is_empty() {
                md.push_str(
                    "\nWhether one method's runs reach a larger hypervolume than the other's \
                     (Mann–Whitney U on the per-run hypervolumes, every weight vector and seed \
                     pooled):\n\n",
                );
                md.push_str(&tests);
            }
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_group_belongs_to_the_method_without_its_objective_axis() {
        assert_eq!(method_of("pcl-objective2"), "pcl");
        assert_eq!(method_of("tb-alpha1-objective10"), "tb-alpha1");
        assert_eq!(method_of("objectives-tb"), "objectives-tb");
        assert_eq!(method_of("tb"), "tb");
    }
}
