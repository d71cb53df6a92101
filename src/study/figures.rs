//! The report's figures and report.md, written into a directory: what `fragflow report` writes
//! for a study directory and what the service's study download holds.

use std::path::Path;

use super::mechanism::late_profile;
use super::plots::{self, PlotError};
use super::report::{band, band_against, MetricsRow, XAxis};
use super::Report;
use crate::train::Mechanism;

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("writing {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// The figures: file, caption.
const FIGURES: [(&str, &str); 4] = [
    (
        "median_reward.png",
        "Median reward of the batch against trajectories sampled",
    ),
    (
        "modes_0875.png",
        "Modes with reward ≥ 0.875 against trajectories sampled",
    ),
    (
        "modes_09375.png",
        "Modes with reward ≥ 0.9375 against trajectories sampled",
    ),
    (
        "fragments.png",
        "Number of fragments per molecule in the last quarter of training",
    ),
];

/// The figure of studies whose runs logged the batch similarity (older committed studies did not).
const SIMILARITY_FIGURE: (&str, &str) = (
    "batch_similarity.png",
    "Mean pairwise Tanimoto similarity of a batch's molecules against trajectories sampled",
);

/// The figure of studies whose runs logged PMO's AUC.
const AUC_FIGURE: (&str, &str) = (
    "auc_top10.png",
    "PMO's AUC of the top-10 mean reward against oracle calls (distinct molecules)",
);

/// The objective-space figures of studies whose runs have objectives of their own: each method's
/// front on two components at a time.
const FRONT_FIGURES: [(&str, &str); 2] = [
    (
        "fronts_1.png",
        "Each method's Pareto front (over all its components) seen on the first two",
    ),
    (
        "fronts_2.png",
        "Each method's Pareto front (over all its components) seen on the next two",
    ),
];

/// Writes the figures and report.md into `out` (which must exist); the figures' files and
/// captions, in the report's order.
pub fn write_report(
    report: &Report,
    out: &Path,
) -> Result<Vec<(&'static str, &'static str)>, FiguresError> {
    let groups = report.groups();
    let curve = |file: &str, title: &str, y: &str, value: fn(&MetricsRow) -> f64, smooth: usize| {
        let bands: Vec<(&str, _)> = groups
            .iter()
            .map(|g| (g.name, band(g, value, smooth)))
            .collect();
        plots::curves(&out.join(file), title, "trajectories sampled", y, &bands)
    };
    curve(
        FIGURES[0].0,
        "Median reward per batch (IQM across seeds, IQR shaded)",
        "median reward (10-iteration mean)",
        |m| m.reward_median,
        10,
    )?;
    curve(
        FIGURES[1].0,
        "Modes found, reward ≥ 0.875 (Tanimoto < 0.7)",
        "modes",
        |m| m.modes_0875 as f64,
        1,
    )?;
    curve(
        FIGURES[2].0,
        "Modes found, reward ≥ 0.9375 (Tanimoto < 0.7)",
        "modes",
        |m| m.modes as f64,
        1,
    )?;
    let fractions: Vec<(&str, Vec<f64>)> = groups
        .iter()
        .map(|g| {
            let mut counts = [0usize; crate::env::MAX_FRAGS + 1];
            for r in &g.runs {
                for (k, c) in r.summary.frag_counts_last_quarter.iter().enumerate() {
                    counts[k] += c;
                }
            }
            let n = counts.iter().sum::<usize>().max(1) as f64;
            (g.name, counts.iter().map(|&c| c as f64 / n).collect())
        })
        .collect();
    plots::fragment_counts(
        &out.join(FIGURES[3].0),
        "Fragments per molecule, last quarter of training (all seeds)",
        &fractions,
    )?;
    let mut figures = FIGURES.to_vec();
    if report.has_batch_similarity() {
        curve(
            SIMILARITY_FIGURE.0,
            "Similarity within a batch (mean pairwise Tanimoto)",
            "mean pairwise Tanimoto (10-iteration mean)",
            |m| m.batch_similarity.unwrap_or(f64::NAN),
            10,
        )?;
        figures.push(SIMILARITY_FIGURE);
    }
    if report.efficiency_table().is_some() {
        let bands: Vec<(&str, _)> = groups
            .iter()
            .map(|g| {
                let auc = |m: &MetricsRow| m.auc_top10.unwrap_or(f64::NAN);
                (g.name, band_against(g, auc, XAxis::Calls, 1))
            })
            .collect();
        plots::curves(
            &out.join(AUC_FIGURE.0),
            "Sample efficiency: AUC top-10 so far (IQM across seeds, IQR shaded)",
            "oracle calls (distinct molecules, mean across seeds)",
            "AUC top-10",
            &bands,
        )?;
        figures.push(AUC_FIGURE);
    }
    if report.has_mechanism() {
        mechanism_figures(out, report, &mut figures)?;
    }
    if report.has_fronts() {
        front_figures(out, report, &mut figures)?;
    }
    let path = out.join("report.md");
    std::fs::write(&path, report.markdown(&figures)).map_err(|source| FiguresError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(figures)
}

/// Each method's front projected on components (1, 2) and, with three or more, (3, 4) or (2, 3).
fn front_figures(
    out: &Path,
    report: &Report,
    figures: &mut Vec<(&'static str, &'static str)>,
) -> Result<(), PlotError> {
    let methods = report.method_fronts();
    let Some(components) = methods.first().map(|m| m.components.clone()) else {
        return Ok(());
    };
    let mut pairs = vec![(0, 1)];
    match components.len() {
        0 | 1 => return Ok(()),
        2 => {}
        3 => pairs.push((1, 2)),
        _ => pairs.push((2, 3)),
    }
    for (figure, (a, b)) in FRONT_FIGURES.iter().zip(pairs) {
        let groups: Vec<(&str, Vec<(f64, f64)>)> = methods
            .iter()
            .filter(|m| m.components == components)
            .map(|m| {
                let points = m.points.iter().map(|p| (p[a], p[b])).collect();
                (m.method.as_str(), points)
            })
            .collect();
        let title = format!(
            "Pareto front of each method: {} and {} (values)",
            components[a], components[b]
        );
        plots::scatter(
            &out.join(figure.0),
            &title,
            (&components[a], &components[b]),
            &groups,
        )?;
        figures.push(*figure);
    }
    Ok(())
}

/// The mechanism's figures (runs that logged it): ln |A(s)| of visited states and where the policy
/// stops, over training; π(Stop) per tree size and entropy per ln |A(s)| late in training.
fn mechanism_figures(
    out: &Path,
    report: &Report,
    figures: &mut Vec<(&'static str, &'static str)>,
) -> Result<(), PlotError> {
    let groups = report.groups();
    let curve = |file: &str, title: &str, y: &str, metric: fn(&Mechanism) -> Option<f64>| {
        let bands: Vec<(&str, _)> = groups
            .iter()
            .map(|g| {
                let value =
                    |m: &MetricsRow| m.mechanism.as_ref().and_then(metric).unwrap_or(f64::NAN);
                (g.name, band(g, value, 10))
            })
            .collect();
        plots::curves(&out.join(file), title, "trajectories sampled", y, &bands)
    };
    curve(
        MECHANISM_FIGURES[0].0,
        "Mean ln |A(s)| of the states the sampler visits",
        "ln |A(s)| (10-iteration mean)",
        |m| m.ln_actions,
    )?;
    curve(
        MECHANISM_FIGURES[1].0,
        "Mean ln |A(s)| of the states where the sampler adds a fragment",
        "ln |A(s)| (10-iteration mean)",
        |m| m.ln_actions_add_node,
    )?;
    curve(
        MECHANISM_FIGURES[2].0,
        "Entropy of the sampling policy relative to ln |A(s)|",
        "H / ln |A(s)| (10-iteration mean)",
        |m| m.entropy_ratio,
    )?;
    let profile =
        |file: &str, title: &str, axes, first, metric: fn(&Mechanism) -> &[Option<f64>]| {
            let lines: Vec<(&str, Vec<(f64, f64)>)> = groups
                .iter()
                .map(|g| (g.name, late_profile(g, first, metric)))
                .collect();
            plots::profiles(&out.join(file), title, axes, &lines)
        };
    profile(
        MECHANISM_FIGURES[3].0,
        "π(Stop | s) by tree size where stopping is a choice, last 25% (IQM across seeds)",
        ("fragments in the tree", "mean π(Stop | s)"),
        1,
        |m| &m.stop_prob_by_size,
    )?;
    profile(
        MECHANISM_FIGURES[4].0,
        "Entropy of the sampling policy by ln |A(s)|, last 25% (IQM across seeds)",
        ("ln |A(s)|, bin [k, k + 1)", "mean H(π(·|s)) (nats)"),
        0,
        |m| &m.entropy_by_ln_actions,
    )?;
    figures.extend(MECHANISM_FIGURES);
    Ok(())
}

/// The figures of `mechanism_figures`: file, caption.
const MECHANISM_FIGURES: [(&str, &str); 5] = [
    (
        "ln_actions.png",
        "Mean ln |A(s)| of the states the sampler visits, against trajectories sampled",
    ),
    (
        "ln_actions_add_node.png",
        "Mean ln |A(s)| of the states where the sampler adds a fragment",
    ),
    (
        "entropy_ratio.png",
        "Entropy of the sampling policy relative to ln |A(s)| (1: uniform)",
    ),
    (
        "stop_probability.png",
        "π(Stop | s) by tree size where stopping is a choice, last quarter of training",
    ),
    (
        "entropy_by_ln_actions.png",
        "Entropy of the sampling policy by ln |A(s)|, last quarter of training",
    ),
];
