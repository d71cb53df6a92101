//! A study file (`studies/<name>.toml`) and the grid of training runs it stands for.
//!
//! ```toml
//! name = "alpha-sweep"
//! seeds = [0, 1, 2]
//! [base]                 # TrainConfig keys shared by every run
//! steps = 400
//! [[methods]]
//! name = "pcl"           # the method's label; the other keys are TrainConfig keys
//! algo = "pcl"
//! alpha = [1.0, 0.3]     # a list is an axis of the grid
//! ```
//!
//! `[base.objective]` (or a method's `objective`) sets the runs' objective (crate::reward); a list
//! of objectives in a method is an axis like any other, its runs named `-objective1`,
//! `-objective2`, ... by position.
//!
//! Every method expands to the product of its lists and of the seeds. A run is named
//! `<method>[-<key><value>...]-seed<s>` (axes in alphabetical order of their keys), and runs that differ only in their seed
//! form one *group*, which the report aggregates.
//!
//! `kind = "control"` makes it a study of continuous-control runs: the keys are then
//! [`ControlConfig`]'s (task, scale, temperature, …), and each run is a `fragflow control train`.

use serde::Deserialize;

use crate::control::ControlConfig;
use crate::names::check_file_name;
use crate::run_dir::{RunConfig, RunKind};
use crate::train::TrainConfig;

/// The most runs a study may have.
pub const MAX_RUNS: usize = 10_000;

/// Why a study file cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{0}")]
    Toml(#[from] toml::de::Error),
    #[error("method {method:?}: {message}")]
    Method { method: String, message: String },
    #[error("run {run}: {message}")]
    Run { run: String, message: String },
    #[error("{0}")]
    Study(String),
    #[error(transparent)]
    Name(#[from] crate::names::NameError),
}

/// The study file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyFile {
    name: String,
    #[serde(default)]
    kind: RunKind,
    seeds: Vec<u64>,
    /// Save a checkpoint every this many steps (a stopped run also saves one when it stops).
    /// Molecule studies only: a control run checkpoints every `checkpoint_episodes` episodes.
    checkpoint_every: Option<usize>,
    #[serde(default)]
    base: toml::Table,
    methods: Vec<toml::Table>,
}

/// Molecule runs checkpoint every this many steps unless the study says otherwise.
const DEFAULT_CHECKPOINT_EVERY: usize = 25;

/// One training run of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun<C = TrainConfig> {
    /// The directory name: `<group>-seed<s>`.
    pub name: String,
    /// The name without the seed: the runs the report aggregates across seeds.
    pub group: String,
    pub config: C,
}

/// A parsed, expanded and validated study.
#[derive(Debug, Clone)]
pub struct Study<C = TrainConfig> {
    pub name: String,
    pub checkpoint_every: usize,
    pub runs: Vec<PlannedRun<C>>,
}

/// A study of molecule runs (`fragflow train`).
pub type MoleculeStudy = Study<TrainConfig>;
/// A study of continuous-control runs (`fragflow control train`).
pub type ControlStudy = Study<ControlConfig>;

/// The kind a study file declares (molecule unless it says `kind = "control"`).
pub fn kind_of(text: &str) -> Result<RunKind, PlanError> {
    #[derive(Deserialize)]
    struct Kind {
        #[serde(default)]
        kind: RunKind,
    }
    Ok(toml::from_str::<Kind>(text)?.kind)
}

impl<C: RunConfig> Study<C> {
    /// Parses a study file and expands its grid; every run's configuration is validated, so that
    /// a bad value is refused before any work starts.
    pub fn from_toml(text: &str) -> Result<Study<C>, PlanError> {
        let file: StudyFile = toml::from_str(text)?;
        if file.kind != C::KIND {
            return Err(PlanError::Study(format!(
                "this is a {} study (kind = \"{}\"), not a {} study",
                file.kind,
                file.kind,
                C::KIND
            )));
        }
        let checkpoint_every = match (C::KIND, file.checkpoint_every) {
            (RunKind::Control, Some(_)) => {
                return Err(PlanError::Study(
                    "checkpoint_every counts molecule steps; a control study sets \
                     checkpoint_episodes in [base]"
                        .into(),
                ))
            }
            (_, every) => every.unwrap_or(DEFAULT_CHECKPOINT_EVERY),
        };
        check_file_name("the study's name", &file.name)?;
        if file.seeds.is_empty() || file.methods.is_empty() {
            return Err(PlanError::Study(
                "a study needs at least one seed and one method".into(),
            ));
        }
        if checkpoint_every == 0 {
            return Err(PlanError::Study(
                "checkpoint_every must be at least 1".into(),
            ));
        }
        if let Some((key, _)) = file.base.iter().find(|(_, v)| v.is_array()) {
            return Err(PlanError::Study(format!(
                "[base] {key} is a list; grid axes belong in a [[methods]] table"
            )));
        }
        if file.base.contains_key("seed") {
            return Err(PlanError::Study(
                "[base] must not set seed; the study's `seeds` list does".into(),
            ));
        }
        // Counted before anything is expanded: a few lines of lists can name billions of runs.
        let mut total: usize = 0;
        for method in &file.methods {
            let combos = method
                .iter()
                .filter_map(|(_, v)| v.as_array().map(Vec::len))
                .try_fold(file.seeds.len(), |n, k| n.checked_mul(k.max(1)));
            total = combos
                .and_then(|c| total.checked_add(c))
                .filter(|&t| t <= MAX_RUNS)
                .ok_or_else(|| {
                    PlanError::Study(format!("the study names more than {MAX_RUNS} runs"))
                })?;
        }
        let mut runs = Vec::new();
        for method in &file.methods {
            runs.extend(expand_method(&file.base, method, &file.seeds)?);
        }
        let mut names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(PlanError::Study(format!(
                "two runs would be named {}; give the methods distinct names",
                w[0]
            )));
        }
        Ok(Study {
            name: file.name,
            checkpoint_every,
            runs,
        })
    }

    /// The groups in the order of the study file.
    pub fn groups(&self) -> Vec<&str> {
        let mut groups: Vec<&str> = Vec::new();
        for run in &self.runs {
            if !groups.contains(&run.group.as_str()) {
                groups.push(&run.group);
            }
        }
        groups
    }
}

/// The runs of one `[[methods]]` table: the product of its list-valued keys, times the seeds.
fn expand_method<C: RunConfig>(
    base: &toml::Table,
    method: &toml::Table,
    seeds: &[u64],
) -> Result<Vec<PlannedRun<C>>, PlanError> {
    let label = match method.get("name") {
        Some(toml::Value::String(s)) => {
            check_file_name("a [[methods]] name", s)?;
            s.clone()
        }
        _ => {
            return Err(PlanError::Study(
                "every [[methods]] needs a name (letters, digits, '-', '_' or '.')".into(),
            ))
        }
    };
    let error = |message: String| PlanError::Method {
        method: label.clone(),
        message,
    };
    let mut fixed = base.clone();
    let mut axes: Vec<(&String, &Vec<toml::Value>)> = Vec::new();
    for (key, value) in method.iter().filter(|(k, _)| *k != "name") {
        if key == "seed" {
            return Err(error(
                "must not set seed; the study's `seeds` list does".into(),
            ));
        }
        match value {
            toml::Value::Array(values) if values.is_empty() => {
                return Err(error(format!("{key} is an empty list")))
            }
            toml::Value::Array(values) => axes.push((key, values)),
            other => {
                fixed.insert(key.clone(), other.clone());
            }
        }
    }
    // Odometer over the axes: every combination once, the last axis fastest.
    let mut combos: Vec<Vec<usize>> = vec![Vec::new()];
    for (_, values) in &axes {
        combos = combos
            .into_iter()
            .flat_map(|c| {
                (0..values.len()).map(move |i| {
                    let mut c = c.clone();
                    c.push(i);
                    c
                })
            })
            .collect();
    }
    let mut runs = Vec::new();
    for combo in combos {
        let mut table = fixed.clone();
        let mut group = label.clone();
        for ((key, values), &i) in axes.iter().zip(&combo) {
            table.insert((*key).clone(), values[i].clone());
            group.push_str(&format!("-{key}{}", value_label(&values[i], i)));
        }
        for &seed in seeds {
            let name = format!("{group}-seed{seed}");
            let mut table = table.clone();
            table.insert("seed".into(), toml::Value::Integer(seed as i64));
            let config = C::from_table(table).map_err(|message| PlanError::Run {
                run: name.clone(),
                message,
            })?;
            runs.push(PlannedRun {
                name,
                group: group.clone(),
                config,
            });
        }
    }
    Ok(runs)
}

/// How a grid value appears in a run name: `0.3`, `1`, `true`, `tb`; a table (an objective of a
/// list of objectives) by its place in the list, from 1.
fn value_label(value: &toml::Value, index: usize) -> String {
    match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format!("{f}"),
        toml::Value::Table(_) => (index + 1).to_string(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::Algo;

    const SWEEP: &str = r#"
name = "sweep"
seeds = [0, 1]
[base]
steps = 40
[[methods]]
name = "tb"
algo = "tb"
[[methods]]
name = "pcl"
algo = "pcl"
decoupled = true
alpha = [1.0, 0.3]
batch_size = [8, 16]
"#;

    #[test]
    fn grid_expands_to_every_combination_and_seed() {
        let study = MoleculeStudy::from_toml(SWEEP).unwrap();
        let names: Vec<&str> = study.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "tb-seed0",
                "tb-seed1",
                "pcl-alpha1-batch_size8-seed0",
                "pcl-alpha1-batch_size8-seed1",
                "pcl-alpha1-batch_size16-seed0",
                "pcl-alpha1-batch_size16-seed1",
                "pcl-alpha0.3-batch_size8-seed0",
                "pcl-alpha0.3-batch_size8-seed1",
                "pcl-alpha0.3-batch_size16-seed0",
                "pcl-alpha0.3-batch_size16-seed1",
            ]
        );
        let run = &study.runs[7];
        assert_eq!(
            (
                run.config.algo,
                run.config.decoupled,
                run.config.alpha,
                run.config.batch_size,
                run.config.seed,
                run.config.steps
            ),
            (Algo::Pcl, true, 0.3, 8, 1, 40)
        );
        assert_eq!(run.group, "pcl-alpha0.3-batch_size8");
        assert_eq!(study.groups().len(), 5);
        assert_eq!(study.checkpoint_every, 25);
    }

    /// `[base.objective]` gives every run an objective; a list of objectives in a method is an axis
    /// (e.g. one weight vector each), its runs named by position.
    #[test]
    fn objectives_are_set_in_base_or_varied_as_an_axis() {
        let text = r#"
            name = "weights"
            seeds = [0]
            [base]
            steps = 3
            [base.objective]
            [[base.objective.component]]
            name = "qed"
            kind = "qed"
            [[methods]]
            name = "tb"
            algo = "tb"
            [[methods]]
            name = "pcl"
            algo = "pcl"
            objective = [
                { component = [{ name = "qed", kind = "qed", weight = 1 }, { name = "mw", kind = "mw", weight = 1, transform = { kind = "step", high = 500 } }] },
                { combine = "sum", component = [{ name = "qed", kind = "qed", weight = 3 }, { name = "mw", kind = "mw", weight = 1, transform = { kind = "step", high = 500 } }] },
            ]
        "#;
        let study = MoleculeStudy::from_toml(text).unwrap();
        let names: Vec<&str> = study.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            ["tb-seed0", "pcl-objective1-seed0", "pcl-objective2-seed0"]
        );
        assert_eq!(study.runs[0].config.objective.label(), "geometric(qed)");
        assert_eq!(study.runs[2].config.objective.label(), "sum(qed×3, mw)");
        let bad = text.replace(
            "kind = \"mw\", weight = 1, transform",
            "kind = \"mw\", weight = 0, transform",
        );
        let err = MoleculeStudy::from_toml(&bad).unwrap_err().to_string();
        assert!(
            err.contains("pcl-objective1-seed0") && err.contains("`weight`"),
            "{err}"
        );
    }

    #[test]
    fn bad_studies_are_refused_with_the_reason() {
        for (text, needle) in [
            ("name = \"s\"\nseeds = []\n[[methods]]\nname = \"a\"\n", "at least one seed"),
            ("name = \"s\"\nseeds = [0]\nmethods = []\n", "at least one seed and one method"),
            (
                "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"a\"\nalpha = -1.0\nalgo = \"pcl\"\n",
                "alpha must be between 1e-6 and 1e6",
            ),
            (
                "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"a\"\nalhpa = 1.0\n",
                "unknown field",
            ),
            (
                "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"a\"\nseed = 3\n",
                "seeds",
            ),
            ("name = \"s\"\nseeds = [0]\n[[methods]]\nalgo = \"tb\"\n", "needs a name"),
            (
                "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"a\"\n[[methods]]\nname = \"a\"\n",
                "two runs would be named a-seed0",
            ),
            (
                "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"a\"\nalgo = \"tb\"\ndecoupled = true\n",
                "no temperature",
            ),
            ("name = \"a b\"\nseeds = [0]\n[[methods]]\nname = \"a\"\n", "the study's name must be 1 to 100 letters"),
            ("name = \"..\"\nseeds = [0]\n[[methods]]\nname = \"a\"\n", "(not \".\" or \"..\"); got \"..\""),
            ("name = \".\"\nseeds = [0]\n[[methods]]\nname = \"a\"\n", "the study's name must"),
            ("name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"..\"\n", "a [[methods]] name must"),
            (
                "name = \"s\"\nseeds = [0]\n[base]\nalpha = [1.0]\n[[methods]]\nname = \"a\"\n",
                "[base] alpha is a list",
            ),
        ] {
            let err = MoleculeStudy::from_toml(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn only_steps_and_threads_may_change_between_invocations() {
        let a = TrainConfig::default();
        let longer = TrainConfig {
            steps: 5000,
            threads: 2,
            ..a.clone()
        };
        let other = TrainConfig {
            alpha: 0.5,
            ..a.clone()
        };
        assert!(a.continues_as(&longer));
        assert!(!a.continues_as(&other));
    }

    const CONTROL: &str = r#"
name = "dmc"
kind = "control"
seeds = [107, 214]
[base]
task = "cartpole-swingup"
steps = 100_000
[[methods]]
name = "decoupled"
temperature = "decoupled"
scale = [0.25, 4.0]
"#;

    #[test]
    fn a_control_study_expands_to_control_runs_with_the_protocols_defaults() {
        assert_eq!(kind_of(CONTROL).unwrap(), RunKind::Control);
        assert_eq!(kind_of(SWEEP).unwrap(), RunKind::Molecule);
        let study = ControlStudy::from_toml(CONTROL).unwrap();
        let names: Vec<&str> = study.runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "decoupled-scale0.25-seed107",
                "decoupled-scale0.25-seed214",
                "decoupled-scale4-seed107",
                "decoupled-scale4-seed214",
            ]
        );
        let run = &study.runs[3].config;
        assert_eq!(
            *run,
            ControlConfig {
                scale: 4.0,
                temperature: crate::control::Regime::Decoupled,
                steps: 100_000,
                seed: 214,
                ..ControlConfig::default()
            }
        );
        // Only the steps may change between invocations.
        let longer = ControlConfig {
            steps: 200_000,
            ..run.clone()
        };
        let other = ControlConfig {
            tau: 0.5,
            ..run.clone()
        };
        assert!(run.continues_as(&longer) && !run.continues_as(&other));
    }

    #[test]
    fn a_study_of_the_other_kind_or_with_bad_control_keys_is_refused() {
        let err = MoleculeStudy::from_toml(CONTROL).unwrap_err().to_string();
        assert!(err.contains("this is a control study"), "{err}");
        let err = ControlStudy::from_toml(SWEEP).unwrap_err().to_string();
        assert!(err.contains("this is a molecule study"), "{err}");
        for (extra, needle) in [
            ("steps = 1500\n", "whole number of 1000-step episodes"),
            ("algo = \"tb\"\n", "unknown field `algo`"),
            ("scale = 0.0\n", "scale must be a finite number > 0"),
        ] {
            let text = format!(
                "name = \"s\"\nkind = \"control\"\nseeds = [0]\n[[methods]]\nname = \"a\"\n{extra}"
            );
            let err = ControlStudy::from_toml(&text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
        let text = "name = \"s\"\nkind = \"control\"\nseeds = [0]\ncheckpoint_every = 5\n\
                    [[methods]]\nname = \"a\"\n";
        let err = ControlStudy::from_toml(text).unwrap_err().to_string();
        assert!(err.contains("checkpoint_episodes"), "{err}");
    }

    #[test]
    fn a_grid_too_large_is_refused_before_it_is_expanded() {
        let axis: Vec<String> = (0..1000).map(|i| format!("{}.0", i + 1)).collect();
        let text = format!(
            "name = \"huge\"\nseeds = [0, 1]\n[[methods]]\nname = \"pcl\"\nalgo = \"pcl\"\n\
             alpha = [{0}]\nbeta = [{0}]\nlr = [{0}]\n",
            axis.join(", ")
        );
        let err = MoleculeStudy::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("more than 10000 runs"), "{err}");
    }
}
