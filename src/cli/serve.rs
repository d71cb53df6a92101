//! `fragflow serve`: the REST service and dashboard.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use fragflow::server::{serve, ServeConfig};

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// SQLite database (created if missing).
    #[arg(long, default_value = "fragflow-data/fragflow.sqlite")]
    db: PathBuf,
    /// Where run directories (checkpoints) go.
    #[arg(long, default_value = "fragflow-data")]
    data_dir: PathBuf,
    /// Training runs and jobs executing at once (the rest queue).
    #[arg(long, default_value_t = 1)]
    max_concurrent_runs: usize,
    /// Runs queued or running at most.
    #[arg(long, default_value_t = 32)]
    max_queued_runs: usize,
    /// Bearer token for mutating requests; required when --addr is not loopback.
    #[arg(long, env = "FRAGFLOW_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Checkpoint runs every this many steps.
    #[arg(long, default_value_t = 10)]
    checkpoint_every: usize,
    /// Largest request body in bytes.
    #[arg(long, default_value_t = 1 << 20)]
    max_body_bytes: usize,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.addr.ip().is_loopback() && args.token.as_deref().is_none_or(str::is_empty) {
        anyhow::bail!(
            "--addr {} is reachable from other machines: give --token (or FRAGFLOW_TOKEN) so that \
             mutating requests need `Authorization: Bearer <token>`",
            args.addr
        );
    }
    anyhow::ensure!(
        args.max_concurrent_runs >= 1,
        "--max-concurrent-runs must be at least 1"
    );
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "fragflow=info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    tch::set_num_threads(args.proxy.threads.max(1) as i32);
    let config = ServeConfig {
        addr: args.addr,
        db: args.db,
        data_dir: args.data_dir,
        max_concurrent_runs: args.max_concurrent_runs,
        max_queued_runs: args.max_queued_runs,
        token: args.token,
        proxy: args.proxy.weights()?,
        checkpoint_every: args.checkpoint_every,
        max_body_bytes: args.max_body_bytes,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(serve(config, |addr| {
        eprintln!(
            "fragflow is serving; dashboard: http://{addr}/ (API docs: http://{addr}/api/docs)"
        );
    }))
}
