//! `fragflow serve`: the REST service and dashboard.

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

use anyhow::Context;
use fragflow::reward::default_cache_path;
use fragflow::server::{serve, ServeConfig};

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where to listen: IP:PORT, [IPv6]:PORT or HOST:PORT (e.g. localhost:8080; a host name is
    /// resolved once, at start, to its first address).
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
    #[command(flatten)]
    database: super::database::DatabaseArgs,
    /// Where run directories (checkpoints) go.
    #[arg(long, default_value = "fragflow-data")]
    data_dir: PathBuf,
    /// Training runs executing at once (the rest queue).
    #[arg(long, default_value_t = 1)]
    max_concurrent_runs: usize,
    /// Score and evaluate jobs executing at once, beside the runs (the rest queue).
    #[arg(long, default_value_t = 1)]
    max_concurrent_jobs: usize,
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
    /// Take objectives with external scorers (README "External scorers"): a `command` component
    /// runs the program it names, on this machine, as this process's user; an `http` one sends
    /// molecules (and a FRAGFLOW_SCORER_* variable's token) to the host it names. Only for a
    /// service whose token holders may do that.
    #[arg(long)]
    allow_external_scorers: bool,
    /// Serve the API and dashboard only: `fragflow worker` processes on the same PostgreSQL
    /// database execute the runs and jobs (needs --db postgres://...).
    #[arg(long)]
    no_execute: bool,
    /// On PostgreSQL: seconds a run or job stays claimed without a heartbeat; after that another
    /// worker takes it over (the heartbeat renews it every 0.5 s).
    #[arg(long, default_value_t = fragflow::server::DEFAULT_LEASE.as_secs_f64())]
    lease_seconds: f64,
    #[command(flatten)]
    input: super::input_bounds::InputBoundArgs,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// The address to listen on: an IP address with its port, or a host name resolved now (the first
/// address it resolves to).
fn resolve(addr: &str) -> anyhow::Result<SocketAddr> {
    if let Ok(a) = addr.parse() {
        return Ok(a);
    }
    let Some((host, port)) = addr.rsplit_once(':') else {
        anyhow::bail!("--addr {addr}: expected IP:PORT, [IPv6]:PORT or HOST:PORT");
    };
    anyhow::ensure!(
        port.parse::<u16>().is_ok(),
        "--addr {addr}: the port {port:?} is not a number from 0 to 65535"
    );
    addr.to_socket_addrs()
        .with_context(|| {
            format!(
                "--addr {addr}: the host name {host:?} does not resolve on this machine (it is \
                 looked up in /etc/hosts and DNS); give an address such as 127.0.0.1:{port} or \
                 [::1]:{port}"
            )
        })?
        .next()
        .with_context(|| format!("--addr {addr}: the host name {host:?} resolves to no address"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let addr = resolve(&args.addr)?;
    if let Some(token) = &args.token {
        anyhow::ensure!(
            !token.trim().is_empty() && token.trim() == token,
            "--token (or FRAGFLOW_TOKEN) must be a non-empty token without surrounding whitespace"
        );
    }
    if !addr.ip().is_loopback() && args.token.is_none() {
        anyhow::bail!(
            "--addr {} is reachable from other machines: give --token (or FRAGFLOW_TOKEN) so that \
             mutating requests need `Authorization: Bearer <token>`",
            args.addr
        );
    }
    anyhow::ensure!(
        args.max_concurrent_runs >= 1 && args.max_concurrent_jobs >= 1,
        "--max-concurrent-runs and --max-concurrent-jobs must be at least 1"
    );
    super::output::init_logging();
    tch::set_num_threads(args.proxy.threads.max(1) as i32);
    let device = args.proxy.device()?;
    // Without weights the service still starts: it says what is missing and takes an upload.
    let proxy = args.proxy.weights().map_err(|e| format!("{e:#}"));
    let config = ServeConfig {
        addr,
        db: args.database.db,
        data_dir: args.data_dir,
        max_concurrent_runs: args.max_concurrent_runs,
        max_concurrent_jobs: args.max_concurrent_jobs,
        max_queued_runs: args.max_queued_runs,
        threads: args.proxy.threads.max(1),
        device,
        token: args.token,
        proxy,
        proxy_cache: default_cache_path(),
        checkpoint_every: args.checkpoint_every,
        max_body_bytes: args.max_body_bytes,
        execute: !args.no_execute,
        lease: super::lease::lease_duration(args.lease_seconds)?,
        input: args.input.bounds()?,
        allow_external: args.allow_external_scorers,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(serve(config, |addr| {
        eprintln!(
            "fragflow is serving; dashboard: http://{addr}/ (API docs: http://{addr}/api/docs)"
        );
    }))
}
