//! `fragflow bench proxy`: the sEH proxy's throughput and latency, and optionally the same work done the
//! reference's way (bench/reference_proxy.py: PyTorch Geometric, per-edge edge network) in the same run.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use fragflow::chem::Molecule;
use fragflow::env::{random_trajectory, FragmentMdp, MoleculeBuilder};
use fragflow::reward::{map_parallel, score_smiles, InputBounds, Objective, ProxyGraph};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::proxy::ProxyArgs;
use super::reference::{original_pickle, Reference};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Molecules (from the uniform random policy, seed 0).
    #[arg(long, default_value_t = 512)]
    molecules: usize,
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Also time bench/reference_proxy.py on the same molecules and thread count, and print the ratio.
    #[arg(long)]
    vs_reference: bool,
    /// The reference script (default: bench/reference_proxy.py of this checkout).
    #[arg(long)]
    reference_script: Option<PathBuf>,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.batch >= 1 && args.molecules >= 1,
        "--batch and --molecules must be at least 1"
    );
    let threads = args.proxy.threads.max(1);
    // The same number of threads for everything, as for the reference: libtorch's and rayon's.
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("setting up the thread pool")?;
    let objective = Objective::seh(args.proxy.load()?);
    let proxy = objective
        .proxy()
        .context("the sEH objective has its proxy")?;
    let smiles = random_smiles(args.molecules)?;
    let budget = Duration::from_secs_f64(args.seconds);
    println!(
        "fragflow bench proxy: {} random-policy molecules, batches of {}, {threads} thread(s), {:.1} s per figure",
        smiles.len(),
        args.batch,
        args.seconds
    );

    // The reference's work: SMILES -> RDKit molecule -> features -> forward pass.
    let with_features = throughput(budget, &smiles, args.batch, |batch| {
        let graphs = map_parallel(batch, |s| {
            ProxyGraph::from_molecule(&Molecule::from_smiles(s).expect("the molecules are valid"))
        });
        proxy.predict(&graphs.iter().collect::<Vec<_>>());
    });
    println!("fragflow, featurisation included   {with_features:>10.0} molecules/s");
    let scoring = throughput(budget, &smiles, args.batch, |batch| {
        score_smiles(&objective, batch, batch.len(), &InputBounds::default())
            .expect("the sEH objective runs no external scorer");
    });
    println!("fragflow score (+ canonical SMILES) {scoring:>9.0} molecules/s");

    let graphs: Vec<ProxyGraph> = smiles
        .iter()
        .map(|s| Molecule::from_smiles(s).map(|m| ProxyGraph::from_molecule(&m)))
        .collect::<Result<_, _>>()?;
    let refs: Vec<&ProxyGraph> = graphs.iter().collect();
    let forward_only = throughput(budget, &refs, args.batch, |batch| {
        proxy.predict(batch);
    });
    println!("fragflow, forward pass only        {forward_only:>10.0} molecules/s");

    let mut latencies = Vec::new();
    let start = Instant::now();
    for s in smiles.iter().cycle() {
        if start.elapsed() >= budget.min(Duration::from_secs(2)) {
            break;
        }
        let t = Instant::now();
        score_smiles(
            &objective,
            std::slice::from_ref(s),
            1,
            &InputBounds::default(),
        )
        .expect("the sEH objective runs no external scorer");
        latencies.push(t.elapsed());
    }
    latencies.sort();
    let median = latencies[latencies.len() / 2];
    println!(
        "fragflow, one molecule (median)    {:>10.3} ms",
        median.as_secs_f64() * 1e3
    );

    if args.vs_reference {
        let reference = run_reference(&args, &objective, &smiles, threads)?;
        println!("reference, featurisation included  {reference:>10.0} molecules/s");
        println!(
            "ratio fragflow / reference         {:>10.1}x",
            with_features / reference
        );
    }
    Ok(())
}

/// Molecules/s of `work` over batches of `items`, cycling until `budget` is spent, after one untimed
/// pass (libtorch's allocator and caches warm up on the first batches).
pub(super) fn throughput<T>(
    budget: Duration,
    items: &[T],
    batch: usize,
    mut work: impl FnMut(&[T]),
) -> f64 {
    items.chunks(batch).for_each(&mut work);
    let (start, mut done) = (Instant::now(), 0usize);
    while start.elapsed() < budget {
        for chunk in items.chunks(batch) {
            work(chunk);
            done += chunk.len();
        }
    }
    done as f64 / start.elapsed().as_secs_f64()
}

pub(super) fn random_smiles(n: usize) -> anyhow::Result<Vec<String>> {
    let mdp = FragmentMdp::bengio2021();
    let builder = MoleculeBuilder::new(mdp.library())?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    (0..n)
        .map(|_| {
            Ok(builder
                .canonical_smiles(random_trajectory(&mdp, &mut rng).terminal())?
                .1)
        })
        .collect()
}

/// Runs the reference script on the same molecules; checks that it computes the same values, and
/// returns its molecules/s.
fn run_reference(
    args: &Args,
    objective: &Objective,
    smiles: &[String],
    threads: usize,
) -> anyhow::Result<f64> {
    let reference = Reference::locate(
        args.reference_script.as_deref(),
        "reference_proxy.py",
        "setup_reference.sh",
    )?;
    let weights = original_pickle(&args.proxy)?;
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("smiles.txt");
    std::fs::write(&input, smiles.join("\n"))?;
    let predictions = dir.path().join("predictions.json");
    let report = reference.run(|command| {
        command
            .arg("--weights")
            .arg(&weights)
            .arg("--smiles")
            .arg(&input)
            .args(["--threads", &threads.to_string()])
            .args(["--batch", &args.batch.to_string()])
            .args(["--seconds", &args.seconds.to_string()])
            .arg("--predictions")
            .arg(&predictions)
    })?;
    let theirs: Vec<f64> = serde_json::from_str(&std::fs::read_to_string(&predictions)?)?;
    let ours = score_smiles(objective, smiles, args.batch, &InputBounds::default())?;
    let worst = ours
        .iter()
        .zip(&theirs)
        .map(|(o, t)| {
            o.as_ref()
                .map_or(f64::INFINITY, |s| (f64::from(s.proxy_raw) - t).abs())
        })
        .fold(0.0, f64::max);
    println!(
        "reference (torch {}, PyG): same {} molecules, largest |fragflow - reference| = {worst:.2e}, {:.0}% of its time featurising",
        report["torch"].as_str().unwrap_or("?"),
        theirs.len(),
        100.0 * report["featurisation_share"].as_f64().unwrap_or(0.0)
    );
    report["molecules_per_s"]
        .as_f64()
        .context("the reference reported no molecules/s")
}
