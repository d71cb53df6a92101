//! pendulum-swingup: swing a torque-limited pole up and hold it within 8° of vertical.

use rand::RngCore;

use super::{uniform, xmat, XZ, ZZ};
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::rewards::Tolerance;
use crate::task::{Task, TaskError};

pub struct SwingUp {
    pole: usize,
    hinge_qpos: usize,
    hinge_dof: usize,
}

impl SwingUp {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        let hinge = physics.joint(physics.id(Object::Joint, "hinge")?);
        Ok(SwingUp {
            pole: physics.id(Object::Body, "pole")?,
            hinge_qpos: hinge.qpos_address,
            hinge_dof: hinge.dof_address,
        })
    }
}

impl Task for SwingUp {
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        use std::f64::consts::PI;
        physics.array_mut(Field::Qpos)[self.hinge_qpos] = uniform(rng, -PI, PI);
        Ok(())
    }

    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend([
            xmat(physics, self.pole, ZZ),
            xmat(physics, self.pole, XZ),
            physics.array(Field::Qvel)[self.hinge_dof],
        ]);
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let cosine_bound = 8f64.to_radians().cos();
        Tolerance::bounds(cosine_bound, 1.0).of(xmat(physics, self.pole, ZZ))
    }
}
