//! `fragflow parity sampler`: fragflow's sampler and the paper code's, from one set of trained
//! weights (a run's EMA sampling model), compared in distribution (issue 36, item 5): trajectory
//! length, fragments, the first action, whether a trajectory ends with Stop, validity, and reward,
//! each with a two-sample test (study::two_sample). bench/sampler_reference.py draws the paper
//! code's side with its own sampler; fragflow scores both sides' molecules, so one proxy code
//! gives every reward.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use fragflow::env::Action;
use fragflow::reward::{score_smiles, InputBounds};
use fragflow::run_dir::RunDir;
use fragflow::study::plots::{curves, fragment_counts};
use fragflow::study::report::quantile;
use fragflow::study::two_sample::{chi_square_homogeneity, kolmogorov_smirnov};
use fragflow::train::{Algo, Generator};
use serde::Deserialize;
use serde_json::json;

use super::proxy::ProxyArgs;
use super::reference::Reference;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run directory written by `fragflow train` (tb or pcl, the sEH task): its last
    /// checkpoint's sampling model is both sides' policy.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Trajectories per side.
    #[arg(short, long, default_value_t = 4096)]
    n: usize,
    /// fragflow's sampling seed, and the paper code's (its trainer seeds torch with it, at least 1).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The paper code environment's python (../shared/reference/setup.sh builds it).
    #[arg(long, env = "FRAGFLOW_REFERENCE_PYTHON")]
    python: Option<PathBuf>,
    /// The reference script (default: bench/sampler_reference.py of this checkout).
    #[arg(long)]
    reference_script: Option<PathBuf>,
    /// Where sampler.md (the table), sampler.json (every draw of both sides) and the figures go.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    proxy: ProxyArgs,
}

/// One trajectory, either side's: its number of actions, fragments, first action (kind, row,
/// column), whether its last action is Stop, and its molecule's reward (None: invalid).
#[derive(Debug, Clone, serde::Serialize)]
struct Draw {
    len: usize,
    frags: usize,
    first: (usize, usize, usize),
    stop: bool,
    smiles: String,
    reward: Option<f64>,
}

/// A trajectory as bench/sampler_reference.py reports it.
#[derive(Debug, Deserialize)]
struct Theirs {
    len: usize,
    frags: usize,
    first: (usize, usize, usize),
    stop: bool,
    smiles: String,
}

#[derive(Debug, Deserialize)]
struct Report {
    torch: String,
    pyg: String,
    trajectories: Vec<Theirs>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.n >= 1, "-n must be at least 1");
    let reference = Reference::paper_code(
        args.python.as_deref(),
        args.reference_script.as_deref(),
        "sampler_reference.py",
    )?;
    let run = RunDir::new(&args.checkpoint);
    let proxy = args.proxy.load()?;
    let generator = Generator::from_checkpoint(&run, proxy.device(), None)
        .with_context(|| format!("loading {}", args.checkpoint.display()))?;
    let config = generator.config.clone();
    anyhow::ensure!(
        config.algo != Algo::Sql,
        "the paper code has no counterpart of fragflow's one-step sql sampler: use a tb or pcl run"
    );
    anyhow::ensure!(
        config.objective.is_seh() && config.max_frags == 9,
        "the paper code's sampler is the sEH task's with 9 fragments: this run has another objective or size"
    );
    let objective = generator.objective(proxy)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let trajectories = generator.trajectories(args.n, args.seed as i64);
    let samples = generator.score(&trajectories, &objective)?;
    let ours: Vec<Draw> = trajectories
        .iter()
        .zip(&samples)
        .map(|(t, s)| {
            let first = t.actions.first().map_or((0, 0, 0), |a| {
                let i = a.index();
                (i.kind as usize, i.row, i.col)
            });
            Draw {
                len: t.actions.len(),
                frags: s.num_frags,
                first,
                stop: t.actions.last() == Some(&Action::Stop),
                smiles: s.smiles.clone(),
                reward: (!s.smiles.is_empty()).then_some(s.reward),
            }
        })
        .collect();
    eprintln!(
        "fragflow parity sampler: fragflow drew {} trajectories from step {} of {}; the paper code draws its own now",
        ours.len(),
        generator.step,
        args.checkpoint.display()
    );

    let dir = tempfile::tempdir()?;
    std::fs::copy(
        run.file(RunDir::SAMPLING_MODEL),
        dir.path().join("sampling_model.safetensors"),
    )
    .context("copying the sampling model")?;
    std::fs::write(
        dir.path().join("sampler.json"),
        serde_json::to_vec(&json!({
            "algo": config.algo,
            "decoupled": config.decoupled,
            "alpha": config.alpha,
            "genconv_bias": config.genconv_bias,
            "n": args.n,
            "seed": args.seed,
        }))?,
    )?;
    let raw = reference.run(|command| {
        command
            .arg(dir.path())
            .args(["--threads", &args.proxy.threads.max(1).to_string()])
            // Its progress, as it goes.
            .stderr(std::process::Stdio::inherit())
    })?;
    let report: Report =
        serde_json::from_value(raw).context("reading the reference's trajectories")?;
    anyhow::ensure!(
        report.trajectories.len() == args.n,
        "the reference drew {} trajectories of {}",
        report.trajectories.len(),
        args.n
    );
    let valid: Vec<String> = report
        .trajectories
        .iter()
        .filter(|t| !t.smiles.is_empty())
        .map(|t| t.smiles.clone())
        .collect();
    let mut rewards = score_smiles(
        &objective,
        &valid,
        config.batch_size.max(1),
        &InputBounds::SERVICE,
    )
    .context("scoring the paper code's molecules")?
    .into_iter();
    let mut theirs = Vec::with_capacity(report.trajectories.len());
    for t in report.trajectories {
        let reward = if t.smiles.is_empty() {
            None
        } else {
            let scored = rewards.next().context("one score per SMILES")?;
            // The paper code's RDKit wrote it; fragflow's RDKit must read it.
            let scored = scored.map_err(|why| {
                anyhow::anyhow!(
                    "the paper code's molecule {} cannot be scored: {why}",
                    t.smiles
                )
            })?;
            Some(f64::from(scored.reward))
        };
        theirs.push(Draw {
            len: t.len,
            frags: t.frags,
            first: t.first,
            stop: t.stop,
            smiles: t.smiles,
            reward,
        });
    }

    let title = format!(
        "{:?}{} alpha = {}, genconv_bias = {}, step {} of {}, {} trajectories a side, seed {}: fragflow {} against the paper code (torch {}, PyG {})",
        config.algo,
        if config.decoupled { " decoupled" } else { "" },
        config.alpha,
        config.genconv_bias,
        generator.step,
        args.checkpoint.display(),
        args.n,
        args.seed,
        env!("CARGO_PKG_VERSION"),
        report.torch,
        report.pyg
    );
    let table = markdown(&title, &ours, &theirs);
    print!("{table}");
    std::fs::write(args.out.join("sampler.md"), &table)?;
    std::fs::write(
        args.out.join("sampler.json"),
        serde_json::to_vec(&json!({"title": title, "fragflow": ours, "paper_code": theirs}))?,
    )?;
    plots(&args.out, &ours, &theirs)?;
    eprintln!(
        "wrote {} (sampler.md, sampler.json, sampler_fragments.png, sampler_reward.png)",
        args.out.display()
    );
    Ok(())
}

/// Counts per category of both sides, for the chi-square test.
fn counts<K: Ord>(
    ours: &[Draw],
    theirs: &[Draw],
    key: impl Fn(&Draw) -> K,
) -> BTreeMap<K, (usize, usize)> {
    let mut table: BTreeMap<K, (usize, usize)> = BTreeMap::new();
    for d in ours {
        table.entry(key(d)).or_default().0 += 1;
    }
    for d in theirs {
        table.entry(key(d)).or_default().1 += 1;
    }
    table
}

fn mean(draws: &[Draw], f: impl Fn(&Draw) -> f64) -> f64 {
    draws.iter().map(f).sum::<f64>() / draws.len().max(1) as f64
}

fn rewards(draws: &[Draw]) -> Vec<f64> {
    let mut r: Vec<f64> = draws.iter().filter_map(|d| d.reward).collect();
    r.sort_by(f64::total_cmp);
    r
}

/// The table: per quantity, both sides and the test of their difference.
fn markdown(title: &str, ours: &[Draw], theirs: &[Draw]) -> String {
    let mut s = format!(
        "Sampler in distribution, {title}.\n\n\
         Categorical quantities: Pearson's chi-square test of homogeneity (categories expected below 5 pooled); \
         reward: two-sample Kolmogorov-Smirnov over the valid molecules. Rewards of both sides by fragflow's proxy.\n\n\
         | quantity | fragflow | paper code | test | p |\n| --- | ---: | ---: | --- | ---: |\n"
    );
    let mut row = |name: &str, a: String, b: String, (test, p): (String, String)| {
        let _ = writeln!(s, "| {name} | {a} | {b} | {test} | {p} |");
    };
    row(
        "length (actions, Stop the last of those ending with it: where Stop is taken), mean",
        format!("{:.3}", mean(ours, |d| d.len as f64)),
        format!("{:.3}", mean(theirs, |d| d.len as f64)),
        chi(counts(ours, theirs, |d| d.len)),
    );
    row(
        "fragments, mean",
        format!("{:.3}", mean(ours, |d| d.frags as f64)),
        format!("{:.3}", mean(theirs, |d| d.frags as f64)),
        chi(counts(ours, theirs, |d| d.frags)),
    );
    let modal = |draws: &[Draw]| {
        let table = counts(draws, &[], |d| d.first);
        table
            .iter()
            .max_by_key(|(_, &(a, _))| a)
            .map(|(k, &(a, _))| {
                format!(
                    "{:.1} % ({}, {}, {})",
                    100.0 * a as f64 / draws.len() as f64,
                    k.0,
                    k.1,
                    k.2
                )
            })
            .unwrap_or_default()
    };
    row(
        "first action (most frequent: share, (kind, row, column))",
        modal(ours),
        modal(theirs),
        chi(counts(ours, theirs, |d| d.first)),
    );
    let share = |draws: &[Draw], f: &dyn Fn(&Draw) -> bool| {
        format!(
            "{:.2} %",
            100.0 * draws.iter().filter(|d| f(d)).count() as f64 / draws.len().max(1) as f64
        )
    };
    row(
        "ends with Stop",
        share(ours, &|d| d.stop),
        share(theirs, &|d| d.stop),
        chi(counts(ours, theirs, |d| d.stop)),
    );
    row(
        "valid molecules",
        share(ours, &|d| d.reward.is_some()),
        share(theirs, &|d| d.reward.is_some()),
        chi(counts(ours, theirs, |d| d.reward.is_some())),
    );
    let (a, b) = (rewards(ours), rewards(theirs));
    let ks = match kolmogorov_smirnov(&a, &b) {
        Some((d, p)) => (format!("KS D = {d:.4}"), format!("{p:.3}")),
        None => ("no test".to_owned(), "-".to_owned()),
    };
    let quantiles = |r: &[f64]| {
        [0.1, 0.25, 0.5, 0.75, 0.9]
            .iter()
            // NaN without valid molecules, where the shared quantile would say 0.
            .map(|&q| match r.is_empty() {
                true => format!("{:.3}", f64::NAN),
                false => format!("{:.3}", quantile(r, q)),
            })
            .collect::<Vec<_>>()
            .join(" / ")
    };
    row(
        "reward quantiles 10 / 25 / 50 / 75 / 90 %",
        quantiles(&a),
        quantiles(&b),
        ks,
    );
    s
}

/// The chi-square test's cells of the table: the statistic with its degrees of freedom, and p.
fn chi<K: Ord>(table: BTreeMap<K, (usize, usize)>) -> (String, String) {
    match chi_square_homogeneity(&table) {
        Some(t) => (
            format!("χ² = {:.1}, {} dof", t.statistic, t.dof),
            format!("{:.3}", t.p),
        ),
        None => ("no test (one category)".to_owned(), "-".to_owned()),
    }
}

/// The fragment counts of both sides, and their reward distribution functions.
fn plots(out: &std::path::Path, ours: &[Draw], theirs: &[Draw]) -> anyhow::Result<()> {
    let fractions = |draws: &[Draw]| {
        let most = ours
            .iter()
            .chain(theirs)
            .map(|d| d.frags)
            .max()
            .unwrap_or(0);
        let mut f = vec![0.0; most + 1];
        for d in draws {
            f[d.frags] += 1.0 / draws.len() as f64;
        }
        f
    };
    fragment_counts(
        &out.join("sampler_fragments.png"),
        "Fragments per molecule, one set of weights, each side's sampler",
        &[
            ("fragflow", fractions(ours)),
            ("paper code", fractions(theirs)),
        ],
    )?;
    let cdf = |r: Vec<f64>| -> fragflow::study::report::Band {
        let n = r.len() as f64;
        r.iter()
            .enumerate()
            .map(|(i, &x)| {
                let y = (i + 1) as f64 / n;
                (x, y, y, y)
            })
            .collect()
    };
    curves(
        &out.join("sampler_reward.png"),
        "Reward distribution of the valid molecules, each side's sampler",
        "reward",
        "fraction of molecules at or below",
        &[
            ("fragflow", cdf(rewards(ours))),
            ("paper code", cdf(rewards(theirs))),
        ],
    )?;
    Ok(())
}
