//! Terminal trees of sampled trajectories → molecules → rewards, for the trainer and the
//! generator: the trees' molecules go through the same scoring as SMILES do
//! ([`crate::reward::score_prepared`]), all in one forward pass.

use std::collections::HashSet;

use crate::chem::Fingerprint;
use crate::env::{FragmentMdp, MoleculeBuilder, Trajectory, TreeRecord};
use crate::reward::{score_prepared, Objective, OracleCounts, Prepared, Scored, ScorerError};

use super::iteration::Sample;

/// Scores each trajectory's terminal tree: canonical SMILES, raw proxy value and flat reward
/// (empty SMILES, NaN and reward 0 for a tree that is not a valid molecule; reward 0 and the
/// scorer's message in `failure` for one an external scorer rejected), with the molecule's RDKit
/// fingerprint for the mode trackers. All valid molecules go through the proxy as one batch, and
/// through each external scorer as one request (of the SMILES its cache has no verdict on), whose
/// counts come back too; a scorer that cannot score at all is the error.
///
/// `admit` is asked, in batch order, about each valid molecule's canonical SMILES: a trajectory
/// whose molecule it refuses (one beyond an oracle budget) is dropped, neither scored nor returned.
/// The result's samples are those of the trajectories kept, whose indices come with them.
pub fn score_trajectories(
    mdp: &FragmentMdp,
    builder: &MoleculeBuilder,
    objective: &Objective,
    trajectories: &[Trajectory],
    step: usize,
    admit: &mut dyn FnMut(&str) -> bool,
) -> Result<ScoredTrajectories, ScorerError> {
    let built = build_molecules(builder, objective, trajectories, admit);
    let (scored, counts) = score_prepared(objective, built.prepared, usize::MAX)?;
    Ok(samples_of(
        mdp,
        trajectories,
        step,
        built.kept,
        built.fingerprints,
        scored,
        counts,
    ))
}

/// A batch's terminal trees as molecules ready to score, those the budget admits: the kept
/// trajectories' indices, and for each its molecule's fingerprint (None for an invalid tree) and
/// what scoring needs of it.
pub struct Built {
    pub kept: Vec<usize>,
    pub fingerprints: Vec<Option<Fingerprint>>,
    pub prepared: Vec<Prepared>,
}

/// The first step of [`score_trajectories`]: trees into molecules, `admit` asked in batch order.
pub fn build_molecules(
    builder: &MoleculeBuilder,
    objective: &Objective,
    trajectories: &[Trajectory],
    admit: &mut dyn FnMut(&str) -> bool,
) -> Built {
    let preparer = objective.preparer();
    let mut built = Built {
        kept: Vec::with_capacity(trajectories.len()),
        fingerprints: Vec::with_capacity(trajectories.len()),
        prepared: Vec::with_capacity(trajectories.len()),
    };
    for (k, t) in trajectories.iter().enumerate() {
        match builder.canonical_smiles(t.terminal()) {
            Ok((mol, smiles)) => {
                if !admit(&smiles) {
                    continue;
                }
                built.fingerprints.push(Some(mol.rdkit_fingerprint()));
                built.prepared.push(Ok(preparer.prepare(&mol, smiles)));
            }
            Err(e) => {
                built.fingerprints.push(None);
                built.prepared.push(Err(e.to_string()));
            }
        }
        built.kept.push(k);
    }
    built
}

/// The last step of [`score_trajectories`]: the kept trajectories' samples from their scores.
pub fn samples_of(
    mdp: &FragmentMdp,
    trajectories: &[Trajectory],
    step: usize,
    kept: Vec<usize>,
    fingerprints: Vec<Option<Fingerprint>>,
    scored: Vec<Result<Scored, String>>,
    counts: OracleCounts,
) -> ScoredTrajectories {
    let samples = kept
        .iter()
        .map(|&k| &trajectories[k])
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
        .collect();
    ScoredTrajectories {
        samples,
        kept,
        counts,
    }
}

/// The oracle budget's admission of one batch's molecules, in batch order: a molecule already
/// called (`called`) costs nothing, and of the new ones only the first `budget − |called|` are
/// admitted (all without a budget). The rule both the learner's thread and the pipeline's scoring
/// thread apply.
pub struct Admission<'a> {
    called: &'a HashSet<String>,
    left: Option<usize>,
    new: HashSet<String>,
}

impl<'a> Admission<'a> {
    pub fn new(called: &'a HashSet<String>, budget: Option<usize>) -> Self {
        Admission {
            called,
            left: budget.map(|b| b.saturating_sub(called.len())),
            new: HashSet::new(),
        }
    }

    /// Whether the molecule `smiles` may be scored (its first admission makes it a call).
    pub fn admit(&mut self, smiles: &str) -> bool {
        // Without a budget every molecule is admitted, and nothing needs counting.
        let Some(left) = self.left else {
            return true;
        };
        if self.called.contains(smiles) || self.new.contains(smiles) {
            return true;
        }
        if self.new.len() >= left {
            return false;
        }
        self.new.insert(smiles.to_owned());
        true
    }

    /// The molecules this batch called for the first time (counted under a budget only).
    pub fn into_new(self) -> HashSet<String> {
        self.new
    }
}

/// What [`score_trajectories`] returns: each kept trajectory's sample (with its molecule's
/// fingerprint, None for an invalid tree), the kept trajectories' indices in the batch, and how the
/// external scorers' verdicts were had.
pub struct ScoredTrajectories {
    pub samples: Vec<(Sample, Option<Fingerprint>)>,
    pub kept: Vec<usize>,
    pub counts: OracleCounts,
}
