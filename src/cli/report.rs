//! `fragflow report`: a study directory's report.md and figures, from its runs' own files.

use std::path::{Path, PathBuf};

use anyhow::Context;
use fragflow::study::mechanism::late_profile;
use fragflow::study::report::{band, MetricsRow};
use fragflow::study::{plots, Report, RunSummary, StudyRecord};
use fragflow::train::Mechanism;
use fragflow::train::RunDir;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The study directory (the --out of `fragflow study`, or committed results).
    dir: PathBuf,
    /// Where to write report.md and the PNGs (default: the study directory). Another directory
    /// also receives each run's summary (config.toml, metrics.jsonl, modes.jsonl, summary.json)
    /// and study.json: what `fragflow report` needs to regenerate the report, without samples.
    #[arg(long)]
    out: Option<PathBuf>,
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

pub fn run(args: Args) -> anyhow::Result<()> {
    let report = Report::load(&args.dir)
        .with_context(|| format!("reading the study in {}", args.dir.display()))?;
    let out = args.out.clone().unwrap_or_else(|| args.dir.clone());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if out != args.dir {
        copy_summaries(&args.dir, &out, &report)?;
    }
    let groups = report.groups();
    let curve = |file: &str,
                 title: &str,
                 y: &str,
                 value: fn(&fragflow::study::report::MetricsRow) -> f64,
                 smooth: usize| {
        let bands: Vec<(&str, _)> = groups
            .iter()
            .map(|g| (g.name, band(g, value, smooth)))
            .collect();
        plots::curves(&out.join(file), title, y, &bands)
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
            let mut counts = [0usize; fragflow::env::MAX_FRAGS + 1];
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
    if report.has_mechanism() {
        mechanism_figures(&out, &report, &mut figures)?;
    }
    let path = out.join("report.md");
    std::fs::write(&path, report.markdown(&figures))
        .with_context(|| format!("writing {}", path.display()))?;
    println!("{}", report.group_table());
    eprintln!("wrote {} and {} figures", path.display(), figures.len());
    Ok(())
}

/// The mechanism's figures (runs that logged it): ln |A(s)| of visited states and where the policy
/// stops, over training; π(Stop) per tree size and entropy per ln |A(s)| late in training.
fn mechanism_figures(
    out: &Path,
    report: &Report,
    figures: &mut Vec<(&'static str, &'static str)>,
) -> anyhow::Result<()> {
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
        plots::curves(&out.join(file), title, y, &bands)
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

/// Copies what regenerates the report into `out`: study.json and, per run, its small files.
fn copy_summaries(dir: &Path, out: &Path, report: &Report) -> anyhow::Result<()> {
    let copy = |from: PathBuf, to: PathBuf| {
        std::fs::copy(&from, &to)
            .with_context(|| format!("copying {} to {}", from.display(), to.display()))
    };
    copy(dir.join(StudyRecord::FILE), out.join(StudyRecord::FILE))?;
    for data in &report.runs {
        let (from, to) = (dir.join(&data.run.name), out.join(&data.run.name));
        std::fs::create_dir_all(&to).with_context(|| format!("creating {}", to.display()))?;
        for file in [RunDir::CONFIG, RunDir::METRICS, RunSummary::FILE] {
            copy(from.join(file), to.join(file))?;
        }
        if from.join(RunDir::MODES).is_file() {
            copy(from.join(RunDir::MODES), to.join(RunDir::MODES))?;
        }
    }
    Ok(())
}
