//! Replays dm_control's own episodes (the golden files, one `<task>.jsonl` per task, one episode per
//! line) on these tasks and measures how far the observations, rewards, discounts and final states
//! drift from the recorded ones.
//!
//! Each episode starts from its recorded state: the model fields the task's reset overwrote, then
//! `qpos`, `qvel`, `act`, `time` and `qacc_warmstart`, then `mj_forward`; each recorded action is
//! then one agent step. The reset randomisation itself is not compared (numpy's generator is not
//! reproduced).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::environment::Environment;
use crate::mujoco::{Field, MujocoError};
use crate::task::{TaskError, TaskName};

#[derive(Debug, thiserror::Error)]
pub enum GoldenError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: not a golden episode: {source}")]
    Parse {
        path: PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    #[error("{path}:{line}: {message}")]
    Mismatch {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("no golden episodes (*.jsonl) in {0}")]
    Empty(PathBuf),
    #[error(transparent)]
    Task(#[from] TaskError),
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
}

#[derive(Debug, Deserialize)]
struct Episode {
    task: String,
    seed: u64,
    #[serde(default)]
    scheme: Option<String>,
    timestep: f64,
    n_sub_steps: usize,
    observation_keys: Vec<ObservationKey>,
    initial: Initial,
    actions: Vec<Vec<f64>>,
    observations: Vec<Vec<f64>>,
    rewards: Vec<f64>,
    discounts: Vec<f64>,
    #[serde(rename = "final")]
    end: State,
}

#[derive(Debug, Deserialize)]
struct ObservationKey {
    key: String,
    shape: Vec<usize>,
}

#[derive(Debug, Deserialize)]
struct State {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    act: Vec<f64>,
    time: f64,
}

#[derive(Debug, Deserialize)]
struct Initial {
    #[serde(flatten)]
    state: State,
    qacc_warmstart: Vec<f64>,
    observation: Vec<f64>,
    /// `{field: {element name: full row}}`.
    model_overrides: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
}

/// The largest absolute differences over every episode of one task.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskDiff {
    pub task: TaskName,
    pub episodes: usize,
    pub steps: usize,
    pub observation: f64,
    pub reward: f64,
    pub discount: f64,
    /// Of the final qpos, qvel, act and time.
    pub state: f64,
}

impl TaskDiff {
    pub fn largest(&self) -> f64 {
        self.observation
            .max(self.reward)
            .max(self.discount)
            .max(self.state)
    }
}

/// `max |a − b|`, infinite when the lengths differ (a wrong observation layout is never close).
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Replays every `*.jsonl` in `dir` with the task files of `suite_dir`, one result per task, in the
/// order of `TaskName::ALL`.
pub fn check_dir(dir: &Path, suite_dir: &Path) -> Result<Vec<TaskDiff>, GoldenError> {
    let io = |source| GoldenError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jsonl"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(GoldenError::Empty(dir.to_owned()));
    }
    let mut diffs: BTreeMap<TaskName, TaskDiff> = BTreeMap::new();
    for path in files {
        let file = File::open(&path).map_err(|source| GoldenError::Io {
            path: path.clone(),
            source,
        })?;
        for (index, line) in BufReader::new(file).lines().enumerate() {
            let line = line.map_err(|source| GoldenError::Io {
                path: path.clone(),
                source,
            })?;
            if line.trim().is_empty() {
                continue;
            }
            let at = |message: String| GoldenError::Mismatch {
                path: path.clone(),
                line: index + 1,
                message,
            };
            let episode: Episode =
                serde_json::from_str(&line).map_err(|source| GoldenError::Parse {
                    path: path.clone(),
                    line: index + 1,
                    source,
                })?;
            let task: TaskName = episode.task.parse()?;
            let diff = replay(&episode, task, suite_dir, &at)?;
            tracing::debug!(
                task = %task,
                seed = episode.seed,
                scheme = episode.scheme.as_deref().unwrap_or("uniform"),
                largest = diff.largest(),
                "replayed"
            );
            diffs
                .entry(task)
                .and_modify(|total| {
                    total.episodes += 1;
                    total.steps += diff.steps;
                    total.observation = total.observation.max(diff.observation);
                    total.reward = total.reward.max(diff.reward);
                    total.discount = total.discount.max(diff.discount);
                    total.state = total.state.max(diff.state);
                })
                .or_insert(diff);
        }
    }
    Ok(diffs.into_values().collect())
}

fn replay(
    episode: &Episode,
    task: TaskName,
    suite_dir: &Path,
    at: &dyn Fn(String) -> GoldenError,
) -> Result<TaskDiff, GoldenError> {
    let keys: Vec<(&str, usize)> = episode
        .observation_keys
        .iter()
        .map(|k| (k.key.as_str(), k.shape.iter().product()))
        .collect();
    if keys != task.observation_keys() {
        return Err(at(format!(
            "observation keys {keys:?}, but {task} observes {:?}",
            task.observation_keys()
        )));
    }
    let steps = episode.actions.len();
    if episode.observations.len() != steps
        || episode.rewards.len() != steps
        || episode.discounts.len() != steps
    {
        return Err(at(format!(
            "{steps} actions but {} observations, {} rewards, {} discounts",
            episode.observations.len(),
            episode.rewards.len(),
            episode.discounts.len()
        )));
    }

    let mut env = Environment::new(task, suite_dir)?;
    if env.physics().timestep() != episode.timestep || env.n_sub_steps() != episode.n_sub_steps {
        return Err(at(format!(
            "timestep {} × {} sub-steps recorded, {} × {} here",
            episode.timestep,
            episode.n_sub_steps,
            env.physics().timestep(),
            env.n_sub_steps()
        )));
    }
    let physics = env.physics_mut();
    physics.reset();
    for (field_name, rows) in &episode.initial.model_overrides {
        let (field, object) = Field::model_field(field_name)
            .ok_or_else(|| at(format!("unknown model field {field_name:?}")))?;
        for (name, values) in rows {
            let mut index = physics.id(object, name)?;
            if field == Field::DofDamping {
                index = physics.joint(index).dof_address;
            }
            let row = physics.row_mut(field, index);
            if row.len() != values.len() {
                return Err(at(format!(
                    "{field_name}[{name}] has {} values, the model {}",
                    values.len(),
                    row.len()
                )));
            }
            row.copy_from_slice(values);
        }
    }
    let initial = &episode.initial;
    for (field, values) in [
        (Field::Qpos, &initial.state.qpos),
        (Field::Qvel, &initial.state.qvel),
        (Field::Act, &initial.state.act),
        (Field::QaccWarmstart, &initial.qacc_warmstart),
    ] {
        let target = physics.array_mut(field);
        if target.len() != values.len() {
            return Err(at(format!(
                "{field:?} has {} values, the model {}",
                values.len(),
                target.len()
            )));
        }
        target.copy_from_slice(values);
    }
    physics.set_time(initial.state.time);
    physics.forward();

    let mut diff = TaskDiff {
        task,
        episodes: 1,
        steps,
        observation: max_diff(&env.restart(), &initial.observation),
        reward: 0.0,
        discount: 0.0,
        state: 0.0,
    };
    for (t, action) in episode.actions.iter().enumerate() {
        if action.len() != env.action_size() {
            return Err(at(format!(
                "action {t} has {} values, {task} takes {}",
                action.len(),
                env.action_size()
            )));
        }
        let step = env.step(action);
        diff.observation = diff
            .observation
            .max(max_diff(&step.observation, &episode.observations[t]));
        diff.reward = diff.reward.max((step.reward - episode.rewards[t]).abs());
        diff.discount = diff
            .discount
            .max((step.discount - episode.discounts[t]).abs());
    }
    let physics = env.physics();
    let end = &episode.end;
    diff.state = max_diff(physics.array(Field::Qpos), &end.qpos)
        .max(max_diff(physics.array(Field::Qvel), &end.qvel))
        .max(max_diff(physics.array(Field::Act), &end.act))
        .max((physics.time() - end.time).abs());
    Ok(diff)
}
