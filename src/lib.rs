//! fragflow: fragment-based molecule generation, comparing GFlowNet trajectory balance with
//! path-consistency soft Q-learning under the decoupled temperature τ / max(1, ln |A(s)|).
//!
//! See ARCHITECTURE.md for a map of the modules.

pub mod chem;
pub mod control;
pub mod csv_cell;
pub mod device;
pub mod env;
pub mod exact;
pub mod execution;
pub mod models;
pub mod names;
pub mod objectives;
pub mod optim;
pub mod reward;
pub mod run_dir;
pub mod runtime;
pub mod server;
pub mod storage;
pub mod study;
pub mod tabular;
pub mod test_support;
pub mod train;
pub mod whole;
