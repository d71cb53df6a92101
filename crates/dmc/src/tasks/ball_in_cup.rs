//! ball_in_cup-catch: a cup moved in the plane, with a ball on a string to swing into it.

use rand::RngCore;

use super::uniform;
use crate::mujoco::{Field, MujocoError, Object, Physics};
use crate::task::{Task, TaskError};

const MAX_ATTEMPTS: usize = 1000;

pub struct Catch {
    ball_x: usize,
    ball_z: usize,
    ball_body: usize,
    ball_geom: usize,
    target: usize,
}

impl Catch {
    pub fn new(physics: &Physics) -> Result<Self, MujocoError> {
        let qpos = |name| {
            physics
                .id(Object::Joint, name)
                .map(|j| physics.joint(j).qpos_address)
        };
        Ok(Catch {
            ball_x: qpos("ball_x")?,
            ball_z: qpos("ball_z")?,
            ball_body: physics.id(Object::Body, "ball")?,
            ball_geom: physics.id(Object::Geom, "ball")?,
            target: physics.id(Object::Site, "target")?,
        })
    }
}

impl Task for Catch {
    /// The ball anywhere in x ∈ [−0.2, 0.2], z ∈ [0.2, 0.5] where it touches nothing.
    fn initialize_episode(
        &mut self,
        physics: &mut Physics,
        rng: &mut dyn RngCore,
    ) -> Result<(), TaskError> {
        for _ in 0..MAX_ATTEMPTS {
            let qpos = physics.array_mut(Field::Qpos);
            qpos[self.ball_x] = uniform(rng, -0.2, 0.2);
            qpos[self.ball_z] = uniform(rng, 0.2, 0.5);
            physics.forward();
            if physics.contacts() == 0 {
                return Ok(());
            }
        }
        Err(TaskError::NoFreeStart {
            task: crate::TaskName::BallInCupCatch,
            attempts: MAX_ATTEMPTS,
        })
    }

    fn observe(&self, physics: &Physics, out: &mut Vec<f64>) {
        out.extend_from_slice(physics.array(Field::Qpos));
        out.extend_from_slice(physics.array(Field::Qvel));
    }

    /// 1 when the ball's centre is inside the target box shrunk by the ball's radius, in x and z.
    fn reward(&self, physics: &Physics) -> f64 {
        let target = physics.row(Field::SiteXpos, self.target);
        let ball = physics.row(Field::Xpos, self.ball_body);
        let size = physics.row(Field::SiteSize, self.target);
        let radius = physics.row(Field::GeomSize, self.ball_geom)[0];
        let inside = [(0, 0), (2, 2)]
            .iter()
            .all(|&(axis, extent)| (target[axis] - ball[axis]).abs() < size[extent] - radius);
        if inside {
            1.0
        } else {
            0.0
        }
    }
}
