//! The twelve tasks: what a task is (reset distribution, observation, reward) and their names.

use std::fmt;
use std::str::FromStr;

use rand::RngCore;

use crate::mujoco::{MujocoError, Physics};
use crate::tasks;

/// One DeepMind Control task on its domain's physics. Each implementation resolves the names it
/// reads (bodies, sites, sensors) once, when it is built for a model.
pub trait Task: Send {
    /// The task's part of a reset, between `mj_resetData` and the `mj_forward` that ends it. By
    /// default every limited or rotational joint starts at random, as hopper, point_mass and
    /// walker do.
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        tasks::randomize_limited_and_rotational_joints(physics, rng);
        Ok(())
    }

    /// Appends the flattened observation (the observation dict's values in its key order, each in
    /// C order) to `out`.
    fn observe(&self, physics: &Physics, out: &mut Vec<f64>);

    fn reward(&self, physics: &Physics) -> f64;
}

#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    #[error("{task}: no collision-free start state after {attempts} attempts")]
    NoFreeStart { task: TaskName, attempts: usize },
    #[error(
        "unknown task {0:?}; the tasks are {list}",
        list = TaskName::ALL.map(|t| t.to_string()).join(", ")
    )]
    Unknown(String),
}

/// The suite's tasks that fragflow implements, named `<domain>-<task>` as in dm_control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TaskName {
    CartpoleSwingup,
    CartpoleBalance,
    PendulumSwingup,
    AcrobotSwingup,
    CheetahRun,
    WalkerWalk,
    WalkerRun,
    HopperStand,
    ReacherEasy,
    FingerSpin,
    BallInCupCatch,
    PointMassEasy,
}

impl TaskName {
    pub const ALL: [TaskName; 12] = [
        TaskName::CartpoleSwingup,
        TaskName::CartpoleBalance,
        TaskName::PendulumSwingup,
        TaskName::AcrobotSwingup,
        TaskName::CheetahRun,
        TaskName::WalkerWalk,
        TaskName::WalkerRun,
        TaskName::HopperStand,
        TaskName::ReacherEasy,
        TaskName::FingerSpin,
        TaskName::BallInCupCatch,
        TaskName::PointMassEasy,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            TaskName::CartpoleSwingup => "cartpole-swingup",
            TaskName::CartpoleBalance => "cartpole-balance",
            TaskName::PendulumSwingup => "pendulum-swingup",
            TaskName::AcrobotSwingup => "acrobot-swingup",
            TaskName::CheetahRun => "cheetah-run",
            TaskName::WalkerWalk => "walker-walk",
            TaskName::WalkerRun => "walker-run",
            TaskName::HopperStand => "hopper-stand",
            TaskName::ReacherEasy => "reacher-easy",
            TaskName::FingerSpin => "finger-spin",
            TaskName::BallInCupCatch => "ball_in_cup-catch",
            TaskName::PointMassEasy => "point_mass-easy",
        }
    }

    /// The domain: the stem of its MJCF file in dm_control/suite.
    pub fn domain(self) -> &'static str {
        let name = self.as_str();
        &name[..name.find('-').unwrap_or(name.len())]
    }

    /// Seconds per agent step (`control_timestep`); `None` is one physics step.
    pub fn control_timestep(self) -> Option<f64> {
        match self {
            TaskName::WalkerWalk | TaskName::WalkerRun => Some(0.025),
            TaskName::HopperStand | TaskName::FingerSpin | TaskName::BallInCupCatch => Some(0.02),
            _ => None,
        }
    }

    /// The episode length in seconds (`time_limit`); every task's episode is 1,000 agent steps.
    pub fn time_limit(self) -> f64 {
        match self {
            TaskName::CartpoleSwingup
            | TaskName::CartpoleBalance
            | TaskName::AcrobotSwingup
            | TaskName::CheetahRun => 10.0,
            TaskName::WalkerWalk | TaskName::WalkerRun => 25.0,
            _ => 20.0,
        }
    }

    /// The observation dict's keys and their flattened sizes, in order.
    pub fn observation_keys(self) -> &'static [(&'static str, usize)] {
        match self {
            TaskName::CartpoleSwingup | TaskName::CartpoleBalance => {
                &[("position", 3), ("velocity", 2)]
            }
            TaskName::PendulumSwingup => &[("orientation", 2), ("velocity", 1)],
            TaskName::AcrobotSwingup => &[("orientations", 4), ("velocity", 2)],
            TaskName::CheetahRun => &[("position", 8), ("velocity", 9)],
            TaskName::WalkerWalk | TaskName::WalkerRun => {
                &[("orientations", 14), ("height", 1), ("velocity", 9)]
            }
            TaskName::HopperStand => &[("position", 6), ("velocity", 7), ("touch", 2)],
            TaskName::ReacherEasy => &[("position", 2), ("to_target", 2), ("velocity", 2)],
            TaskName::FingerSpin => &[("position", 4), ("velocity", 3), ("touch", 2)],
            TaskName::BallInCupCatch => &[("position", 4), ("velocity", 4)],
            TaskName::PointMassEasy => &[("position", 2), ("velocity", 2)],
        }
    }

    pub fn observation_size(self) -> usize {
        self.observation_keys().iter().map(|(_, n)| n).sum()
    }

    /// The task, with its names resolved in `physics` (compiled from its domain's file).
    pub fn build(self, physics: &Physics) -> Result<Box<dyn Task>, MujocoError> {
        Ok(match self {
            TaskName::CartpoleSwingup => Box::new(tasks::cartpole::Cartpole::new(physics, true)?),
            TaskName::CartpoleBalance => Box::new(tasks::cartpole::Cartpole::new(physics, false)?),
            TaskName::PendulumSwingup => Box::new(tasks::pendulum::SwingUp::new(physics)?),
            TaskName::AcrobotSwingup => Box::new(tasks::acrobot::SwingUp::new(physics)?),
            TaskName::CheetahRun => Box::new(tasks::cheetah::Run::new(physics)?),
            TaskName::WalkerWalk => Box::new(tasks::walker::Walker::new(physics, 1.0)?),
            TaskName::WalkerRun => Box::new(tasks::walker::Walker::new(physics, 8.0)?),
            TaskName::HopperStand => Box::new(tasks::hopper::Stand::new(physics)?),
            TaskName::ReacherEasy => Box::new(tasks::reacher::Easy::new(physics)?),
            TaskName::FingerSpin => Box::new(tasks::finger::Spin::new(physics)?),
            TaskName::BallInCupCatch => Box::new(tasks::ball_in_cup::Catch::new(physics)?),
            TaskName::PointMassEasy => Box::new(tasks::point_mass::Easy::new(physics)?),
        })
    }
}

impl fmt::Display for TaskName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TaskName {
    type Err = TaskError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TaskName::ALL
            .into_iter()
            .find(|t| t.as_str() == s)
            .ok_or_else(|| TaskError::Unknown(s.to_owned()))
    }
}

impl serde::Serialize for TaskName {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for TaskName {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_domains_are_file_stems() {
        for task in TaskName::ALL {
            assert_eq!(task.as_str().parse::<TaskName>().unwrap(), task);
        }
        assert_eq!(TaskName::BallInCupCatch.domain(), "ball_in_cup");
        assert_eq!(TaskName::PointMassEasy.domain(), "point_mass");
        assert!("cartpole-swing".parse::<TaskName>().is_err());
    }

    #[test]
    fn every_episode_is_a_thousand_steps() {
        for (task, timestep) in [
            (TaskName::CartpoleSwingup, 0.01),
            (TaskName::PendulumSwingup, 0.02),
            (TaskName::CheetahRun, 0.01),
            (TaskName::WalkerRun, 0.0025),
            (TaskName::FingerSpin, 0.01),
        ] {
            let control = task.control_timestep().unwrap_or(timestep);
            assert_eq!((task.time_limit() / control).round(), 1000.0, "{task}");
        }
    }
}
