//! Terminal trees of sampled trajectories → molecules → proxy rewards: the one scoring path of the
//! trainer and of the generator.

use crate::chem::Fingerprint;
use crate::env::{FragmentMdp, MoleculeBuilder, Trajectory, TreeRecord};
use crate::models::{flat_reward, ProxyGraph, SehProxy};

use super::Sample;

/// Scores each trajectory's terminal tree: canonical SMILES, raw proxy value and flat reward
/// (empty SMILES, NaN and reward 0 for a tree that is not a valid molecule), with the molecule's
/// RDKit fingerprint for the mode trackers. All valid molecules go through the proxy as one batch.
pub fn score_trajectories(
    mdp: &FragmentMdp,
    builder: &MoleculeBuilder,
    proxy: &SehProxy,
    trajectories: &[Trajectory],
    step: usize,
) -> Vec<(Sample, Option<Fingerprint>)> {
    let built: Vec<Option<(String, ProxyGraph, Fingerprint)>> = trajectories
        .iter()
        .map(|t| {
            builder
                .canonical_smiles(t.terminal())
                .ok()
                .map(|(mol, smiles)| {
                    (
                        smiles,
                        ProxyGraph::from_molecule(&mol),
                        mol.rdkit_fingerprint(),
                    )
                })
        })
        .collect();
    let graphs: Vec<&ProxyGraph> = built.iter().flatten().map(|(_, g, _)| g).collect();
    let mut raw = proxy.predict(&graphs).into_iter();
    trajectories
        .iter()
        .zip(built)
        .map(|(t, b)| {
            let (smiles, proxy_raw, reward, fingerprint) = match b {
                Some((smiles, _, fp)) => {
                    let y = raw.next().expect("one value per molecule");
                    (smiles, f64::from(y), f64::from(flat_reward(y)), Some(fp))
                }
                None => (String::new(), f64::NAN, 0.0, None),
            };
            let sample = Sample {
                step,
                smiles,
                reward,
                proxy_raw,
                num_frags: t.terminal().num_nodes(),
                traj_len: t.actions.len(),
                tree: TreeRecord::from_state(mdp, t.terminal()),
            };
            (sample, fingerprint)
        })
        .collect()
}
