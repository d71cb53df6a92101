//! Sampling molecules from a trained run: the EMA sampling model of a run directory's last
//! checkpoint, at the run's temperature, scored under an objective (`fragflow sample`, and the service's
//! sample endpoint).

use tch::nn::VarStore;
use tch::Device;

use super::score::score_trajectories;
use super::{sample_trajectories, Algo, Sample, TrainConfig, TrainError};
use crate::env::{EnvError, FragmentMdp, MoleculeBuilder, Trajectory};
use crate::models::{GraphTransformerGfn, Precision};
use crate::reward::{Objective, ObjectiveError, ScorerError, SehProxy};
use crate::run_dir::RunDir;

/// A run's sampling model, ready to generate.
pub struct Generator {
    pub config: TrainConfig,
    /// The checkpoint's step (reported as each sample's `step`).
    pub step: usize,
    mdp: FragmentMdp,
    _vars: VarStore,
    net: GraphTransformerGfn,
    builder: MoleculeBuilder,
}

impl Generator {
    /// Loads the run's config and the sampling model of its last checkpoint, on `device`, with its
    /// matrix products in `precision` (default: the run's).
    pub fn from_checkpoint(
        dir: &RunDir,
        device: Device,
        precision: Option<Precision>,
    ) -> Result<Self, TrainError> {
        let step = dir
            .checkpoint_step()
            .ok_or_else(|| TrainError::Io(format!("no checkpoint in {}", dir.path().display())))?;
        let mut config: TrainConfig = dir.read_config()?;
        config.precision = precision.unwrap_or(config.precision);
        config.precision.warn_if_slow(device);
        let mdp = FragmentMdp::bengio2021().with_max_frags(config.max_frags)?;
        let mut vars = VarStore::new(device);
        let net = GraphTransformerGfn::with_config(&vars.root(), config.network());
        vars.load(dir.file(RunDir::SAMPLING_MODEL))?;
        let builder = MoleculeBuilder::new(mdp.library()).map_err(EnvError::from)?;
        Ok(Generator {
            config,
            step,
            mdp,
            _vars: vars,
            net,
            builder,
        })
    }

    /// The run's objective, over `proxy` (which it drops when no component needs it).
    pub fn objective(&self, proxy: SehProxy) -> Result<Objective, ObjectiveError> {
        Objective::from_config(&self.config.objective, proxy)
    }

    /// `n` molecules sampled in batches of the run's batch size with libtorch's generator seeded by
    /// `seed`, scored under `objective` (reward 0 and empty SMILES for a tree that is not a molecule);
    /// an external scorer that cannot score is the error.
    pub fn generate(
        &self,
        n: usize,
        seed: i64,
        objective: &Objective,
    ) -> Result<Vec<Sample>, ScorerError> {
        self.score(&self.trajectories(n, seed), objective)
    }

    /// `n` trajectories sampled in batches of the run's batch size with libtorch's generator
    /// seeded by `seed`.
    pub fn trajectories(&self, n: usize, seed: i64) -> Vec<Trajectory> {
        crate::runtime::flush_denormals();
        let decoupled = self.config.decoupled && self.config.algo != Algo::Tb;
        // All batches are drawn first, in one turn at libtorch's generator; scoring needs none.
        super::rng::with_seed(seed, || {
            let mut trajectories = Vec::with_capacity(n);
            while trajectories.len() < n {
                let batch = (n - trajectories.len()).min(self.config.batch_size.max(1));
                trajectories.extend(sample_trajectories(&self.net, &self.mdp, batch, decoupled));
            }
            trajectories
        })
    }

    /// The molecules of `trajectories`, scored under `objective` in batches of the run's batch
    /// size.
    pub fn score(
        &self,
        trajectories: &[Trajectory],
        objective: &Objective,
    ) -> Result<Vec<Sample>, ScorerError> {
        let mut samples = Vec::with_capacity(trajectories.len());
        for batch in trajectories.chunks(self.config.batch_size.max(1)) {
            let scored = score_trajectories(
                &self.mdp,
                &self.builder,
                objective,
                batch,
                self.step,
                &mut |_| true,
            )?;
            samples.extend(scored.samples.into_iter().map(|(sample, _)| sample));
        }
        Ok(samples)
    }
}
