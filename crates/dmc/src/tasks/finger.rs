//! finger-spin: a two-link finger rewarded while it spins the free body on the hinge faster than
//! 15 rad/s (clockwise).

use rand::RngCore;

use super::{randomize_limited_and_rotational_joints, sensor};
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::task::{Task, TaskError};

const SPIN_VELOCITY: f64 = 15.0;
const MAX_ATTEMPTS: usize = 1000;

pub struct Spin {
    hinge_dof: usize,
    proximal: (usize, usize),
    distal: (usize, usize),
    tip: (usize, usize),
    spinner: (usize, usize),
    velocities: [(usize, usize); 3],
    touch: [(usize, usize); 2],
}

impl Spin {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        Ok(Spin {
            hinge_dof: physics
                .joint(physics.id(Object::Joint, "hinge")?)
                .dof_address,
            proximal: physics.sensor("proximal")?,
            distal: physics.sensor("distal")?,
            tip: physics.sensor("tip")?,
            spinner: physics.sensor("spinner")?,
            velocities: [
                physics.sensor("proximal_velocity")?,
                physics.sensor("distal_velocity")?,
                physics.sensor("hinge_velocity")?,
            ],
            touch: [physics.sensor("touchtop")?, physics.sensor("touchbottom")?],
        })
    }
}

impl Task for Spin {
    /// The hinge's damping lowered to 0.03, then random joint angles until no geoms touch.
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        physics.array_mut(Field::DofDamping)[self.hinge_dof] = 0.03;
        for _ in 0..MAX_ATTEMPTS {
            randomize_limited_and_rotational_joints(physics, rng);
            physics.forward();
            if physics.contacts() == 0 {
                return Ok(());
            }
        }
        Err(TaskError::NoFreeStart {
            task: crate::TaskName::FingerSpin,
            attempts: MAX_ATTEMPTS,
        })
    }

    /// position: the two joint angles and the tip relative to the spinner (x, z); velocity: the
    /// joints' and the hinge's; touch: log(1 + force) of the two fingertip sensors.
    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend_from_slice(sensor(physics, self.proximal));
        out.extend_from_slice(sensor(physics, self.distal));
        let tip = sensor(physics, self.tip);
        let spinner = sensor(physics, self.spinner);
        out.extend([tip[0] - spinner[0], tip[2] - spinner[2]]);
        for velocity in self.velocities {
            out.extend_from_slice(sensor(physics, velocity));
        }
        for touch in self.touch {
            out.extend(sensor(physics, touch).iter().map(|t| t.ln_1p()));
        }
    }

    fn reward(&self, physics: &Physics) -> f64 {
        let hinge_velocity = sensor(physics, self.velocities[2])[0];
        if hinge_velocity <= -SPIN_VELOCITY {
            1.0
        } else {
            0.0
        }
    }
}
