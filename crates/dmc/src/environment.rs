//! A task on its physics as an episodic environment (dm_control's `control.Environment`), and the
//! action-scale wrapper of the paper's continuous-control experiment.

use std::path::{Path, PathBuf};

use rand::RngCore;

use crate::mujoco::{Count, Field, Physics};
use crate::task::{Task, TaskError, TaskName};

/// Where dm_control's task files are: `FRAGFLOW_DMC_SUITE`, else the dm_control the build found
/// (installed by scripts/bootstrap.sh into the user's cache).
pub fn default_suite_dir() -> PathBuf {
    std::env::var_os("FRAGFLOW_DMC_SUITE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("FRAGFLOW_DMC_SUITE_DEFAULT")))
}

/// What one agent step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeStep {
    pub observation: Vec<f64>,
    pub reward: f64,
    /// 1 unless the episode terminated; these tasks never terminate, they only reach the time limit.
    pub discount: f64,
    /// The time limit is reached: the episode is over (a truncation, bootstrapped through).
    pub last: bool,
}

pub struct Environment {
    name: TaskName,
    physics: Physics,
    task: Box<dyn Task>,
    n_sub_steps: usize,
    step_limit: usize,
    steps: usize,
}

impl Environment {
    /// The task compiled from `suite_dir/<domain>.xml`.
    pub fn new(name: TaskName, suite_dir: &Path) -> Result<Self, TaskError> {
        let physics = Physics::from_xml(&suite_dir.join(format!("{}.xml", name.domain())))?;
        let task = name.build(&physics)?;
        let timestep = physics.timestep();
        let control = name.control_timestep().unwrap_or(timestep);
        Ok(Environment {
            name,
            n_sub_steps: (control / timestep).round() as usize,
            step_limit: (name.time_limit() / control).round() as usize,
            physics,
            task,
            steps: 0,
        })
    }

    pub fn name(&self) -> TaskName {
        self.name
    }

    /// Physics steps per agent step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    /// Agent steps per episode.
    pub fn step_limit(&self) -> usize {
        self.step_limit
    }

    pub fn action_size(&self) -> usize {
        self.physics.count(Count::Nu)
    }

    pub fn observation_size(&self) -> usize {
        self.name.observation_size()
    }

    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// For setting a stored state (the golden replay); `restart` then begins an episode from it.
    pub fn physics_mut(&mut self) -> &mut Physics {
        &mut self.physics
    }

    /// A new episode from the task's start distribution, drawn from `rng`; returns the first
    /// observation. The physics is reset whole (`mj_resetData`), so an episode depends only on the
    /// draws, not on the episodes before it.
    pub fn reset(&mut self, rng: &mut dyn RngCore) -> Result<Vec<f64>, TaskError> {
        self.physics.reset();
        self.task.initialize_episode(&mut self.physics, rng)?;
        self.physics.forward();
        Ok(self.restart())
    }

    /// A new episode from the state the physics holds now (already forwarded).
    pub fn restart(&mut self) -> Vec<f64> {
        self.steps = 0;
        self.observation()
    }

    pub fn observation(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.observation_size());
        self.task.observe(&self.physics, &mut out);
        out
    }

    /// One agent step with an action in the task's own box [−1, 1]^k (MuJoCo clamps the control to
    /// the actuators' range).
    pub fn step(&mut self, action: &[f64]) -> TimeStep {
        self.physics.array_mut(Field::Ctrl).copy_from_slice(action);
        self.physics.step(self.n_sub_steps);
        self.steps += 1;
        TimeStep {
            observation: self.observation(),
            reward: self.task.reward(&self.physics),
            discount: 1.0,
            last: self.steps >= self.step_limit,
        }
    }
}

/// The agent's action box [−s, s]^k over the task's [−1, 1]^k: an agent action `a` is sent as
/// `clip(a / s, −1, 1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionScale(pub f64);

impl ActionScale {
    pub fn to_task(self, action: &[f64]) -> Vec<f64> {
        action
            .iter()
            .map(|a| (a / self.0).clamp(-1.0, 1.0))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    #[test]
    fn scaled_actions_are_divided_and_clipped() {
        let scale = ActionScale(0.25);
        assert_eq!(scale.to_task(&[0.125, -0.25, 1.0]), vec![0.5, -1.0, 1.0]);
        assert_eq!(ActionScale(4.0).to_task(&[-2.0]), vec![-0.5]);
    }

    #[test]
    fn every_task_resets_steps_and_ends_at_its_time_limit() {
        let suite = default_suite_dir();
        for name in TaskName::ALL {
            let mut env = Environment::new(name, &suite).unwrap();
            let first = env.reset(&mut rng(7)).unwrap();
            assert_eq!(first.len(), name.observation_size(), "{name}");
            assert!(first.iter().all(|x| x.is_finite()), "{name}");
            assert_eq!(env.step_limit(), 1000, "{name}");
            let zero = vec![0.0; env.action_size()];
            let step = env.step(&zero);
            assert!(
                (0.0..=1.0).contains(&step.reward),
                "{name}: {}",
                step.reward
            );
            assert!(!step.last);
        }
        // The same draws give the same start state, whatever came before; others another one.
        let mut env = Environment::new(TaskName::CartpoleSwingup, &suite).unwrap();
        let first = env.reset(&mut rng(3)).unwrap();
        env.step(&[1.0]);
        assert_ne!(env.reset(&mut rng(4)).unwrap(), first);
        assert_eq!(env.reset(&mut rng(3)).unwrap(), first);
    }

    #[test]
    fn an_episode_is_last_after_its_step_limit() {
        let mut env = Environment::new(TaskName::PointMassEasy, &default_suite_dir()).unwrap();
        env.reset(&mut rng(1)).unwrap();
        let zero = vec![0.0; env.action_size()];
        let lasts: Vec<bool> = (0..env.step_limit())
            .map(|_| env.step(&zero).last)
            .collect();
        assert_eq!(lasts.iter().filter(|&&l| l).count(), 1);
        assert!(lasts[lasts.len() - 1]);
    }
}
