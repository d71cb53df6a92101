//! The study report: each run's metrics and summary, aggregated per group across seeds.
//!
//! Across seeds the report shows the interquartile mean (IQM: the mean of the values left after
//! dropping ⌊n/4⌋ from each end, as `scipy.stats.trim_mean(x, 0.25)` and rliable) with the
//! interquartile range (25th to 75th percentile, linear interpolation), the paper's presentation.
//! With fewer than four seeds the IQM is the plain mean.

use std::fmt::Write as _;
use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::mann_whitney::report_line;
use super::{RunStatus, StudyRecord, StudyRun};
use crate::run_dir::{RunDir, RunDirError};
use crate::train::RunSummary;
use crate::train::{Mechanism, TrainConfig};

/// Why a study directory cannot be reported.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{0} has no study.json: is it the --out directory of `fragflow study`?")]
    NotAStudy(PathBuf),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
}

pub(super) fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> StudyError + '_ {
    move |source| StudyError::Io {
        path: path.to_owned(),
        source,
    }
}

/// The fields of a `metrics.jsonl` line the report reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    pub step: usize,
    pub trajectories: usize,
    pub reward_median: f64,
    pub mean_frags: f64,
    pub unique_molecules: usize,
    pub modes: usize,
    pub modes_0875: usize,
    /// Absent from runs made before the metric existed (the committed alpha-sweep and paper-sEH
    /// studies): the report then leaves its table and figure out instead of showing zeros.
    #[serde(default)]
    pub batch_similarity: Option<f64>,
    pub sample_s: f64,
    pub reward_s: f64,
    pub learn_s: f64,
    /// What the dashboard also plots; optional so that any metrics line reads (log Z is null in
    /// a batch without one).
    #[serde(default)]
    pub loss: Option<f64>,
    #[serde(default)]
    pub log_z: Option<f64>,
    #[serde(default)]
    pub reward_mean: Option<f64>,
    #[serde(default)]
    pub reward_max: Option<f64>,
    #[serde(default)]
    pub modes_1: Option<usize>,
    /// PMO's AUCs over the oracle calls so far (train::sample_efficiency); absent from runs made
    /// before they existed.
    #[serde(default)]
    pub auc_top1: Option<f64>,
    #[serde(default)]
    pub auc_top10: Option<f64>,
    #[serde(default)]
    pub auc_top100: Option<f64>,
    /// The mechanism metrics; None in runs made before they existed (their report leaves the
    /// mechanism's figures and table out).
    #[serde(flatten)]
    pub mechanism: Option<Mechanism>,
}

/// One run's data.
#[derive(Debug, Clone)]
pub struct RunData {
    pub run: StudyRun,
    pub config: TrainConfig,
    pub metrics: Vec<MetricsRow>,
    pub summary: RunSummary,
}

impl RunData {
    /// Seconds spent in iterations (sampling, scoring, learning), summed over every invocation
    /// that trained this run: its wall time without process start-up and checkpoints.
    pub fn train_seconds(&self) -> f64 {
        self.metrics
            .iter()
            .map(|m| m.sample_s + m.reward_s + m.learn_s)
            .sum()
    }

    pub fn trajectories(&self) -> usize {
        self.metrics.last().map_or(0, |m| m.trajectories)
    }

    /// The mean of the batch medians over the last tenth of the steps (at least one): the final
    /// median reward, less noisy than one batch's.
    pub fn final_median_reward(&self) -> f64 {
        let k = (self.metrics.len() / 10).max(1).min(self.metrics.len());
        let tail = &self.metrics[self.metrics.len() - k..];
        tail.iter().map(|m| m.reward_median).sum::<f64>() / k.max(1) as f64
    }

    /// The mean batch similarity over the last tenth of the steps (the batches that have one), or
    /// None when the run has no such metric.
    pub fn final_batch_similarity(&self) -> Option<f64> {
        let k = (self.metrics.len() / 10).max(1).min(self.metrics.len());
        let tail: Vec<f64> = self.metrics[self.metrics.len() - k..]
            .iter()
            .filter_map(|m| m.batch_similarity)
            .collect();
        (!tail.is_empty()).then(|| mean(&tail))
    }
}

/// The runs of one group (the same configuration, several seeds).
#[derive(Debug, Clone)]
pub struct Group<'a> {
    pub name: &'a str,
    pub runs: Vec<&'a RunData>,
}

/// A curve across seeds: x, IQM, 25th and 75th percentile.
pub type Band = Vec<(f64, f64, f64, f64)>;

/// A group's final numbers: per column, one value per seed (in the group's run order) and their
/// IQM and range.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct GroupFinals {
    pub method: String,
    pub seeds: usize,
    /// The fewest steps any seed has.
    pub steps: usize,
    /// Modes ≥ 0.875 and at the runs' own threshold (0.9375 unless set), at the last step.
    pub modes_0875: Column,
    pub modes: Column,
    /// The mean batch median over the last tenth of the steps.
    pub median_reward: Column,
    /// Mean reward of the 10 and 100 best distinct molecules.
    pub top10_mean: Column,
    pub top100_mean: Column,
    /// Mean fragments per molecule over the last quarter of the steps.
    pub fragments: Column,
    pub unique_molecules: Column,
    /// Seconds in iterations (sampling, scoring, learning).
    pub train_seconds: Column,
    pub trajectories_per_s: Column,
    /// PMO's AUC of the top-1, top-10 and top-100 mean reward over the oracle calls, at the last
    /// step (each run over its own budget, or its calls without one); null when a run lacks them.
    pub auc_top1: Option<Column>,
    pub auc_top10: Option<Column>,
    pub auc_top100: Option<Column>,
}

/// One column of a group's final numbers across its seeds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Column {
    /// Per seed.
    pub values: Vec<f64>,
    /// The interquartile mean (the mean with fewer than four seeds).
    pub iqm: f64,
    pub min: f64,
    pub max: f64,
}

impl Column {
    pub fn new(values: Vec<f64>) -> Column {
        Column {
            iqm: iqm(&values),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            values,
        }
    }
}

/// What a curve is drawn against.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Deserialize,
    serde::Serialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum XAxis {
    /// Trajectories sampled so far (the first seed's count; seeds of a group share a batch size).
    #[default]
    Trajectories,
    /// Training iterations.
    Step,
    /// Seconds in iterations so far (sampling, scoring, learning), the mean across seeds.
    Seconds,
    /// Oracle calls so far: the distinct valid molecules scored (`unique_molecules`), the mean
    /// across seeds; PMO's x axis.
    Calls,
}

impl XAxis {
    /// The x of each of `metrics`' rows.
    pub fn values(self, metrics: &[MetricsRow]) -> Vec<f64> {
        match self {
            XAxis::Trajectories => metrics.iter().map(|m| m.trajectories as f64).collect(),
            XAxis::Step => metrics.iter().map(|m| m.step as f64).collect(),
            XAxis::Calls => metrics.iter().map(|m| m.unique_molecules as f64).collect(),
            XAxis::Seconds => metrics
                .iter()
                .scan(0.0, |t, m| {
                    *t += m.sample_s + m.reward_s + m.learn_s;
                    Some(*t)
                })
                .collect(),
        }
    }
}

/// A loaded study directory.
#[derive(Debug, Clone)]
pub struct Report {
    pub record: StudyRecord,
    pub runs: Vec<RunData>,
}

impl Report {
    /// Reads `dir/study.json` and every run in it that has metrics. A run's summary comes from its
    /// `samples.jsonl` when that is there (and is then written to `summary.json`), else from
    /// `summary.json`: so committed results without samples give the same report.
    pub fn load(dir: &Path) -> Result<Report, StudyError> {
        let record = StudyRecord::read(dir)
            .map_err(io_error(&dir.join(StudyRecord::FILE)))?
            .ok_or_else(|| StudyError::NotAStudy(dir.to_owned()))?;
        let mut runs = Vec::new();
        for run in &record.runs {
            let run_dir = RunDir::new(dir.join(&run.name));
            let metrics_path = run_dir.file(RunDir::METRICS);
            if !metrics_path.is_file() {
                continue;
            }
            let config = run_dir.read_config()?;
            let metrics = read_metrics(&metrics_path)?;
            let samples = run_dir.file(RunDir::SAMPLES);
            let run_dir = run_dir.path();
            let summary = if samples.is_file() {
                let summary = RunSummary::from_samples(&samples).map_err(io_error(&samples))?;
                summary.write(run_dir).map_err(io_error(run_dir))?;
                summary
            } else {
                RunSummary::read(run_dir).map_err(io_error(&run_dir.join(RunSummary::FILE)))?
            };
            runs.push(RunData {
                run: run.clone(),
                config,
                metrics,
                summary,
            });
        }
        Ok(Report { record, runs })
    }

    /// Writes what [`Report::load`] reads back into `dir`: study.json, and per run with a step its
    /// config.toml, metrics.jsonl (the fields the report reads) and summary.json. What a report
    /// made elsewhere (the service's, of runs that workers trained) brings along, so that
    /// `fragflow report` regenerates it.
    pub fn write_data(&self, dir: &Path) -> Result<(), StudyError> {
        self.record
            .write(dir)
            .map_err(io_error(&dir.join(StudyRecord::FILE)))?;
        for data in &self.runs {
            let run_dir = dir.join(&data.run.name);
            std::fs::create_dir_all(&run_dir).map_err(io_error(&run_dir))?;
            let config = run_dir.join(RunDir::CONFIG);
            std::fs::write(&config, data.config.to_toml()).map_err(io_error(&config))?;
            let mut lines = String::new();
            for row in &data.metrics {
                let line = serde_json::to_string(row).map_err(|e| StudyError::Invalid {
                    path: run_dir.join(RunDir::METRICS),
                    message: e.to_string(),
                })?;
                lines.push_str(&line);
                lines.push('\n');
            }
            let metrics = run_dir.join(RunDir::METRICS);
            std::fs::write(&metrics, lines).map_err(io_error(&metrics))?;
            data.summary.write(&run_dir).map_err(io_error(&run_dir))?;
        }
        Ok(())
    }

    /// The groups, in the study's order.
    pub fn groups(&self) -> Vec<Group<'_>> {
        let mut groups: Vec<Group> = Vec::new();
        for data in &self.runs {
            match groups.iter_mut().find(|g| g.name == data.run.group) {
                Some(g) => g.runs.push(data),
                None => groups.push(Group {
                    name: &data.run.group,
                    runs: vec![data],
                }),
            }
        }
        groups
    }

    /// The markdown report: provenance, the figures, the final table per group and per run.
    pub fn markdown(&self, figures: &[(&str, &str)]) -> String {
        let r = &self.record;
        let mut md = String::new();
        let _ = writeln!(md, "# Study `{}`\n", r.name);
        let longest_run = self
            .runs
            .iter()
            .map(RunData::train_seconds)
            .fold(0.0, f64::max);
        let _ = writeln!(md, "{}", wall_time_line(r, longest_run));
        for i in &r.invocations {
            let _ = writeln!(
                md,
                "  - `{}` at commit `{}` on {}: {}",
                i.command,
                i.commit,
                i.machine,
                format_duration(i.elapsed_s)
            );
        }
        let finished = r
            .runs
            .iter()
            .filter(|run| run.status == RunStatus::Finished)
            .count();
        let _ = writeln!(md, "- runs finished: {finished} of {}\n", r.runs.len());
        // The thresholds are flat rewards; only under the sEH task are they the proxy's 7 and 7.5.
        let thresholds = if self.has_fronts() {
            "reward ≥ 0.875 and ≥ 0.9375 (rewards of the runs' own objectives)"
        } else {
            "reward ≥ 0.875 (raw proxy 7) and ≥ 0.9375 (raw 7.5)"
        };
        let _ = writeln!(
            md,
            "Curves are the interquartile mean across seeds with the interquartile range shaded \
             (the mean when there are fewer than four seeds); the median reward is the batch \
             median smoothed over 10 iterations. Modes: distinct molecules (RDKit fingerprint \
             Tanimoto < 0.7 to every earlier mode) with {thresholds}, in sampling order.\n"
        );
        for (file, caption) in figures {
            let _ = writeln!(md, "![{caption}]({file})\n");
        }
        md.push_str(&self.group_table());
        md.push('\n');
        if let Some(table) = self.efficiency_table() {
            md.push_str(&table);
            md.push('\n');
        }
        if self.has_batch_similarity() {
            md.push_str(&self.similarity_table());
            md.push('\n');
        }
        if self.has_mechanism() {
            md.push_str(&self.mechanism_table());
            md.push('\n');
        }
        if self.has_fronts() {
            md.push_str(&self.fronts_table());
            md.push('\n');
        }
        md.push_str(&self.run_table());
        md.push('\n');
        md.push_str(&self.top_molecules());
        md
    }

    /// Final numbers per group, each column with every seed's value (the table shows their IQM
    /// and range): what `fragflow report` prints and what the dashboard shows.
    pub fn group_finals(&self) -> Vec<GroupFinals> {
        self.groups()
            .iter()
            .map(|g| {
                let col = |f: &dyn Fn(&RunData) -> f64| {
                    Column::new(g.runs.iter().map(|r| f(r)).collect())
                };
                let auc = |f: fn(&MetricsRow) -> Option<f64>| {
                    let values: Option<Vec<f64>> = g
                        .runs
                        .iter()
                        .map(|r| r.metrics.last().and_then(f))
                        .collect();
                    values.map(Column::new)
                };
                GroupFinals {
                    method: g.name.to_owned(),
                    seeds: g.runs.len(),
                    steps: g.runs.iter().map(|r| r.metrics.len()).min().unwrap_or(0),
                    modes_0875: col(&|r| last(r, |m| m.modes_0875 as f64)),
                    modes: col(&|r| last(r, |m| m.modes as f64)),
                    median_reward: col(&|r| r.final_median_reward()),
                    top10_mean: col(&|r| r.summary.top10_mean),
                    top100_mean: col(&|r| r.summary.top100_mean),
                    fragments: col(&|r| r.summary.mean_frags_last_quarter()),
                    unique_molecules: col(&|r| last(r, |m| m.unique_molecules as f64)),
                    train_seconds: col(&|r| r.train_seconds()),
                    trajectories_per_s: col(&|r| {
                        r.trajectories() as f64 / r.train_seconds().max(1e-9)
                    }),
                    auc_top1: auc(|m| m.auc_top1),
                    auc_top10: auc(|m| m.auc_top10),
                    auc_top100: auc(|m| m.auc_top100),
                }
            })
            .collect()
    }

    /// Final numbers per group: IQM across seeds, and the seeds' range when there are several.
    pub fn group_table(&self) -> String {
        let mut md = String::from(
            "## Final numbers per method (IQM across seeds [min, max])\n\n\
             | method | seeds | steps | modes ≥ 0.875 | modes ≥ 0.9375 | median reward (last 10%) \
             | top-10 mean | top-100 mean | fragments (last 25%) | unique molecules | wall time per run \
             | trajectories/s |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for g in self.group_finals() {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                g.method,
                g.seeds,
                g.steps,
                spread(&g.modes_0875.values, 0),
                spread(&g.modes.values, 0),
                spread(&g.median_reward.values, 3),
                spread(&g.top10_mean.values, 3),
                spread(&g.top100_mean.values, 3),
                spread(&g.fragments.values, 2),
                spread(&g.unique_molecules.values, 0),
                format_duration(mean(&g.train_seconds.values)),
                spread(&g.trajectories_per_s.values, 1),
            );
        }
        md
    }

    /// Sample efficiency per group, when every run logged it: oracle calls and PMO's AUCs at the
    /// last step (IQM across seeds [min, max]).
    pub fn efficiency_table(&self) -> Option<String> {
        let finals = self.group_finals();
        if finals.is_empty() || finals.iter().any(|g| g.auc_top10.is_none()) {
            return None;
        }
        let mut md = String::from(
            "## Sample efficiency (PMO: AUC of the top-k mean reward over the oracle calls, IQM \
             across seeds [min, max])\n\n\
             Each run's curve over its distinct valid molecules in the order first scored, a point \
             every 100 calls, extended flat to its `max_oracle_calls` when it stopped short, over \
             that budget (over its calls without one).\n\n\
             | method | oracle calls | AUC top-1 | AUC top-10 | AUC top-100 |\n|---|---|---|---|---|\n",
        );
        let mut tests = String::new();
        for (k, a) in finals.iter().enumerate() {
            for b in &finals[k + 1..] {
                let (Some(x), Some(y)) = (&a.auc_top10, &b.auc_top10) else {
                    continue;
                };
                if let Some(line) = report_line((&a.method, &x.values), (&b.method, &y.values)) {
                    let _ = writeln!(tests, "{line}");
                }
            }
        }
        for g in finals {
            let cell =
                |c: &Option<Column>| c.as_ref().map_or("–".into(), |c| spread(&c.values, 3));
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} |",
                g.method,
                spread(&g.unique_molecules.values, 0),
                cell(&g.auc_top1),
                cell(&g.auc_top10),
                cell(&g.auc_top100),
            );
        }
        if !tests.is_empty() {
            md.push_str(
                "\nWhether one method's runs reach a larger AUC top-10 than the other's \
                 (Mann–Whitney U on the per-run values):\n\n",
            );
            md.push_str(&tests);
        }
        Some(md)
    }

    /// Whether every run logged the batch similarity (runs made since the metric exists).
    pub fn has_batch_similarity(&self) -> bool {
        !self.runs.is_empty()
            && self
                .runs
                .iter()
                .all(|r| r.metrics.iter().any(|m| m.batch_similarity.is_some()))
    }

    /// Diversity within a batch per group: the mean pairwise Tanimoto similarity of a batch's
    /// molecules, at the steps where a reader compares runs of different lengths (the tenth before
    /// steps 200 and 400, as the reference-parity issue measured) and over the last tenth.
    pub fn similarity_table(&self) -> String {
        let mut md = String::from(
            "## Diversity within a batch (mean pairwise Tanimoto, IQM across seeds [min, max])\n\n\
             | method | steps 191–200 | steps 391–400 | last 10% |\n|---|---|---|---|\n",
        );
        let window = |r: &RunData, to: usize| {
            let v: Vec<f64> = r
                .metrics
                .iter()
                .filter(|m| m.step + 10 > to && m.step <= to)
                .filter_map(|m| m.batch_similarity)
                .collect();
            (r.metrics.len() >= to && !v.is_empty()).then(|| mean(&v))
        };
        for g in self.groups() {
            let col = |f: &dyn Fn(&RunData) -> Option<f64>| {
                let v: Option<Vec<f64>> = g.runs.iter().map(|r| f(r)).collect();
                v.map_or("–".into(), |v| spread(&v, 3))
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                g.name,
                col(&|r| window(r, 200)),
                col(&|r| window(r, 400)),
                col(&|r| r.final_batch_similarity()),
            );
        }
        md
    }

    /// Final numbers per run.
    pub fn run_table(&self) -> String {
        let mut md = String::from(
            "## Final numbers per run\n\n\
             | run | status | steps | modes ≥ 0.875 | modes ≥ 0.9375 | median reward (last 10%) \
             | top-10 mean | top-100 mean | fragments (last 25%) | unique molecules | wall time \
             | trajectories/s |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in &self.runs {
            let seconds = r.train_seconds();
            let _ = writeln!(
                md,
                "| {} | {:?} | {}/{} | {} | {} | {:.3} | {:.3} | {:.3} | {:.2} | {} | {} | {:.1} |",
                r.run.name,
                r.run.status,
                r.metrics.len(),
                r.run.steps,
                last(r, |m| m.modes_0875 as f64),
                last(r, |m| m.modes as f64),
                r.final_median_reward(),
                r.summary.top10_mean,
                r.summary.top100_mean,
                r.summary.mean_frags_last_quarter(),
                last(r, |m| m.unique_molecules as f64),
                format_duration(seconds),
                r.trajectories() as f64 / seconds.max(1e-9),
            );
        }
        md
    }

    /// The three best molecules of each group (best over its seeds).
    fn top_molecules(&self) -> String {
        let mut md = String::from(
            "## Best molecules per method\n\n| method | SMILES | reward |\n|---|---|---|\n",
        );
        for g in self.groups() {
            let mut top: Vec<&(String, f64)> = g.runs.iter().flat_map(|r| &r.summary.top).collect();
            top.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            top.dedup_by(|a, b| a.0 == b.0);
            for (smiles, reward) in top.into_iter().take(3) {
                let _ = writeln!(md, "| {} | `{smiles}` | {reward:.3} |", g.name);
            }
        }
        md
    }
}

/// The group's curve of `value` against trajectories sampled: per step, the IQM and quartiles
/// across its seeds, after a trailing moving average over `smooth` steps per seed. Steps beyond
/// the shortest seed are left out.
pub fn band(group: &Group, value: impl Fn(&MetricsRow) -> f64, smooth: usize) -> Band {
    band_against(group, value, XAxis::Trajectories, smooth)
}

/// [`band`] against another x axis.
pub fn band_against(
    group: &Group,
    value: impl Fn(&MetricsRow) -> f64,
    x: XAxis,
    smooth: usize,
) -> Band {
    let seeds: Vec<Seed> = group
        .runs
        .iter()
        .map(|r| Seed {
            metrics: &r.metrics,
            value: &value,
        })
        .collect();
    band_of(&seeds, x, smooth)
}

/// One seed of a curve: its metrics and what is drawn of a step (NaN where it has no value).
#[derive(Clone, Copy)]
pub struct Seed<'a> {
    pub metrics: &'a [MetricsRow],
    pub value: &'a dyn Fn(&MetricsRow) -> f64,
}

/// [`band`] over any seeds, against any x axis. On [`XAxis::Seconds`] and [`XAxis::Calls`] a
/// step's x is the seeds' mean; on the others every seed has the same x.
pub fn band_of(seeds: &[Seed], x: XAxis, smooth: usize) -> Band {
    let len = seeds.iter().map(|s| s.metrics.len()).min().unwrap_or(0);
    let series: Vec<Vec<f64>> = seeds
        .iter()
        .map(|s| smoothed(&s.metrics[..len], s.value, smooth))
        .collect();
    let xs: Vec<Vec<f64>> = match x {
        XAxis::Seconds | XAxis::Calls => {
            seeds.iter().map(|s| x.values(&s.metrics[..len])).collect()
        }
        _ => seeds
            .first()
            .map(|s| x.values(&s.metrics[..len]))
            .into_iter()
            .collect(),
    };
    (0..len)
        .map(|i| {
            let x = mean(&xs.iter().map(|x| x[i]).collect::<Vec<_>>());
            let v: Vec<f64> = series.iter().map(|s| s[i]).collect();
            (x, iqm(&v), quantile(&v, 0.25), quantile(&v, 0.75))
        })
        .collect()
}

/// One seed's `value` per step after the trailing moving average over `smooth` steps.
pub fn smoothed(
    metrics: &[MetricsRow],
    value: impl Fn(&MetricsRow) -> f64,
    smooth: usize,
) -> Vec<f64> {
    moving_average(&metrics.iter().map(value).collect::<Vec<_>>(), smooth)
}

/// The trailing mean over `window` values, as a running sum; NaN values (a metric a batch did not
/// have) are left out of the window, and a window of NaN only is NaN.
pub fn moving_average(values: &[f64], window: usize) -> Vec<f64> {
    let window = window.max(1);
    let (mut sum, mut count) = (0.0, 0usize);
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if !v.is_nan() {
                sum += v;
                count += 1;
            }
            if i >= window && !values[i - window].is_nan() {
                sum -= values[i - window];
                count -= 1;
            }
            if count == 0 {
                f64::NAN
            } else {
                sum / count as f64
            }
        })
        .collect()
}

fn last(run: &RunData, f: impl Fn(&MetricsRow) -> f64) -> f64 {
    run.metrics.last().map_or(0.0, f)
}

pub(super) fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().sum::<f64>() / values.len() as f64
}

/// The interquartile mean: drop ⌊n/4⌋ values from each end, average the rest.
pub fn iqm(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    mean(&v[cut..v.len() - cut])
}

/// The q-quantile with linear interpolation between order statistics (numpy's default).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n => {
            let pos = q.clamp(0.0, 1.0) * (n - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
        }
    }
}

/// "IQM [min, max]" for several values, the value alone for one. Counts (`digits` = 0) keep one
/// decimal on their IQM, which need not be a whole number.
pub(super) fn spread(values: &[f64], digits: usize) -> String {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let centre = digits.max(1);
    match values.len() {
        0 => "–".into(),
        1 => format!("{:.digits$}", values[0]),
        _ => format!("{:.centre$} [{lo:.digits$}, {hi:.digits$}]", iqm(values)),
    }
}

/// The report's first line: the study's wall time over its recorded invocations. A study whose
/// runs were trained by `--task K` invocations from before those were recorded holds fewer
/// invocations than trained it; then the recorded time is less than its longest run's own
/// training time (`longest_run_s`), which no invocation that trained that run could be, and the
/// line says so instead of giving a wall time that is too short.
fn wall_time_line(record: &StudyRecord, longest_run_s: f64) -> String {
    let elapsed = record.elapsed_s();
    let n = record.invocations.len();
    if elapsed < longest_run_s {
        format!(
            "- wall time of the study: not recorded: its runs were trained by invocations this \
             record does not hold (`study --task K` before those were kept), and each run's own \
             time is in the per-run table; the {n} invocation(s) recorded:"
        )
    } else {
        format!(
            "- wall time of the study: {} over {n} invocation(s):",
            format_duration(elapsed)
        )
    }
}

fn format_duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    format!("{}h{:02}m{:02}s", s / 3600, s / 60 % 60, s % 60)
}

fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>, StudyError> {
    let file = std::fs::File::open(path).map_err(io_error(path))?;
    let mut rows: Vec<MetricsRow> = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io_error(path))?;
        match serde_json::from_str::<MetricsRow>(&line) {
            Ok(row) if row.step == rows.len() + 1 => rows.push(row),
            Ok(row) => {
                return Err(StudyError::Invalid {
                    path: path.to_owned(),
                    message: format!(
                        "line {} is step {}, expected {}",
                        i + 1,
                        row.step,
                        rows.len() + 1
                    ),
                })
            }
            // The torn last line of a run killed mid-write; the trainer drops it on resume.
            Err(_) => break,
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iqm_and_quantiles_match_scipy_and_numpy() {
        // scipy.stats.trim_mean([1, 2, 3, 4, 100], 0.25) = 3; numpy.quantile(..., 0.25) = 2.
        let v = [4.0, 100.0, 1.0, 3.0, 2.0];
        assert_eq!(iqm(&v), 3.0);
        assert_eq!(quantile(&v, 0.25), 2.0);
        assert_eq!(quantile(&v, 0.75), 4.0);
        // Three seeds: nothing is trimmed; numpy.quantile([1, 2, 4], 0.25) = 1.5.
        assert!((iqm(&[1.0, 2.0, 4.0]) - 7.0 / 3.0).abs() < 1e-12);
        assert_eq!(quantile(&[4.0, 1.0, 2.0], 0.25), 1.5);
        assert_eq!(quantile(&[4.0, 1.0, 2.0], 0.75), 3.0);
        assert_eq!(iqm(&[5.0]), 5.0);
    }

    #[test]
    fn moving_average_is_trailing() {
        assert_eq!(
            moving_average(&[1.0, 3.0, 5.0, 7.0], 2),
            vec![1.0, 2.0, 4.0, 6.0]
        );
        assert_eq!(moving_average(&[1.0, 3.0], 1), vec![1.0, 3.0]);
        let gaps = moving_average(&[f64::NAN, 2.0, f64::NAN, 4.0, 6.0], 2);
        assert!(gaps[0].is_nan());
        assert_eq!(gaps[1..], [2.0, 2.0, 4.0, 5.0]);
    }

    fn row(step: usize, seconds: f64, reward: f64) -> MetricsRow {
        MetricsRow {
            step,
            trajectories: step * 8,
            reward_median: reward,
            mean_frags: 3.0,
            unique_molecules: step,
            modes: 0,
            modes_0875: 0,
            batch_similarity: None,
            sample_s: seconds,
            reward_s: 0.0,
            learn_s: 0.0,
            loss: None,
            log_z: None,
            reward_mean: None,
            reward_max: None,
            modes_1: None,
            auc_top1: None,
            auc_top10: None,
            auc_top100: None,
            mechanism: None,
        }
    }

    #[test]
    fn bands_go_against_any_x_and_stop_at_the_shortest_seed() {
        let a = [row(1, 1.0, 0.1), row(2, 1.0, 0.3), row(3, 1.0, 0.5)];
        let mut b = [row(1, 3.0, 0.3), row(2, 3.0, 0.5)];
        for r in &mut b {
            r.unique_molecules *= 3;
        }
        let value = |m: &MetricsRow| m.reward_median;
        let seeds = [
            Seed {
                metrics: &a,
                value: &value,
            },
            Seed {
                metrics: &b,
                value: &value,
            },
        ];
        // Two seeds: the mean; quartiles interpolated between them.
        let by_step = band_of(&seeds, XAxis::Step, 1);
        assert_eq!(by_step.len(), 2);
        let (x, iqm, q25, q75) = by_step[1];
        assert_eq!(x, 2.0);
        for (got, want) in [(iqm, 0.4), (q25, 0.35), (q75, 0.45)] {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        let by_trajectories = band_of(&seeds, XAxis::Trajectories, 1);
        assert_eq!(by_trajectories[1].0, 16.0);
        // Seconds so far, the seeds' mean: (2 + 6) / 2 at step 2.
        let by_seconds = band_of(&seeds, XAxis::Seconds, 1);
        assert_eq!(by_seconds[1].0, 4.0);
        // Oracle calls so far, the seeds' mean: (2 + 6) / 2 at step 2.
        assert_eq!(band_of(&seeds, XAxis::Calls, 1)[1].0, 4.0);
        // Smoothed per seed first: step 2 is the mean of steps 1 and 2.
        let smooth = band_of(&seeds, XAxis::Step, 2);
        assert!((smooth[1].1 - 0.3).abs() < 1e-12);
    }

    #[test]
    fn a_record_shorter_than_its_longest_run_gives_no_wall_time() {
        let record = |elapsed_s: f64| StudyRecord {
            name: "s".into(),
            kind: Default::default(),
            invocations: vec![super::super::Invocation {
                command: "fragflow study".into(),
                commit: "x".into(),
                machine: "m".into(),
                elapsed_s,
                started_unix_ms: Some(0),
                task: None,
            }],
            runs: Vec::new(),
        };
        assert_eq!(
            wall_time_line(&record(3725.0), 3600.0),
            "- wall time of the study: 1h02m05s over 1 invocation(s):"
        );
        let short = wall_time_line(&record(70.0), 2000.0);
        assert!(
            short.contains("not recorded") && short.contains("the 1 invocation(s) recorded"),
            "{short}"
        );
    }

    #[test]
    fn spreads_and_durations_read_well() {
        assert_eq!(spread(&[2.0], 1), "2.0");
        assert_eq!(spread(&[1.0, 2.0, 4.0], 1), "2.3 [1.0, 4.0]");
        assert_eq!(spread(&[1.0, 2.0, 4.0], 0), "2.3 [1, 4]");
        assert_eq!(spread(&[3.0], 0), "3");
        assert_eq!(format_duration(3725.4), "1h02m05s");
    }
}
