//! `fragflow report`: a study directory's report.md and figures, from its runs' own files.

use std::path::{Path, PathBuf};

use anyhow::Context;
use fragflow::study::{plots, report::band, Report, RunSummary, StudyRecord};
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
    let path = out.join("report.md");
    std::fs::write(&path, report.markdown(&figures))
        .with_context(|| format!("writing {}", path.display()))?;
    println!("{}", report.group_table());
    eprintln!("wrote {} and {} figures", path.display(), figures.len());
    Ok(())
}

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
