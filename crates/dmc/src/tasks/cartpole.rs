//! cartpole-swingup and cartpole-balance: a pole on a cart, swung up from hanging (swingup) or kept
//! up from near upright (balance), with the same dense reward.

use rand::RngCore;

use super::{normal, uniform, xmat, XZ, ZZ};
use crate::mujoco::{Count, Field, MujocoError, Object, Physics};
use crate::rewards::{small_control, Tolerance};
use crate::task::{Task, TaskError};

pub struct Cartpole {
    swing_up: bool,
    slider: usize,
    hinge: usize,
    /// The pole bodies (every body after the world and the cart).
    poles: std::ops::Range<usize>,
}

impl Cartpole {
    pub fn new(physics: &Physics, swing_up: bool) -> Result<Self, MujocoError> {
        let qpos = |name| {
            physics
                .id(Object::Joint, name)
                .map(|j| physics.joint(j).qpos_address)
        };
        Ok(Cartpole {
            swing_up,
            slider: qpos("slider")?,
            hinge: qpos("hinge_1")?,
            poles: 2..physics.count(Count::Nbody),
        })
    }

    fn cart_position(&self, physics: &Physics) -> f64 {
        physics.array(Field::Qpos)[self.slider]
    }
}

impl Task for Cartpole {
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        let nv = physics.count(Count::Nv);
        let qpos = physics.array_mut(Field::Qpos);
        if self.swing_up {
            qpos[self.slider] = 0.01 * normal(rng);
            qpos[self.hinge] = std::f64::consts::PI + 0.01 * normal(rng);
            for q in &mut qpos[2..nv] {
                *q = 0.1 * normal(rng);
            }
        } else {
            qpos[self.slider] = uniform(rng, -0.1, 0.1);
            for q in &mut qpos[1..nv] {
                *q = uniform(rng, -0.034, 0.034);
            }
        }
        for v in physics.array_mut(Field::Qvel) {
            *v = 0.01 * normal(rng);
        }
        Ok(())
    }

    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.push(self.cart_position(physics));
        for pole in self.poles.clone() {
            out.extend([xmat(physics, pole, ZZ), xmat(physics, pole, XZ)]);
        }
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let cosines: Vec<f64> = self.poles.clone().map(|p| xmat(physics, p, ZZ)).collect();
        let upright = cosines.iter().map(|c| (c + 1.0) / 2.0).sum::<f64>() / cosines.len() as f64;
        let centered = (1.0
            + Tolerance::default()
                .margin(2.0)
                .of(self.cart_position(physics)))
            / 2.0;
        let control = small_control(&physics.array(Field::Ctrl)[..1]);
        let velocity = Tolerance::default().margin(5.0);
        let small_velocity = physics.array(Field::Qvel)[1..]
            .iter()
            .map(|&w| velocity.of(w))
            .fold(f64::INFINITY, f64::min);
        let small_velocity = (1.0 + small_velocity) / 2.0;
        upright * control * small_velocity * centered
    }
}
