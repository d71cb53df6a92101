//! Where runs and jobs execute: the threads that train and score (`executor`, on run and job
//! `slots`), the worker loop that claims them from a shared PostgreSQL database (`worker`, also the
//! `fragflow worker` process), and which of the two the service uses (`place`). No HTTP here: the
//! service's handlers call these, and these report through the database and a broadcast of run ids.

mod executor;
mod orphans;
mod place;
mod shutdown;
mod slots;
mod weights;
mod worker;

pub use executor::{delete_run, Capacity, Executor, LeaseHolder, WorkSettings};
pub use orphans::requeue_orphans;
pub use place::Execution;
pub use shutdown::shutdown_signal;
pub use weights::{ProxyStatus, ProxyWeights, WeightsMissing, FIX};
pub use worker::{lease_owner, work, Worker, WorkerConfig};
