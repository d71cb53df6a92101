//! Terminal trees of sampled trajectories → molecules → rewards, for the trainer and the
//! generator: the trees' molecules go through the same scoring as SMILES do
//! ([`crate::reward::score_prepared`]), all in one forward pass.

use crate::chem::Fingerprint;
use crate::env::{FragmentMdp, MoleculeBuilder, Trajectory, TreeRecord};
use crate::reward::{score_prepared, Objective, Prepared, ScorerError};

use super::iteration::Sample;

/// Scores each trajectory's terminal tree: canonical SMILES, raw proxy value and flat reward
/// (empty SMILES, NaN and reward 0 for a tree that is not a valid molecule; reward 0 and the
/// scorer's message in `failure` for one an external scorer rejected), with the molecule's RDKit
/// fingerprint for the mode trackers. All valid molecules go through the proxy as one batch, and
/// through each external scorer as one request; a scorer that cannot score at all is the error.
pub fn score_trajectories(
    mdp: &FragmentMdp,
    builder: &MoleculeBuilder,
    objective: &Objective,
    trajectories: &[Trajectory],
    step: usize,
) -> Result<Vec<(Sample, Option<Fingerprint>)>, ScorerError> {
    let preparer = objective.preparer();
    let (fingerprints, prepared): (Vec<Option<Fingerprint>>, Vec<Prepared>) = trajectories
        .iter()
        .map(|t| match builder.canonical_smiles(t.terminal()) {
            Ok((mol, smiles)) => (
                Some(mol.rdkit_fingerprint()),
                Ok(preparer.prepare(&mol, smiles)),
            ),
            Err(e) => (None, Err(e.to_string())),
        })
        .unzip();
    let scored = score_prepared(objective, prepared, usize::MAX)?;
    Ok(trajectories
        .iter()
        .zip(scored)
        .zip(fingerprints)
        .map(|((t, scored), fingerprint)| {
            let (smiles, proxy_raw, reward, components, failure) = match scored {
                Ok(s) => (
                    s.smiles,
                    f64::from(s.proxy_raw),
                    f64::from(s.reward),
                    s.components,
                    s.failure,
                ),
                Err(_) => (String::new(), f64::NAN, 0.0, None, None),
            };
            let sample = Sample {
                step,
                smiles,
                reward,
                proxy_raw,
                num_frags: t.terminal().num_nodes(),
                traj_len: t.actions.len(),
                tree: TreeRecord::from_state(mdp, t.terminal()),
                components,
                failure,
            };
            (sample, fingerprint)
        })
        .collect())
}
