//! `fragflow exact`: the optimal policies of TB, PCL and decoupled PCL on fragment MDPs small
//! enough to enumerate, with the sEH reward of every terminal tree: what each makes (molecule
//! sizes, mean ln |A(s)| along its trajectories, expected reward) and how far it is from r(x)^β / Z.
//! The mechanism without any training noise (train::exact has the formulas).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use fragflow::exact::{small_mdp, Molecules, PolicyProfile, StateSpace};
use fragflow::reward::Objective;
use fragflow::train::TrainConfig;

use super::proxy::ProxyArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The fragments of the MDP (indices into the 72 of the library).
    #[arg(long, value_delimiter = ',', required = true)]
    fragments: Vec<usize>,
    /// Largest trees, one analysis each (e.g. `3,4`).
    #[arg(long, value_delimiter = ',', required = true)]
    max_frags: Vec<usize>,
    /// PCL's reward scale α, the paper's temperature: one row per value and method.
    #[arg(long, value_delimiter = ',', default_value = "0.3,1,3,10,30")]
    alpha: Vec<f64>,
    /// Reward exponent β (ℓ = β ln r); default the training default.
    #[arg(long)]
    beta: Option<f64>,
    /// Refuse MDPs with more states than this.
    #[arg(long, default_value_t = 3_000_000)]
    max_states: usize,
    /// Write the markdown tables here too (they always go to standard output).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    proxy: ProxyArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(bad) = args.alpha.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
        anyhow::bail!("--alpha takes positive numbers, got {bad}");
    }
    let beta = args.beta.unwrap_or(TrainConfig::default().beta);
    let objective = Objective::seh(args.proxy.load()?);
    let mut md = format!(
        "# Exact optimal policies on small fragment MDPs\n\n\
         Fragments {:?}, β = {beta}. Each row is a policy computed exactly (no training): TB's \
         fixed point with P_B = 1 / n_back, and the soft-optimal policy of PCL with reward ℓ / α, \
         per-state temperature 1 (PCL) or 1 / max(1, ln |A(s)|) (decoupled). `target` is \
         r(x)^β / Z over molecules. Sizes: the probability of a molecule of n fragments; \
         ln |A(s)|: its mean over the states trajectories visit; TV: total variation to the \
         target over molecules (canonical SMILES); TV (trees): to e^ℓ(x) / Z over terminal trees, \
         which leaves out that several trees make one molecule (a bias every method shares).\n",
        args.fragments
    );
    for &max_frags in &args.max_frags {
        let mdp = small_mdp(&args.fragments, max_frags)
            .with_context(|| format!("the MDP of fragments {:?}", args.fragments))?;
        let stage = indicatif::ProgressBar::new_spinner();
        stage.enable_steady_tick(std::time::Duration::from_millis(200));
        stage.set_message(format!(
            "at most {max_frags} fragments: enumerating the states"
        ));
        let space = StateSpace::enumerate(&mdp, args.max_states)?;
        stage.set_message(format!(
            "at most {max_frags} fragments: scoring the molecules of {} states",
            space.len()
        ));
        let molecules = Molecules::score(&mdp, &space, &objective, beta)?;
        stage.set_message(format!(
            "at most {max_frags} fragments: the optimal policies"
        ));
        let log_r = &molecules.log_reward;
        let terminals = (0..space.len()).filter(|&i| space.is_terminal(i)).count();
        let _ = writeln!(
            md,
            "\n## At most {max_frags} fragments: {} states, {terminals} terminal trees, {} molecules\n",
            space.len(),
            molecules.target.len()
        );
        let sizes: String = (1..=max_frags).map(|n| format!(" P({n}) |")).collect();
        let _ = writeln!(
            md,
            "| policy | α |{sizes} mean size | ln \\|A(s)\\| | TV | TV (trees) | E[r] |\n|---|---|{}---|---|---|---|---|",
            "---|".repeat(max_frags)
        );
        let (tb, _) = space.trajectory_balance_policy(log_r);
        row(&mut md, "target", "", &molecules.target_profile(&space));
        row(&mut md, "TB", "", &space.profile(&tb, &molecules, log_r));
        for decoupled in [false, true] {
            for &alpha in &args.alpha {
                let (policy, _) = space.soft_optimal_policy(log_r, alpha, decoupled);
                let name = if decoupled { "decoupled PCL" } else { "PCL" };
                row(
                    &mut md,
                    name,
                    &alpha.to_string(),
                    &space.profile(&policy, &molecules, log_r),
                );
            }
        }
        stage.finish_and_clear();
    }
    print!("{md}");
    if let Some(out) = &args.out {
        std::fs::write(out, &md).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}

fn row(md: &mut String, name: &str, alpha: &str, p: &PolicyProfile) {
    let sizes: String = p.sizes.iter().map(|x| format!(" {x:.3} |")).collect();
    let mean_size: f64 = p
        .sizes
        .iter()
        .enumerate()
        .map(|(n, x)| (n + 1) as f64 * x)
        .sum();
    let or_dash = |x: f64| {
        if x.is_nan() {
            "–".to_owned()
        } else {
            format!("{x:.3}")
        }
    };
    let _ = writeln!(
        md,
        "| {name} | {alpha} |{sizes} {mean_size:.2} | {} | {:.3} | {} | {:.3} |",
        or_dash(p.ln_actions),
        p.total_variation,
        or_dash(p.total_variation_trees),
        p.mean_reward
    );
}
