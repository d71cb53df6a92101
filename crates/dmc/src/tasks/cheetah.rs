//! cheetah-run: a planar biped rewarded for forward speed, linearly up to 10 m/s.

use rand::RngCore;

use super::{sensor, uniform};
use crate::mujoco::{Count, Field, MujocoError, Physics};
use crate::rewards::{Sigmoid, Tolerance};
use crate::task::{Task, TaskError};

const RUN_SPEED: f64 = 10.0;

pub struct Run {
    subtree_velocity: (usize, usize),
}

impl Run {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        Ok(Run {
            subtree_velocity: physics.sensor("torso_subtreelinvel")?,
        })
    }
}

impl Task for Run {
    /// Limited joints uniform in their range, then 200 physics steps without control to let the
    /// body settle, and the clock back to 0.
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        for index in 0..physics.count(Count::Njnt) {
            let joint = physics.joint(index);
            if joint.limited {
                physics.array_mut(Field::Qpos)[joint.qpos_address] =
                    uniform(rng, joint.range[0], joint.range[1]);
            }
        }
        physics.step(200);
        physics.set_time(0.0);
        Ok(())
    }

    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend_from_slice(&physics.array(Field::Qpos)[1..]);
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    fn reward(&self, physics: &Physics) -> f64 {
        Tolerance::bounds(RUN_SPEED, f64::INFINITY)
            .margin(RUN_SPEED)
            .sigmoid(Sigmoid::Linear, 0.0)
            .of(sensor(physics, self.subtree_velocity)[0])
    }
}
