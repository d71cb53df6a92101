//! `fragflow bench objective`: molecules per second of each built-in reward component, and of a
//! multi-objective config, on one thread: SMILES in, the objective's reward out (parsing and
//! canonical SMILES included, as `fragflow score` does them), beside parsing alone; with
//! `--vs-reference`, the same components in Python RDKit on the same molecules
//! (bench/reference_objective.py) and the ratio.

use std::time::Duration;

use anyhow::Context;
use fragflow::chem::Molecule;
use fragflow::reward::{score_smiles, InputBounds, Objective, ObjectiveConfig};

use super::bench_proxy::{random_smiles, throughput};
use super::objective::ObjectiveArgs;
use super::proxy::ProxyArgs;
use super::reference::Reference;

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
    /// Also time the components in Python RDKit 2022.09 (bench/reference_objective.py, in the
    /// environment scripts/rdkit-reference.sh makes) and print the ratios.
    #[arg(long)]
    vs_reference: bool,
    /// The reference script (default: bench/reference_objective.py of this checkout).
    #[arg(long)]
    reference_script: Option<std::path::PathBuf>,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// The shipped multi-objective example, timed when no --objective is given.
const EXAMPLE: &str = include_str!("../../objectives/seh-qed-sa-mw.toml");

/// QED, SA and molecular weight together: the example's RDKit part, which the reference also times.
const RDKIT_PART: &str = "[[component]]\nname = \"qed\"\nkind = \"qed\"\n\
    [[component]]\nname = \"sa\"\nkind = \"sa\"\n[[component]]\nname = \"mw\"\nkind = \"mw\"\n";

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
    let reference = if args.vs_reference {
        Some(reference_rates(&args, &smiles)?)
    } else {
        None
    };
    let theirs = |name: &str| {
        reference
            .as_ref()
            .and_then(|r| r.get(name))
            .and_then(serde_json::Value::as_f64)
    };
    let parsing = throughput(budget, &smiles, 64, |batch| {
        for s in batch {
            let _ = Molecule::from_smiles(s).map(|m| m.canonical_smiles());
        }
    });
    println!(
        "{:<28} {:>11} {:>17} {:>14} {:>7}",
        "", "molecules/s", "µs/molecule more", "Python RDKit", "ratio"
    );
    let line = |name: &str, rate: f64, extra: Option<f64>, reference: Option<f64>| {
        let extra = extra.map_or(String::new(), |e| format!("{e:.1}"));
        let (reference, ratio) = reference.map_or((String::new(), String::new()), |r| {
            (format!("{r:.0}"), format!("{:.2}", rate / r))
        });
        println!("{name:<28} {rate:>11.0} {extra:>17} {reference:>14} {ratio:>7}");
    };
    line("parse + canonical SMILES", parsing, None, theirs("parse"));
    let time = |name: &str, reference: &str, objective: &Objective| {
        let rate = throughput(budget, &smiles, 64, |batch| {
            score_smiles(objective, batch, 64, &bounds)
                .expect("the built-in components run no external scorer");
        });
        line(
            name,
            rate,
            Some(1e6 * (1.0 / rate - 1.0 / parsing)),
            theirs(reference),
        );
    };
    for (kind, keys) in COMPONENTS {
        let text = format!("[[component]]\nname = \"{kind}\"\nkind = \"{kind}\"\n{keys}\n");
        let config = ObjectiveConfig::from_toml(&text)?;
        let loaded = config.uses_seh().then(|| proxy.load()).transpose()?;
        time(kind, kind, &Objective::new(config, loaded)?);
    }
    let rdkit_part = Objective::new(ObjectiveConfig::from_toml(RDKIT_PART)?, None)?;
    time("qed + sa + mw", "qed+sa+mw", &rdkit_part);
    let (name, config) = match args.objective.config()? {
        Some(config) => ("--objective".to_owned(), config),
        None => (
            "seh-qed-sa-mw.toml".to_owned(),
            ObjectiveConfig::from_toml(EXAMPLE)?,
        ),
    };
    let loaded = config.uses_seh().then(|| proxy.load()).transpose()?;
    time(&name, "", &Objective::new(config, loaded)?);
    println!(
        "(the seh rows have no Python RDKit figure: `fragflow bench proxy --vs-reference` times the \
         proxy against the reference's)"
    );
    Ok(())
}

/// Python RDKit's molecules/s on the same molecules, one thread.
fn reference_rates(args: &Args, smiles: &[String]) -> anyhow::Result<serde_json::Value> {
    let reference = Reference::locate(
        args.reference_script.as_deref(),
        "reference_objective.py",
        "setup_rdkit_reference.sh",
    )?;
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("smiles.txt");
    std::fs::write(&input, smiles.join("\n"))?;
    reference.run(|command| {
        command
            .arg("--smiles")
            .arg(&input)
            .args(["--seconds", &args.seconds.to_string()])
            .env("OMP_NUM_THREADS", "1")
    })
}
