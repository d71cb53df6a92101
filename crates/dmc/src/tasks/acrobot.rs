//! acrobot-swingup: a two-link pendulum actuated at the elbow, whose tip must reach the target above.

use rand::RngCore;

use super::{norm, uniform, xmat, XZ, ZZ};
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::rewards::Tolerance;
use crate::task::{Task, TaskError};

pub struct SwingUp {
    arms: [usize; 2],
    joints: [usize; 2],
    tip: usize,
    target: usize,
}

impl SwingUp {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        let qpos = |name| {
            physics
                .id(Object::Joint, name)
                .map(|j| physics.joint(j).qpos_address)
        };
        Ok(SwingUp {
            arms: [
                physics.id(Object::Body, "upper_arm")?,
                physics.id(Object::Body, "lower_arm")?,
            ],
            joints: [qpos("shoulder")?, qpos("elbow")?],
            tip: physics.id(Object::Site, "tip")?,
            target: physics.id(Object::Site, "target")?,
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
        for joint in self.joints {
            physics.array_mut(Field::Qpos)[joint] = uniform(rng, -PI, PI);
        }
        Ok(())
    }

    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        // orientations: the arms' horizontal (xz) then vertical (zz) projections.
        out.extend(self.arms.map(|arm| xmat(physics, arm, XZ)));
        out.extend(self.arms.map(|arm| xmat(physics, arm, ZZ)));
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let target = physics.row(Field::SiteXpos, self.target);
        let tip = physics.row(Field::SiteXpos, self.tip);
        let to_target: Vec<f64> = target.iter().zip(tip).map(|(t, p)| t - p).collect();
        let radius = physics.row(Field::SiteSize, self.target)[0];
        Tolerance::bounds(0.0, radius)
            .margin(1.0)
            .of(norm(&to_target))
    }
}
