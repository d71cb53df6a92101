//! reacher-easy: a two-link planar arm whose finger must touch a randomly placed target of radius
//! 0.05.

use rand::RngCore;

use super::{norm, randomize_limited_and_rotational_joints, uniform};
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::rewards::Tolerance;
use crate::task::{Task, TaskError};

const BIG_TARGET: f64 = 0.05;

pub struct Easy {
    target: usize,
    finger: usize,
}

impl Easy {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        Ok(Easy {
            target: physics.id(Object::Geom, "target")?,
            finger: physics.id(Object::Geom, "finger")?,
        })
    }

    fn finger_to_target(&self, physics: &Physics) -> [f64; 2] {
        let target = physics.row(Field::GeomXpos, self.target);
        let finger = physics.row(Field::GeomXpos, self.finger);
        [target[0] - finger[0], target[1] - finger[1]]
    }
}

impl Task for Easy {
    /// The target's size, random joint angles, and the target at a random angle and a radius
    /// uniform in [0.05, 0.2] (model fields: they stay until the next reset).
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        physics.row_mut(Field::GeomSize, self.target)[0] = BIG_TARGET;
        randomize_limited_and_rotational_joints(physics, rng);
        let angle = uniform(rng, 0.0, 2.0 * std::f64::consts::PI);
        let radius = uniform(rng, 0.05, 0.20);
        let position = physics.row_mut(Field::GeomPos, self.target);
        position[0] = radius * angle.sin();
        position[1] = radius * angle.cos();
        Ok(())
    }

    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend_from_slice(physics.array(Field::Qpos));
        out.extend(self.finger_to_target(physics));
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let radii = physics.row(Field::GeomSize, self.target)[0]
            + physics.row(Field::GeomSize, self.finger)[0];
        Tolerance::bounds(0.0, radii).of(norm(&self.finger_to_target(physics)))
    }
}
