//! The report of a control study (`kind = "control"`): per task and action scale, the test reward
//! and the temperature against environment steps, one curve per group (the IQM across seeds with
//! the interquartile range shaded, as the molecule report), the scales side by side, and a final
//! table.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::figures::FiguresError;
use super::plots;
use super::report::{io_error, iqm, quantile, Band, Column, StudyError};
use super::{StudyRecord, StudyRun};
use crate::control::{ControlConfig, EpochMetrics, Regime};

/// One run of a control study: its settings and its epochs.
#[derive(Debug, Clone)]
pub struct ControlRunData {
    pub run: StudyRun,
    pub config: ControlConfig,
    pub metrics: Vec<EpochMetrics>,
}

/// The runs of one group: the same settings but the seed.
#[derive(Debug, Clone)]
pub struct ControlGroup<'a> {
    pub name: &'a str,
    pub runs: Vec<&'a ControlRunData>,
}

impl ControlGroup<'_> {
    fn config(&self) -> &ControlConfig {
        &self.runs[0].config
    }

    /// Per epoch (up to the shortest seed's last): environment steps, the IQM of `value` across
    /// the seeds and its quartiles.
    pub fn band(&self, value: impl Fn(&EpochMetrics) -> f64) -> Band {
        let epochs = self.runs.iter().map(|r| r.metrics.len()).min().unwrap_or(0);
        (0..epochs)
            .map(|i| {
                let values: Vec<f64> = self.runs.iter().map(|r| value(&r.metrics[i])).collect();
                (
                    self.runs[0].metrics[i].step as f64,
                    iqm(&values),
                    quantile(&values, 0.25),
                    quantile(&values, 0.75),
                )
            })
            .collect()
    }

    /// `value` of each seed's last epoch, across the seeds.
    fn last(&self, value: impl Fn(&EpochMetrics) -> f64) -> Column {
        Column::new(
            self.runs
                .iter()
                .filter_map(|r| r.metrics.last())
                .map(value)
                .collect(),
        )
    }
}

/// One panel's figure files in report.md's table.
struct PanelFiles {
    scale: f64,
    reward: String,
    temperature: String,
}

/// A loaded control study directory.
#[derive(Debug, Clone)]
pub struct ControlReport {
    pub record: StudyRecord,
    pub runs: Vec<ControlRunData>,
}

/// The file names a control run's directory holds (see control::run).
const CONFIG: &str = "config.toml";
const METRICS: &str = "metrics.jsonl";

fn invalid(path: &Path, message: impl ToString) -> StudyError {
    StudyError::Invalid {
        path: path.to_owned(),
        message: message.to_string(),
    }
}

impl ControlReport {
    /// Reads `dir/study.json` and every run in it with at least one epoch.
    pub fn load(dir: &Path) -> Result<ControlReport, StudyError> {
        let record = StudyRecord::read(dir)
            .map_err(io_error(&dir.join(StudyRecord::FILE)))?
            .ok_or_else(|| StudyError::NotAStudy(dir.to_owned()))?;
        let mut runs = Vec::new();
        for run in &record.runs {
            let run_dir = dir.join(&run.name);
            let metrics_path = run_dir.join(METRICS);
            if !metrics_path.is_file() {
                continue;
            }
            let config_path = run_dir.join(CONFIG);
            let text = std::fs::read_to_string(&config_path).map_err(io_error(&config_path))?;
            let config: ControlConfig =
                toml::from_str(&text).map_err(|e| invalid(&config_path, e))?;
            let text = std::fs::read_to_string(&metrics_path).map_err(io_error(&metrics_path))?;
            let metrics = text
                .lines()
                .filter(|l| !l.trim().is_empty())
                .map(serde_json::from_str::<EpochMetrics>)
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| invalid(&metrics_path, e))?;
            if metrics.is_empty() {
                continue;
            }
            runs.push(ControlRunData {
                run: run.clone(),
                config,
                metrics,
            });
        }
        Ok(ControlReport { record, runs })
    }

    /// The groups, in the study's order.
    pub fn groups(&self) -> Vec<ControlGroup<'_>> {
        let mut groups: Vec<ControlGroup> = Vec::new();
        for data in &self.runs {
            match groups.iter_mut().find(|g| g.name == data.run.group) {
                Some(g) => g.runs.push(data),
                None => groups.push(ControlGroup {
                    name: &data.run.group,
                    runs: vec![data],
                }),
            }
        }
        groups
    }

    /// The (task, scale) panels, in the study's order; scales ascending within a task.
    fn panels(&self) -> Vec<(String, f64)> {
        let mut panels: Vec<(String, f64)> = Vec::new();
        for data in &self.runs {
            let panel = (data.config.task.to_string(), data.config.scale);
            if !panels.contains(&panel) {
                panels.push(panel);
            }
        }
        let tasks: Vec<String> = panels.iter().fold(Vec::new(), |mut tasks, (t, _)| {
            if !tasks.contains(t) {
                tasks.push(t.clone());
            }
            tasks
        });
        panels.sort_by(|a, b| {
            let rank = |t: &String| tasks.iter().position(|x| x == t);
            rank(&a.0).cmp(&rank(&b.0)).then(a.1.total_cmp(&b.1))
        });
        panels
    }

    /// Writes the figures and report.md into `out` (which must exist); returns the figures' paths.
    pub fn write(&self, out: &Path) -> Result<Vec<PathBuf>, FiguresError> {
        let groups = self.groups();
        let mut written = Vec::new();
        let mut rows: Vec<(String, Vec<PanelFiles>)> = Vec::new();
        for (task, scale) in self.panels() {
            let in_panel: Vec<&ControlGroup> = groups
                .iter()
                .filter(|g| g.config().task.to_string() == task && g.config().scale == scale)
                .collect();
            let reward_file = format!("{task}-scale{scale}-test_reward.png");
            let bands: Vec<(&str, Band)> = in_panel
                .iter()
                .map(|g| (g.name, g.band(|m| m.test_reward)))
                .collect();
            plots::curves(
                &out.join(&reward_file),
                &format!("{task}, actions in [-{scale}, {scale}]: test reward"),
                "environment steps",
                "test reward (IQM across seeds)",
                &bands,
            )?;
            let temperature_file = format!("{task}-scale{scale}-temperature.png");
            let bands: Vec<(&str, Band)> = in_panel
                .iter()
                .map(|g| (g.name, g.band(|m| m.temperature.log10())))
                .collect();
            plots::curves(
                &out.join(&temperature_file),
                &format!("{task}, actions in [-{scale}, {scale}]: temperature"),
                "environment steps",
                "log10 temperature",
                &bands,
            )?;
            written.push(out.join(&reward_file));
            written.push(out.join(&temperature_file));
            let files = PanelFiles {
                scale,
                reward: reward_file,
                temperature: temperature_file,
            };
            match rows.iter_mut().find(|(t, _)| *t == task) {
                Some((_, cells)) => cells.push(files),
                None => rows.push((task, vec![files])),
            }
        }
        let path = out.join("report.md");
        std::fs::write(&path, self.markdown(&rows)).map_err(|source| FiguresError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ok(written)
    }

    fn markdown(&self, rows: &[(String, Vec<PanelFiles>)]) -> String {
        let mut md = format!("# Study {}\n\n", self.record.name);
        let _ = writeln!(
            md,
            "SAC on DeepMind Control tasks with the action box rescaled to [−s, s]. Curves: the \
             interquartile mean across seeds of the test reward (the mean return of the \
             evaluation episodes, deterministic actions) and of the temperature, against \
             environment steps, with the interquartile range shaded.\n"
        );
        let complete = self
            .runs
            .iter()
            .filter(|r| r.metrics.last().is_some_and(|m| m.step >= r.config.steps))
            .count();
        let _ = writeln!(
            md,
            "Runs drawn: {} of the study's {} have metrics, {complete} of them all their steps \
             (the final table's `steps` is where a group's shortest run is); runs not started are \
             not drawn.\n",
            self.runs.len(),
            self.record.runs.len(),
        );
        for (task, cells) in rows {
            let _ = writeln!(md, "## {task}\n");
            let header: Vec<String> = cells.iter().map(|c| format!("s = {}", c.scale)).collect();
            let _ = writeln!(md, "| {} |", header.join(" | "));
            let _ = writeln!(md, "|{}", "---|".repeat(cells.len()));
            for pick in [0, 1] {
                let images: Vec<String> = cells
                    .iter()
                    .map(|c| {
                        let (file, what) = if pick == 0 {
                            (&c.reward, "test reward")
                        } else {
                            (&c.temperature, "temperature")
                        };
                        format!("![{task} s = {}: {what}]({file})", c.scale)
                    })
                    .collect();
                let _ = writeln!(md, "| {} |", images.join(" | "));
            }
            md.push('\n');
        }
        let _ = writeln!(md, "## Final numbers\n");
        md.push_str(&self.final_table());
        let elapsed = self.record.elapsed_s();
        let machine = self
            .record
            .invocations
            .last()
            .map_or("unknown", |i| i.machine.as_str());
        if elapsed > 0.0 {
            let _ = writeln!(
                md,
                "\nWall time of the study: {:.1} h over {} invocation(s); machine: {machine}.",
                elapsed / 3600.0,
                self.record.invocations.len(),
            );
        } else {
            // A record from before `--task K` invocations were kept (every run started one at a
            // time, as a Slurm array does) has only each run's own time.
            let _ = writeln!(
                md,
                "\nThe runs were started one by one (`--task K`), so the study's wall time is not \
                 recorded (each run's is in the table); machine: {machine}."
            );
        }
        md
    }

    /// Per group at its last epoch: the test reward's IQM and range across seeds, the temperature
    /// and the entropy (IQM), and the wall time per run.
    pub fn final_table(&self) -> String {
        let mut md = String::from(
            "| group | task | s | regime | seeds | steps | test reward IQM [min, max] | \
             temperature | entropy | hours per run |\n|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for group in self.groups() {
            let config = group.config();
            let steps = group
                .runs
                .iter()
                .filter_map(|r| r.metrics.last())
                .map(|m| m.step)
                .min()
                .unwrap_or(0);
            let reward = group.last(|m| m.test_reward);
            let temperature = group.last(|m| m.temperature);
            let entropy = group.last(|m| m.entropy.unwrap_or(f64::NAN));
            let hours = group.last(|m| m.elapsed_s / 3600.0);
            let regime = match config.temperature {
                Regime::Static | Regime::Decoupled => {
                    format!("{} τ = {}", config.temperature, config.tau)
                }
                Regime::Uniform => {
                    format!("{} α = {}", config.temperature, config.alpha)
                }
                Regime::Sac => config.temperature.to_string(),
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {:.1} [{:.1}, {:.1}] | {:.3e} | {:.2} | {:.2} |",
                group.name,
                config.task,
                config.scale,
                regime,
                group.runs.len(),
                steps,
                reward.iqm,
                reward.min,
                reward.max,
                temperature.iqm,
                entropy.iqm,
                hours.iqm,
            );
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::RunStatus;

    fn run(group: &str, seed: u64, scale: f64, regime: Regime, rewards: &[f64]) -> ControlRunData {
        ControlRunData {
            run: StudyRun {
                name: format!("{group}-seed{seed}"),
                group: group.into(),
                status: RunStatus::Finished,
                step: rewards.len() * 1000,
                steps: rewards.len() * 1000,
            },
            config: ControlConfig {
                scale,
                temperature: regime,
                seed,
                ..ControlConfig::default()
            },
            metrics: rewards
                .iter()
                .enumerate()
                .map(|(i, &r)| EpochMetrics {
                    epoch: i + 1,
                    step: (i + 1) * 1000,
                    test_reward: r,
                    test_reward_std: 0.0,
                    train_reward: None,
                    episodes: 1,
                    temperature: 0.1,
                    entropy: Some(-1.0),
                    critic_loss: None,
                    actor_loss: None,
                    temperature_loss: None,
                    updates: 1000,
                    elapsed_s: 36.0 * (i + 1) as f64,
                })
                .collect(),
        }
    }

    fn report() -> ControlReport {
        ControlReport {
            record: StudyRecord {
                name: "dmc".into(),
                kind: Default::default(),
                invocations: Vec::new(),
                runs: Vec::new(),
            },
            runs: vec![
                run(
                    "decoupled-scale4",
                    0,
                    4.0,
                    Regime::Decoupled,
                    &[10.0, 100.0],
                ),
                run(
                    "decoupled-scale4",
                    1,
                    4.0,
                    Regime::Decoupled,
                    &[20.0, 300.0, 500.0],
                ),
                run(
                    "decoupled-scale0.25",
                    0,
                    0.25,
                    Regime::Decoupled,
                    &[1.0, 2.0],
                ),
                run("static-scale4", 0, 4.0, Regime::Static, &[5.0, 6.0]),
            ],
        }
    }

    #[test]
    fn a_band_follows_the_shortest_seed_with_the_iqm_and_quartiles() {
        let report = report();
        let groups = report.groups();
        assert_eq!(groups.len(), 3);
        let band = groups[0].band(|m| m.test_reward);
        // Two seeds: the IQM is their mean, the quartiles interpolate between them.
        assert_eq!(
            band,
            vec![(1000.0, 15.0, 12.5, 17.5), (2000.0, 200.0, 150.0, 250.0)]
        );
        // Panels: one task, its scales ascending.
        let panels: Vec<f64> = report.panels().iter().map(|p| p.1).collect();
        assert_eq!(panels, [0.25, 4.0]);
    }

    #[test]
    fn the_final_table_has_a_row_per_group_with_the_last_epochs() {
        let table = report().final_table();
        let rows: Vec<&str> = table.lines().skip(2).collect();
        assert_eq!(rows.len(), 3, "{table}");
        // The last epoch of each seed: 100 and 500; steps: the shortest seed's.
        assert!(
            rows[0].starts_with(
                "| decoupled-scale4 | cartpole-swingup | 4 | decoupled τ = 0.25 | 2 | 2000 | \
                 300.0 [100.0, 500.0] |"
            ),
            "{}",
            rows[0]
        );
        assert!(rows[2].contains("| static τ = 0.25 |"), "{}", rows[2]);
    }

    #[test]
    fn the_report_draws_every_panel_and_lays_the_scales_side_by_side() {
        let dir = tempfile::tempdir().unwrap();
        let written = report().write(dir.path()).unwrap();
        assert_eq!(written.len(), 4);
        for path in &written {
            let bytes = std::fs::read(path).unwrap();
            assert!(bytes.starts_with(b"\x89PNG"), "{}", path.display());
            let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
            assert!(width > 900, "{}: {width} pixels wide", path.display());
        }
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(md.contains("| s = 0.25 | s = 4 |"), "{md}");
        assert!(
            md.contains("(cartpole-swingup-scale4-temperature.png)"),
            "{md}"
        );
    }
}
