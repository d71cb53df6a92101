//! `fragflow bench`: the benchmarks (proxy, train, serve), each printing its figures and, where
//! asked, the reference's on the same work in the same run.

use std::time::{Duration, Instant};

use fragflow::env::{random_trajectory, FragmentMdp, MoleculeBuilder, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

#[derive(Debug, clap::Subcommand)]
pub enum Target {
    /// sEH proxy molecules/s in batches, with and without featurisation, and one-molecule latency.
    Proxy(super::bench_proxy::Args),
    /// Molecules/s of each built-in reward component and of a multi-objective config, one thread.
    Objective(super::bench_objective::Args),
    /// Seconds per training iteration (sample / reward / learn) and trajectories/s.
    Train(super::bench_train::Args),
    /// Training against a fake external scorer of fixed latency: iterations/s and the scorer's
    /// utilisation, with and without overlap (pipeline) and cache.
    Oracle(super::bench_oracle::Args),
    /// The service under load: SSE clients on a streaming run plus molecule requests; latencies.
    Serve(super::bench_serve::Args),
    /// The dashboard with 50 runs: bytes and time to its first meaningful paint.
    Dashboard(super::bench_dashboard::Args),
    /// Scaling out: an iteration's database write on SQLite and PostgreSQL, and iterations/s with
    /// 1 and 2 workers on PostgreSQL (scaling efficiency).
    Fleet(super::bench_fleet::Args),
    /// SAC environment steps/s with one update per step on one thread, split into acting, physics,
    /// replay, critic, actor and temperature; optionally against the JAX reference.
    Control(super::bench_control::Args),
    /// Random-rollout states/s and tree → canonical SMILES molecules/s, on one thread and on all.
    Env {
        /// Seconds to spend on each measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
}

pub fn run(target: Target) -> anyhow::Result<()> {
    match target {
        Target::Env { seconds } => bench_env(Duration::from_secs_f64(seconds)),
        Target::Proxy(args) => super::bench_proxy::run(args),
        Target::Objective(args) => super::bench_objective::run(args),
        Target::Train(args) => super::bench_train::run(args),
        Target::Oracle(args) => super::bench_oracle::run(args),
        Target::Serve(args) => super::bench_serve::run(args),
        Target::Dashboard(args) => super::bench_dashboard::run(args),
        Target::Fleet(args) => super::bench_fleet::run(args),
        Target::Control(args) => super::bench_control::run(args),
    }
}

fn bench_env(budget: Duration) -> anyhow::Result<()> {
    let mdp = FragmentMdp::bengio2021();
    let threads = rayon::current_num_threads();
    println!(
        "fragflow bench env ({threads} threads available, {:.1} s per figure)",
        budget.as_secs_f64()
    );

    let rollouts = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let start = Instant::now();
        let (mut states, mut terminals) = (0usize, Vec::new());
        while start.elapsed() < budget {
            let traj = random_trajectory(&mdp, &mut rng);
            states += traj.states.len();
            terminals.push(traj.terminal().clone());
        }
        (states, terminals, start.elapsed())
    };
    let (states, terminals, took) = rollouts(0);
    let one = states as f64 / took.as_secs_f64();
    println!(
        "random rollout, 1 thread      {one:>12.0} states/s  ({} trajectories)",
        terminals.len()
    );
    let runs: Vec<_> = (0..threads as u64).into_par_iter().map(rollouts).collect();
    let all: f64 = runs
        .iter()
        .map(|(s, _, t)| *s as f64 / t.as_secs_f64())
        .sum();
    println!(
        "random rollout, {threads} threads     {all:>12.0} states/s  ({:.2}x)",
        all / one
    );

    let builder = MoleculeBuilder::new(mdp.library())?;
    let assemble = |builder: &MoleculeBuilder, trees: &[State]| {
        let start = Instant::now();
        let mut done = 0usize;
        for tree in trees.iter().cycle() {
            if start.elapsed() >= budget {
                break;
            }
            builder.canonical_smiles(tree)?;
            done += 1;
        }
        anyhow::Ok(done as f64 / start.elapsed().as_secs_f64())
    };
    let one = assemble(&builder, &terminals)?;
    println!("assemble + canonical SMILES, 1 thread  {one:>8.0} molecules/s");
    let all: f64 = (0..threads)
        .into_par_iter()
        .map(|_| assemble(&MoleculeBuilder::new(mdp.library())?, &terminals))
        .collect::<anyhow::Result<Vec<f64>>>()?
        .iter()
        .sum();
    println!(
        "assemble + canonical SMILES, {threads} threads {all:>8.0} molecules/s  ({:.2}x)",
        all / one
    );
    Ok(())
}
