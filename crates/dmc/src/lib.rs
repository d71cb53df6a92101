//! fragflow-dmc: twelve DeepMind Control Suite tasks re-implemented in Rust on MuJoCo's C library
//! (the build the reference tasks are defined for, 4.0.1, with dm_control 1.0.52's task files), the
//! action-scale wrapper of the paper's continuous-control experiment, and the replay of dm_control's
//! own episodes that checks them (`golden`).
//!
//! Layout: `mujoco` is the bridge (model, data, the few C calls); `rewards` dm_control's tolerance
//! shaping; `task` the task trait and names, with one module per domain under `tasks`;
//! `environment` the episode loop.

pub mod environment;
pub mod golden;
pub mod mujoco;
pub mod rewards;
pub mod task;
pub mod tasks;

pub use environment::{default_suite_dir, ActionScale, Environment, TimeStep};
pub use task::{Task, TaskError, TaskName};
