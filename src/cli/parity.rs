//! `fragflow parity`: fragflow held against the paper's own code (issue 36), each check run by
//! a script under bench/ in the paper code's environment (../shared/reference/setup.sh builds it)
//! that uses the paper code's modules unchanged.

#[derive(Debug, clap::Subcommand)]
pub enum Check {
    /// Updates in lockstep: fragflow samples and learns; the paper code's trainer learns on the
    /// same trajectories from the same initial weights. After each update every parameter, Adam's
    /// moments and step, the EMA sampling model and log Z are compared (a table and a plot).
    Lockstep(super::parity_lockstep::Args),
    /// Both samplers from one set of trained weights (a run's EMA sampling model): length,
    /// fragments, first action, Stop, validity and reward, with chi-square and
    /// Kolmogorov-Smirnov p-values.
    Sampler(super::parity_sampler::Args),
    /// Training runs of both sides over seeds (each measured by `fragflow metrics`' code): modes,
    /// unique molecules, batch similarity, median reward and fragments at each horizon, with IQM
    /// [min, max] and Mann–Whitney p-values, and both sides' curves.
    Runs(super::parity_runs::Args),
}

pub fn run(check: Check) -> anyhow::Result<()> {
    match check {
        Check::Lockstep(args) => super::parity_lockstep::run(args),
        Check::Sampler(args) => super::parity_sampler::run(args),
        Check::Runs(args) => super::parity_runs::run(args),
    }
}
