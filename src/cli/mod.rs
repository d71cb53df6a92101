//! Subcommands of the `fragflow` binary; each file holds one, and each is a thin layer over the library.

mod assemble;
mod background_server;
mod bench;
mod bench_control;
mod bench_dashboard;
mod bench_fleet;
mod bench_objective;
mod bench_oracle;
mod bench_proxy;
mod bench_serve;
mod bench_train;
mod control;
mod database;
mod exact;
mod fragments;
mod hypergrid;
mod import;
mod input_bounds;
mod lease;
mod lines;
mod lock;
mod machine;
mod metrics;
mod modes;
mod objective;
mod output;
mod parity;
mod parity_lockstep;
mod parity_runs;
mod parity_sampler;
mod proxy;
mod proxy_install;
mod random;
mod reference;
mod report;
mod sample;
mod score;
mod serve;
mod stop;
mod study;
mod study_slurm;
mod study_submit;
mod train;
mod worker;

use clap::{Parser, Subcommand};

/// Fragment-based molecule generation: GFlowNet trajectory balance vs decoupled PCL-SQL.
#[derive(Debug, Parser)]
#[command(
    name = "fragflow",
    version = concat!(env!("CARGO_PKG_VERSION"), " (", env!("FRAGFLOW_BUILD_COMMIT"), ")"),
    about
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Sample molecules with the uniform random policy of the fragment MDP, as JSONL.
    Random(random::Args),
    /// Build molecules from JSONL trees (`frags` + `edges`) or action lists (`actions`).
    Assemble(assemble::Args),
    /// Train the generator with trajectory balance, PCL (SQL, decoupled SQL) or one-step SQL.
    Train(train::Args),
    /// Sample molecules from a training run's last checkpoint (JSONL: SMILES, reward, tree).
    Sample(sample::Args),
    /// The REST service and its dashboard: training runs, live streams, sampling, batch jobs.
    Serve(serve::Args),
    /// Execute the runs and jobs of a PostgreSQL database shared with `serve --no-execute` and
    /// other workers (leases with a heartbeat: a dead worker's runs continue elsewhere).
    Worker(worker::Args),
    /// Score molecules with the sEH proxy: canonical SMILES, raw proxy value and reward per line.
    Score(score::Args),
    /// The diverse high-reward modes (RDKit fingerprint, Tanimoto) of a JSONL file of molecules.
    Modes(modes::Args),
    /// Per-iteration metrics (modes at 0.875 and 0.9375, batch similarity, rewards, fragments,
    /// unique molecules) recomputed from a samples file, fragflow's or the paper code's, as JSONL.
    Metrics(metrics::Args),
    /// Run a study: a grid of training runs (methods × hyperparameters × seeds), J at a time;
    /// re-running it continues where it stopped.
    Study(study::Args),
    /// A study's report: report.md with its tables and PNG figures, from the runs' own files.
    Report(report::Args),
    /// Import a study's runs (metrics and summaries) into the service's database, to compare them
    /// in the dashboard.
    Import(import::Args),
    /// Measure the speed of parts of fragflow.
    #[command(subcommand)]
    Bench(bench::Target),
    /// Exact optimal policies of TB, PCL and decoupled PCL on small fragment MDPs with the sEH reward:
    /// molecule sizes, ln |A(s)| along trajectories, distance to r^β / Z (markdown tables).
    Exact(exact::Args),
    /// The paper's hypergrid experiment: SQL vs decoupled SQL vs the shortest path (CSV, PNG, table).
    Hypergrid(hypergrid::Args),
    /// Re-derive the fragment atom and bond tables with RDKit (data/fragments).
    Fragments(fragments::Args),
    /// Continuous control (SAC on DeepMind Control tasks with MuJoCo): the tasks' parity check.
    #[command(subcommand)]
    Control(control::Command),
    /// fragflow against the paper's own code (its learner and its sampler), run in that code's environment.
    #[command(subcommand)]
    Parity(parity::Check),
    /// The sEH proxy weights: install a copy into the cache (for machines without the download).
    #[command(subcommand)]
    Proxy(proxy_install::Command),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Random(args) => random::run(args),
            Command::Assemble(args) => assemble::run(args),
            Command::Train(args) => train::run(args),
            Command::Sample(args) => sample::run(args),
            Command::Score(args) => score::run(args),
            Command::Serve(args) => serve::run(args),
            Command::Worker(args) => worker::run(args),
            Command::Modes(args) => modes::run(args),
            Command::Metrics(args) => metrics::run(args),
            Command::Study(args) => study::run(args),
            Command::Report(args) => report::run(args),
            Command::Import(args) => import::run(args),
            Command::Bench(target) => bench::run(target),
            Command::Exact(args) => exact::run(args),
            Command::Hypergrid(args) => hypergrid::run(args),
            Command::Fragments(args) => fragments::run(args),
            Command::Control(command) => control::run(command),
            Command::Parity(check) => parity::run(check),
            Command::Proxy(command) => proxy_install::run(command),
        }
    }
}
