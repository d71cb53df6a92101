//! walker-walk and walker-run: a planar walker rewarded for standing tall and upright and for
//! moving forward at 1 m/s (walk) or 8 m/s (run).

use super::{sensor, xmat, XX, XZ, ZZ};
use crate::mujoco::{Count, Field, MujocoError, Object, Physics};
use crate::rewards::{Sigmoid, Tolerance};
use crate::task::Task;

const STAND_HEIGHT: f64 = 1.2;

pub struct Walker {
    move_speed: f64,
    torso: usize,
    subtree_velocity: (usize, usize),
}

impl Walker {
    pub fn new(physics: &Physics, move_speed: f64) -> Result<Self, MujocoError> {
        Ok(Walker {
            move_speed,
            torso: physics.id(Object::Body, "torso")?,
            subtree_velocity: physics.sensor("torso_subtreelinvel")?,
        })
    }

    fn torso_height(&self, physics: &Physics) -> f64 {
        physics.row(Field::Xpos, self.torso)[2]
    }
}

impl Task for Walker {
    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        for body in 1..physics.count(Count::Nbody) {
            out.extend([xmat(physics, body, XX), xmat(physics, body, XZ)]);
        }
        out.push(self.torso_height(physics));
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let standing = Tolerance::bounds(STAND_HEIGHT, f64::INFINITY)
            .margin(STAND_HEIGHT / 2.0)
            .of(self.torso_height(physics));
        let upright = (1.0 + xmat(physics, self.torso, ZZ)) / 2.0;
        let stand = (3.0 * standing + upright) / 4.0;
        let moving = Tolerance::bounds(self.move_speed, f64::INFINITY)
            .margin(self.move_speed / 2.0)
            .sigmoid(Sigmoid::Linear, 0.5)
            .of(sensor(physics, self.subtree_velocity)[0]);
        stand * (5.0 * moving + 1.0) / 6.0
    }
}
