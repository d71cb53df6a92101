//! point_mass-easy: a mass in a plane driven by two actuators towards the target at the centre.

use super::norm;
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::rewards::{small_control, Tolerance};
use crate::task::Task;

pub struct Easy {
    target: usize,
    mass: usize,
}

impl Easy {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        Ok(Easy {
            target: physics.id(Object::Geom, "target")?,
            mass: physics.id(Object::Geom, "pointmass")?,
        })
    }
}

impl Task for Easy {
    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend_from_slice(physics.array(Field::Qpos));
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let target = physics.row(Field::GeomXpos, self.target);
        let mass = physics.row(Field::GeomXpos, self.mass);
        let to_target: Vec<f64> = target.iter().zip(mass).map(|(t, m)| t - m).collect();
        let size = physics.row(Field::GeomSize, self.target)[0];
        let near_target = Tolerance::bounds(0.0, size)
            .margin(size)
            .of(norm(&to_target));
        near_target * small_control(physics.array(Field::Ctrl))
    }
}
