//! One module per domain, each re-implementing its dm_control task from the suite's definitions;
//! here the helpers they share (dm_control's `mujoco.Physics` accessors and reset randomisers).

pub mod acrobot;
pub mod ball_in_cup;
pub mod cartpole;
pub mod cheetah;
pub mod finger;
pub mod hopper;
pub mod pendulum;
pub mod point_mass;
pub mod reacher;
pub mod walker;

use rand::{Rng, RngCore};
use rand_distr::StandardNormal;

use crate::mujoco::{Count, Field, JointType, Physics};

/// Entries of a 3 × 3 orientation matrix (`xmat`), row-major, by dm_control's names.
pub(crate) const XX: usize = 0;
pub(crate) const XZ: usize = 2;
pub(crate) const ZZ: usize = 8;

/// `physics.named.data.xmat[body, entry]`.
pub(crate) fn xmat(physics: &Physics, body: usize, entry: usize) -> f64 {
    physics.row(Field::Xmat, body)[entry]
}

/// A sensor's values in `sensordata`.
pub(crate) fn sensor(physics: &Physics, (address, size): (usize, usize)) -> &[f64] {
    &physics.array(Field::Sensordata)[address..address + size]
}

/// `np.linalg.norm` of a short vector.
pub(crate) fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

pub(crate) fn uniform(rng: &mut dyn RngCore, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.gen::<f64>()
}

pub(crate) fn normal(rng: &mut dyn RngCore) -> f64 {
    rng.sample(StandardNormal)
}

/// dm_control's `randomize_limited_and_rotational_joints`: limited hinges and slides uniform in their
/// range, unlimited hinges uniform in [−π, π], ball joints a uniform rotation (within the limit
/// angle if limited), a free joint's orientation a normalised uniform quaternion (its position is
/// kept).
pub(crate) fn randomize_limited_and_rotational_joints(
    physics: &mut Physics,
    rng: &mut dyn RngCore,
) {
    use std::f64::consts::PI;
    for index in 0..physics.count(Count::Njnt) {
        let joint = physics.joint(index);
        let qpos = &mut physics.array_mut(Field::Qpos)[joint.qpos_address..];
        match (joint.kind, joint.limited) {
            (JointType::Hinge | JointType::Slide, true) => {
                qpos[0] = uniform(rng, joint.range[0], joint.range[1])
            }
            (JointType::Hinge, false) => qpos[0] = uniform(rng, -PI, PI),
            (JointType::Ball, true) => {
                let axis = [normal(rng), normal(rng), normal(rng)];
                let length = norm(&axis);
                let angle = uniform(rng, 0.0, joint.range[1]);
                let (sin, cos) = (angle / 2.0).sin_cos();
                qpos[0] = cos;
                for (q, a) in qpos[1..4].iter_mut().zip(axis) {
                    *q = a / length * sin;
                }
            }
            (JointType::Ball, false) => {
                let quat = [normal(rng), normal(rng), normal(rng), normal(rng)];
                let length = norm(&quat);
                for (q, v) in qpos[..4].iter_mut().zip(quat) {
                    *q = v / length;
                }
            }
            (JointType::Free, _) => {
                let quat = [rng.gen::<f64>(), rng.gen(), rng.gen(), rng.gen()];
                let length = norm(&quat);
                for (q, v) in qpos[3..7].iter_mut().zip(quat) {
                    *q = v / length;
                }
            }
            (JointType::Slide, false) => {}
        }
    }
}
