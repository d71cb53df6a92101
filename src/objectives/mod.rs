//! Training objectives on batches of complete trajectories (objectives.md §1-4): trajectory balance
//! for the GFlowNet, path consistency (trajectory soft-Q) for SQL and decoupled SQL, and the
//! reference's one-step SQL with an n-step soft backup.

//!
//! The contract, in one place ([`Objective`]): each objective's loss on a chunk of a batch of
//! complete trajectories ([`TrajectoryBatch`]), and that chunk's share of the batch's loss.

mod batch;
mod objective;
mod one_step_sql;
mod pcl;
mod trajectory_balance;

pub use batch::TrajectoryBatch;
pub use objective::Objective;
pub use one_step_sql::{one_step_sql_loss, SqlConfig};
pub use pcl::path_consistency_loss;
pub use trajectory_balance::{trajectory_balance_loss, TB_LOG_REWARD_CLAMP};
