//! `fragflow worker`: executes the runs and jobs of a PostgreSQL database shared with
//! `fragflow serve --no-execute` and other workers.

use std::path::PathBuf;

use fragflow::execution::{work, WorkerConfig};
use fragflow::server::DEFAULT_LEASE;
use fragflow::storage::Database;

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The shared database: postgres://user[:password]@host[:port]/database.
    #[arg(long, env = "FRAGFLOW_DB", hide_env_values = true)]
    db: Database,
    /// The data directory every API server and worker shares (runs' checkpoints are under runs/).
    #[arg(long, default_value = "fragflow-data")]
    data_dir: PathBuf,
    /// Training runs this worker executes at once.
    #[arg(long, default_value_t = 1)]
    slots: usize,
    /// Score and evaluate jobs this worker executes at once, beside its runs.
    #[arg(long, default_value_t = 1)]
    job_slots: usize,
    /// Checkpoint runs every this many steps.
    #[arg(long, default_value_t = 10)]
    checkpoint_every: usize,
    /// Seconds a claim lasts without a heartbeat; after that another worker takes the work over.
    #[arg(long, default_value_t = DEFAULT_LEASE.as_secs_f64())]
    lease_seconds: f64,
    #[command(flatten)]
    input: super::input_bounds::InputBoundArgs,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.slots >= 1 && args.job_slots >= 1,
        "--slots and --job-slots must be at least 1"
    );
    super::output::init_logging();
    tch::set_num_threads(args.proxy.threads.max(1) as i32);
    let config = WorkerConfig {
        db: args.db,
        data_dir: args.data_dir,
        capacity: fragflow::execution::Capacity {
            runs: args.slots,
            jobs: args.job_slots,
        },
        device: args.proxy.device()?,
        proxy: args.proxy.weights()?,
        work: fragflow::execution::WorkSettings {
            checkpoint_every: args.checkpoint_every,
            input: args.input.bounds()?,
        },
        lease: super::lease::lease_duration(args.lease_seconds)?,
    };
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(work(config))
}
