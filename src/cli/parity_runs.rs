//! `fragflow parity runs`: the paper code's training runs and fragflow's at the same settings,
//! compared in distribution over seeds (issue 36, item 3). Both sides are measured by one code
//! (study::batch_metrics, `fragflow metrics`): each run directory holds its batch_metrics.jsonl,
//! or a samples.jsonl it is computed from.
//!
//! Per method and horizon H (10, 200 and 400 by default: 10 compares the untrained networks'
//! first batches, whose spread over seeds is wide), each run that reached H gives one value of:
//! modes ≥ 0.875 and ≥ 0.9375 at H (cumulative), unique molecules at H, the mean of the batch
//! similarity over iterations H − 9 to H, and the means of the batch median reward and of the
//! mean fragments over the last 10 % (iterations 0.9 H + 1 to H). Each side's values, their IQM
//! [min, max], and the two-sided Mann–Whitney U test of one side against the other.
//!
//! The same code compares any two sets of runs laid out alike, `--names` saying what the sides
//! are: fragflow's runs at two settings (with and without the paper code's stale samples), or
//! two methods of one study (`--paper DIR --fragflow DIR --method decoupled-pcl=tb`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use fragflow::study::batch_metrics::{batch_metrics, read_batches, BatchMetrics};
use fragflow::study::mann_whitney::mann_whitney;
use fragflow::study::plots::curves;
use fragflow::study::report::{iqm, moving_average, quantile, Band};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The paper code's runs: a directory of `<method>-seed<k>/` (batch_metrics.jsonl or
    /// samples.jsonl), as bench/paper_code_runs.sh names them.
    #[arg(long)]
    paper: PathBuf,
    /// fragflow's runs, laid out the same (a study's output directory will do).
    #[arg(long)]
    fragflow: PathBuf,
    /// Which paper-code method is which fragflow method: PAPER=FRAGFLOW, by directory name prefix.
    #[arg(long = "method", value_parser = parse_pair, default_values = ["dpcl=decoupled-pcl", "tb=tb"])]
    methods: Vec<(String, String)>,
    /// The horizons compared, in iterations (at least 10 each).
    #[arg(long, value_delimiter = ',', default_value = "10,200,400")]
    at: Vec<usize>,
    /// Where runs.md (the tables), runs.json (every value) and the figures go.
    #[arg(long)]
    out: PathBuf,
    /// What the two sides are called in runs.md and the figures: FIRST,SECOND for --paper's and
    /// --fragflow's runs (runs.json keeps the keys `paper_code` and `fragflow` for them).
    #[arg(long, value_parser = parse_names, default_value = "paper code,fragflow")]
    names: (String, String),
}

fn parse_names(s: &str) -> Result<(String, String), String> {
    match s.split_once(',') {
        Some((a, b)) if !a.trim().is_empty() && !b.trim().is_empty() && !b.contains(',') => {
            Ok((a.trim().to_owned(), b.trim().to_owned()))
        }
        _ => Err(format!(
            "expected two names, FIRST,SECOND (e.g. \"pipeline_depth 0,pipeline_depth 16\"), got {s:?}"
        )),
    }
}

fn parse_pair(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((a, b)) if !a.is_empty() && !b.is_empty() => Ok((a.to_owned(), b.to_owned())),
        _ => Err(format!(
            "expected PAPER=FRAGFLOW (e.g. dpcl=decoupled-pcl), got {s:?}"
        )),
    }
}

/// One run: its seed and what was measured of each iteration.
struct Run {
    seed: u64,
    metrics: Vec<BatchMetrics>,
}

/// A compared quantity: its name in runs.json, its row label, and its value for a run at H (None:
/// the run did not reach H, or did not measure it).
struct Metric {
    key: &'static str,
    label: &'static str,
    at: fn(&[BatchMetrics], usize) -> Option<f64>,
}

const METRICS: [Metric; 6] = [
    Metric {
        key: "modes_0875",
        label: "modes ≥ 0.875 at H",
        at: |m, h| reached(m, h).map(|m| m[h - 1].modes_0875 as f64),
    },
    Metric {
        key: "modes_09375",
        label: "modes ≥ 0.9375 at H",
        at: |m, h| reached(m, h).map(|m| m[h - 1].modes_09375 as f64),
    },
    Metric {
        key: "unique_molecules",
        label: "unique molecules at H",
        at: |m, h| reached(m, h).map(|m| m[h - 1].unique_molecules as f64),
    },
    Metric {
        key: "batch_similarity",
        label: "batch similarity, H − 9 to H",
        at: |m, h| window_mean(m, h, 10, |b| b.batch_similarity),
    },
    Metric {
        key: "reward_median",
        label: "median reward, last 10 %",
        at: |m, h| window_mean(m, h, h.div_ceil(10), |b| Some(b.reward_median)),
    },
    Metric {
        key: "mean_frags",
        label: "fragments, last 10 %",
        at: |m, h| window_mean(m, h, h.div_ceil(10), |b| b.mean_frags),
    },
];

/// The first `h` iterations, when the run has them.
fn reached(metrics: &[BatchMetrics], h: usize) -> Option<&[BatchMetrics]> {
    (h >= 1 && metrics.len() >= h).then(|| &metrics[..h])
}

/// The mean of `value` over iterations h − window + 1 to h (those that have it; None if none).
fn window_mean(
    metrics: &[BatchMetrics],
    h: usize,
    window: usize,
    value: impl Fn(&BatchMetrics) -> Option<f64>,
) -> Option<f64> {
    let m = reached(metrics, h)?;
    let values: Vec<f64> = m[h.saturating_sub(window)..]
        .iter()
        .filter_map(value)
        .collect();
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// A curve drawn: its file name's key, its label, its trailing moving average (per-batch metrics
/// over 10 iterations, cumulative ones as they are) and its value of an iteration (NaN: none).
struct Curve {
    key: &'static str,
    label: &'static str,
    smooth: usize,
    value: fn(&BatchMetrics) -> f64,
}

const CURVES: [Curve; 4] = [
    Curve {
        key: "modes_0875",
        label: "modes ≥ 0.875",
        smooth: 1,
        value: |b| b.modes_0875 as f64,
    },
    Curve {
        key: "batch_similarity",
        label: "batch similarity (10-iteration mean)",
        smooth: 10,
        value: |b| b.batch_similarity.unwrap_or(f64::NAN),
    },
    Curve {
        key: "reward_median",
        label: "median reward (10-iteration mean)",
        smooth: 10,
        value: |b| b.reward_median,
    },
    Curve {
        key: "mean_frags",
        label: "fragments (10-iteration mean)",
        smooth: 10,
        value: |b| b.mean_frags.unwrap_or(f64::NAN),
    },
];

/// Per iteration, the IQM and quartiles over the runs that reached it, after each run's trailing
/// moving average over `smooth` iterations; iterations with no finite value are left out.
fn band(runs: &[Run], curve: &Curve) -> Band {
    let series: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| {
            let values: Vec<f64> = r.metrics.iter().map(curve.value).collect();
            moving_average(&values, curve.smooth)
        })
        .collect();
    let len = series.iter().map(Vec::len).max().unwrap_or(0);
    (0..len)
        .filter_map(|i| {
            let v: Vec<f64> = series
                .iter()
                .filter_map(|s| s.get(i).copied())
                .filter(|v| v.is_finite())
                .collect();
            (!v.is_empty()).then(|| {
                (
                    (i + 1) as f64,
                    iqm(&v),
                    quantile(&v, 0.25),
                    quantile(&v, 0.75),
                )
            })
        })
        .collect()
}

/// One side's values of a metric at a horizon, by seed.
#[derive(Debug, Serialize)]
struct Side {
    seeds: Vec<u64>,
    values: Vec<f64>,
}

impl Side {
    fn of(runs: &[Run], metric: &Metric, h: usize) -> Side {
        let (seeds, values) = runs
            .iter()
            .filter_map(|r| (metric.at)(&r.metrics, h).map(|v| (r.seed, v)))
            .unzip();
        Side { seeds, values }
    }

    /// `IQM [min, max] (n = k)`, or "no run reached H".
    fn summary(&self) -> String {
        if self.values.is_empty() {
            return "no run reached H".into();
        }
        let min = self.values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = self
            .values
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        format!(
            "{} [{}, {}] (n = {})",
            short(iqm(&self.values)),
            short(min),
            short(max),
            self.values.len()
        )
    }
}

/// A value in three significant figures' worth of decimals: counts as counts.
fn short(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// A method pair's figure file stem and title. Two methods of one directory (`--method
/// decoupled-pcl=tb`) are both named, in the files as in the title, so that two pairs of one
/// directory do not write the same files; one method on both sides goes by fragflow's name.
fn figure_names(one_directory: bool, paper: &str, fragflow: &str) -> (String, String) {
    if one_directory && paper != fragflow {
        (
            format!("{paper}-and-{fragflow}"),
            format!("{paper} and {fragflow}"),
        )
    } else {
        (fragflow.to_string(), fragflow.to_string())
    }
}

#[derive(Debug, Serialize)]
struct Comparison {
    method: String,
    metric: &'static str,
    at: usize,
    paper_code: Side,
    fragflow: Side,
    /// Mann–Whitney U of the paper code's values against fragflow's, and its two-sided p.
    u: Option<f64>,
    p: Option<f64>,
    exact: Option<bool>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.at.iter().all(|&h| h >= 10),
        "--at: every horizon must be at least 10 iterations (the similarity window)"
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (first, second) = (&args.names.0, &args.names.1);
    let mut md = format!(
        "# {first} and {second}: training runs in distribution\n\n\
         Made by `fragflow parity runs`; every value by `fragflow metrics`' code on both sides. \
         Per run that reached H: modes at H, unique molecules at H, the mean batch similarity \
         over iterations H − 9 to H, and the means of the batch median reward and of the mean \
         fragments over the last 10 % of H. IQM [min, max] over seeds; p: two-sided \
         Mann–Whitney U, the values of {first} against those of {second}: exact, over every \
         split of the pooled values (ties included), unless marked (normal).\n",
    );
    let mut all = Vec::new();
    for (paper_name, fragflow_name) in &args.methods {
        let paper = read_runs(&args.paper, paper_name)?;
        let ours = read_runs(&args.fragflow, fragflow_name)?;
        anyhow::ensure!(
            !paper.is_empty() && !ours.is_empty(),
            "no {paper_name}-seed<k> runs in {} or no {fragflow_name}-seed<k> runs in {}",
            args.paper.display(),
            args.fragflow.display()
        );
        let _ = write!(
            md,
            "\n## {paper_name} ({first}) and {fragflow_name} ({second})\n\n\
             {first}: {}; {second}: {}.\n\n\
             | metric | H | {first} | {second} | U | p |\n|---|---:|---|---|---:|---:|\n",
            lengths(&paper),
            lengths(&ours)
        );
        for &h in &args.at {
            for metric in &METRICS {
                let (a, b) = (Side::of(&paper, metric, h), Side::of(&ours, metric, h));
                let test = mann_whitney(&a.values, &b.values);
                let _ = writeln!(
                    md,
                    "| {} | {h} | {} | {} | {} | {} |",
                    metric.label,
                    a.summary(),
                    b.summary(),
                    test.map_or("".into(), |t| format!(
                        "{:.1} of {}",
                        t.u,
                        a.values.len() * b.values.len()
                    )),
                    test.map_or("".into(), |t| format!(
                        "{:.3}{}",
                        t.p,
                        if t.exact { "" } else { " (normal)" }
                    )),
                );
                all.push(Comparison {
                    method: fragflow_name.clone(),
                    metric: metric.key,
                    at: h,
                    paper_code: a,
                    fragflow: b,
                    u: test.map(|t| t.u),
                    p: test.map(|t| t.p),
                    exact: test.map(|t| t.exact),
                });
            }
        }
        md.push_str("\nFigures (IQM over the runs that reached each iteration, interquartile range shaded):");
        let (stem, title) = figure_names(args.paper == args.fragflow, paper_name, fragflow_name);
        for curve in &CURVES {
            let file = format!("{stem}-{}.png", curve.key);
            let names = [
                format!("{first} ({})", lengths(&paper)),
                format!("{second} ({})", lengths(&ours)),
            ];
            let groups = [
                (names[0].as_str(), band(&paper, curve)),
                (names[1].as_str(), band(&ours, curve)),
            ];
            curves(
                &args.out.join(&file),
                &format!("{title}: {}", curve.label),
                "iteration",
                curve.label,
                &groups,
            )?;
            let _ = write!(md, " [{}]({file})", curve.key);
        }
        md.push('\n');
    }
    let write = |name: &str, bytes: &[u8]| {
        let path = args.out.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))
    };
    write("runs.md", md.as_bytes())?;
    write("runs.json", &serde_json::to_vec_pretty(&all)?)?;
    print!("{md}");
    Ok(())
}

/// `k seeds, to a-b iterations` (or `to a` when all ended at a; `1 seed`).
fn lengths(runs: &[Run]) -> String {
    let min = runs.iter().map(|r| r.metrics.len()).min().unwrap_or(0);
    let max = runs.iter().map(|r| r.metrics.len()).max().unwrap_or(0);
    let span = if min == max {
        format!("{max}")
    } else {
        format!("{min}-{max}")
    };
    let seeds = if runs.len() == 1 { "seed" } else { "seeds" };
    format!("{} {seeds}, to {span} iterations", runs.len())
}

/// The runs `<method>-seed<k>` under `dir`, by seed: each one's batch_metrics.jsonl, else its
/// samples.jsonl measured now.
fn read_runs(dir: &Path, method: &str) -> anyhow::Result<Vec<Run>> {
    let mut runs = BTreeMap::new();
    let prefix = format!("{method}-seed");
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let path = entry?.path();
        let Some(seed) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix(&prefix))
            .and_then(|s| s.parse::<u64>().ok())
        else {
            continue;
        };
        if !path.is_dir() {
            continue;
        }
        runs.insert(seed, read_run(&path)?);
    }
    Ok(runs
        .into_iter()
        .map(|(seed, metrics)| Run { seed, metrics })
        .collect())
}

fn read_run(dir: &Path) -> anyhow::Result<Vec<BatchMetrics>> {
    let measured = dir.join("batch_metrics.jsonl");
    if measured.is_file() {
        let text = std::fs::read_to_string(&measured)
            .with_context(|| format!("reading {}", measured.display()))?;
        return text
            .lines()
            .enumerate()
            .map(|(i, line)| {
                serde_json::from_str(line)
                    .with_context(|| format!("{} line {}", measured.display(), i + 1))
            })
            .collect();
    }
    let samples = dir.join("samples.jsonl");
    let text = std::fs::read_to_string(&samples).with_context(|| {
        format!(
            "reading {} (a run directory needs batch_metrics.jsonl or samples.jsonl)",
            samples.display()
        )
    })?;
    let batches = read_batches(&text).with_context(|| format!("{}", samples.display()))?;
    batch_metrics(&batches).with_context(|| format!("{}", samples.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(step: usize, modes: usize, similarity: Option<f64>, median: f64) -> BatchMetrics {
        BatchMetrics {
            step,
            molecules: 64,
            modes_0875: modes,
            modes_09375: modes / 2,
            batch_similarity: similarity,
            reward_median: median,
            reward_mean: median,
            mean_frags: Some(step as f64),
            unique_molecules: 64 * step,
        }
    }

    /// Each metric's window, on a run of 20 iterations whose step i has median i / 100.
    #[test]
    fn metrics_at_a_horizon() {
        let run: Vec<BatchMetrics> = (1..=20)
            .map(|i| batch(i, i / 4, (i != 12).then_some(i as f64), i as f64 / 100.0))
            .collect();
        let at = |key: &str, h: usize| {
            let m = METRICS.iter().find(|m| m.key == key).unwrap();
            (m.at)(&run, h)
        };
        assert_eq!(at("modes_0875", 20), Some(5.0));
        assert_eq!(at("modes_09375", 19), Some(2.0));
        assert_eq!(at("unique_molecules", 10), Some(640.0));
        assert_eq!(at("modes_0875", 21), None);
        // Iterations 11 to 20 without 12 (no similarity there).
        assert_eq!(at("batch_similarity", 20), Some(143.0 / 9.0));
        // The last 10 % of 20: iterations 19 and 20.
        assert!((at("reward_median", 20).unwrap() - 0.195).abs() < 1e-12);
        assert_eq!(at("mean_frags", 20), Some(19.5));
        assert_eq!(at("mean_frags", 10), Some(10.0));
    }

    /// Two methods of one directory name their figures after both; one method, after fragflow's.
    #[test]
    fn figures_of_two_methods_name_both() {
        assert_eq!(
            figure_names(true, "decoupled-pcl", "tb"),
            ("decoupled-pcl-and-tb".into(), "decoupled-pcl and tb".into())
        );
        assert_eq!(figure_names(true, "tb", "tb"), ("tb".into(), "tb".into()));
        assert_eq!(
            figure_names(false, "dpcl", "decoupled-pcl"),
            ("decoupled-pcl".into(), "decoupled-pcl".into())
        );
    }

    /// The band goes as far as the longest run, over the runs that reached each iteration.
    #[test]
    fn band_over_the_runs_that_reached_an_iteration() {
        let runs = [
            Run {
                seed: 1,
                metrics: (1..=3).map(|i| batch(i, i, None, 0.1)).collect(),
            },
            Run {
                seed: 2,
                metrics: (1..=2).map(|i| batch(i, 10 * i, None, 0.3)).collect(),
            },
        ];
        let curve = |key: &str| CURVES.iter().find(|c| c.key == key).unwrap();
        let b = band(&runs, curve("modes_0875"));
        assert_eq!(b.len(), 3);
        assert_eq!(b[0], (1.0, 5.5, 3.25, 7.75));
        assert_eq!(b[2], (3.0, 3.0, 3.0, 3.0));
        assert!(band(&runs, curve("batch_similarity")).is_empty());
        assert_eq!(
            parse_pair("dpcl=decoupled-pcl"),
            Ok(("dpcl".into(), "decoupled-pcl".into()))
        );
        assert!(parse_pair("dpcl").is_err());
        assert_eq!(
            parse_names("depth 0, depth 16"),
            Ok(("depth 0".into(), "depth 16".into()))
        );
        assert!(parse_names("depth 0").is_err());
        assert!(parse_names("a,b,c").is_err());
        assert!(parse_names(",b").is_err());
    }
}
