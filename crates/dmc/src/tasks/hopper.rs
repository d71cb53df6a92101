//! hopper-stand: a one-legged hopper rewarded for keeping its torso 0.6–2 m above its foot, with
//! little control.

use super::sensor;
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::rewards::{small_control, Tolerance};
use crate::task::Task;

const STAND_HEIGHT: f64 = 0.6;

pub struct Stand {
    torso: usize,
    foot: usize,
    touch: [(usize, usize); 2],
}

impl Stand {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        Ok(Stand {
            torso: physics.id(Object::Body, "torso")?,
            foot: physics.id(Object::Body, "foot")?,
            touch: [physics.sensor("touch_toe")?, physics.sensor("touch_heel")?],
        })
    }
}

impl Task for Stand {
    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend_from_slice(&physics.array(Field::Qpos)[1..]);
        out.extend_from_slice(physics.array(Field::Qvel));
        for touch in self.touch {
            out.extend(sensor(physics, touch).iter().map(|t| t.ln_1p()));
        }
    }

    fn reward(&self, physics: &Physics) -> f64 {
        // The height of the torso's centre of mass above the foot's (xipos).
        let height =
            physics.row(Field::Xipos, self.torso)[2] - physics.row(Field::Xipos, self.foot)[2];
        let standing = Tolerance::bounds(STAND_HEIGHT, 2.0).of(height);
        standing * small_control(physics.array(Field::Ctrl))
    }
}
