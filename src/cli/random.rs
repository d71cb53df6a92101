//! `fragflow random`: molecules from the uniform random policy of the fragment MDP, as JSONL.

use std::io::{BufWriter, Write};

use anyhow::Context;
use fragflow::env::{
    random_trajectory, ActionRecord, FragmentMdp, MoleculeBuilder, TreeRecord, MAX_FRAGS,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Number of molecules.
    #[arg(short = 'n', long, default_value_t = 10)]
    n: usize,
    /// Seed; molecule i uses its own stream of this seed, so the output does not depend on threads.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Maximum number of fragments per molecule (1..=9).
    #[arg(long, default_value_t = MAX_FRAGS)]
    max_frags: usize,
}

const CHUNK: usize = 1024;

pub fn run(args: Args) -> anyhow::Result<()> {
    let mdp = FragmentMdp::bengio2021()
        .with_max_frags(args.max_frags)
        .context("invalid --max-frags")?;
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let bar = super::output::progress_bar(args.n as u64, "molecules");
    for start in (0..args.n).step_by(CHUNK) {
        let lines: Vec<String> = (start..(start + CHUNK).min(args.n))
            .into_par_iter()
            .map_init(
                || MoleculeBuilder::new(mdp.library()),
                |builder, i| {
                    let builder = builder.as_ref().map_err(|e| anyhow::anyhow!("{e}"))?;
                    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
                    rng.set_stream(i as u64);
                    let traj = random_trajectory(&mdp, &mut rng);
                    let tree = TreeRecord::from_state(&mdp, traj.terminal());
                    let actions: Vec<ActionRecord> = traj
                        .states
                        .iter()
                        .zip(&traj.actions)
                        .map(|(s, &a)| ActionRecord::from_action(s, a))
                        .collect();
                    let mut line =
                        json!({"frags": tree.frags, "edges": tree.edges, "actions": actions});
                    match builder.canonical_smiles(traj.terminal()) {
                        Ok((mol, smiles)) => {
                            line["smiles"] = json!(smiles);
                            line["num_atoms"] = json!(mol.num_atoms());
                        }
                        Err(e) => line["error"] = json!(e.to_string()),
                    }
                    Ok(line.to_string())
                },
            )
            .collect::<anyhow::Result<_>>()?;
        for line in &lines {
            writeln!(out, "{line}").context("writing to stdout")?;
        }
        bar.inc(lines.len() as u64);
    }
    bar.finish_and_clear();
    out.flush().context("writing to stdout")?;
    Ok(())
}
