//! Continuous control: soft actor-critic on DeepMind Control tasks (fragflow-dmc, on MuJoCo) whose
//! action box is rescaled to [−s, s]^k, with the usual and the decoupled temperature, fixed or
//! learned — the paper's third experiment (spec: continuous-control).
//!
//! `temperature` holds the entropy bounds and the four regimes; `networks` the critics and the
//! squashed Gaussian actor; `replay` the buffer; `sac` one agent and its update, with `fused` its
//! CPU form with the gradients written out; `config` and `run` a whole run with its checkpoints and
//! metrics.

pub mod config;
pub mod fused;
pub mod hyperparameters;
pub mod networks;
pub mod replay;
pub mod run;
pub mod sac;
pub mod temperature;

pub use config::{ControlConfig, Update};
pub use run::{saved_state, ControlRun, EpochMetrics, Outcome, RunError};
pub use temperature::Regime;
