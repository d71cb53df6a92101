//! `fragflow bench objective`: molecules per second of each built-in reward component, and of a
//! multi-objective config, on one thread: SMILES in, the objective's reward out (parsing and
//! canonical SMILES included, as `fragflow score` does them), beside parsing alone.

use std::time::{Duration, Instant};

use anyhow::Context;
use fragflow::chem::Molecule;
use fragflow::reward::{score_smiles, InputBounds, Objective, ObjectiveConfig};

use super::bench_proxy::{random_smiles, throughput};
use super::objective::ObjectiveArgs;
use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Molecules (from the uniform random policy, seed 0).
    #[arg(long, default_value_t = 512)]
    molecules: usize,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// The multi-objective config to time (default: objectives/seh-qed-sa-mw.toml, built in).
    #[command(flatten)]
    objective: ObjectiveArgs,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// The shipped multi-objective example, timed when no --objective is given.
const EXAMPLE: &str = include_str!("../../objectives/seh-qed-sa-mw.toml");

/// One component of each built-in kind, with what its kind needs.
const COMPONENTS: [(&str, &str); 12] = [
    ("seh", ""),
    ("qed", ""),
    ("sa", ""),
    ("mw", ""),
    ("logp", ""),
    ("tpsa", ""),
    ("hbd", ""),
    ("hba", ""),
    ("rotatable_bonds", ""),
    ("rings", ""),
    (
        "similarity",
        "smiles = [\"CC(=O)Oc1ccccc1C(=O)O\", \"c1ccc2[nH]ccc2c1\"]",
    ),
    (
        "substructure",
        "require = [\"[#7]\"]\nforbid = [\"[N+](=O)[O-]\"]",
    ),
];

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.molecules >= 1, "--molecules must be at least 1");
    // One thread everywhere: rayon's (parsing, RDKit's components) and libtorch's (the proxy).
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .context("setting up the thread pool")?;
    let mut proxy = args.proxy.clone();
    proxy.threads = 1;
    let budget = Duration::from_secs_f64(args.seconds);
    let smiles = random_smiles(args.molecules)?;
    let bounds = InputBounds::default();
    println!(
        "{} molecules of the uniform random policy, one thread, {:.1} s per measurement",
        smiles.len(),
        args.seconds
    );
    let parsing = throughput(budget, &smiles, 64, |batch| {
        for s in batch {
            let _ = Molecule::from_smiles(s).map(|m| m.canonical_smiles());
        }
    });
    println!(
        "{:<28} {:>10.0} molecules/s",
        "parse + canonical SMILES", parsing
    );
    println!(
        "{:<28} {:>10} {:>16}",
        "objective", "molecules/s", "µs/molecule more"
    );
    let time = |name: &str, objective: &Objective| {
        let rate = throughput(budget, &smiles, 64, |batch| {
            score_smiles(objective, batch, 64, &bounds);
        });
        println!(
            "{name:<28} {rate:>10.0} {:>16.1}",
            1e6 * (1.0 / rate - 1.0 / parsing)
        );
    };
    for (kind, keys) in COMPONENTS {
        let text = format!("[[component]]\nname = \"{kind}\"\nkind = \"{kind}\"\n{keys}\n");
        let config = ObjectiveConfig::from_toml(&text)?;
        let loaded = config.uses_seh().then(|| proxy.load()).transpose()?;
        time(kind, &Objective::new(config, loaded)?);
    }
    let (name, config) = match args.objective.config()? {
        Some(config) => ("--objective".to_owned(), config),
        None => (
            "seh-qed-sa-mw.toml".to_owned(),
            ObjectiveConfig::from_toml(EXAMPLE)?,
        ),
    };
    let loaded = config.uses_seh().then(|| proxy.load()).transpose()?;
    let start = Instant::now();
    let objective = Objective::new(config, loaded)?;
    time(&name, &objective);
    println!(
        "(building that objective took {:.2} s: the proxy's weights and the SA table, once per process)",
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
