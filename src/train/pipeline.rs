//! `--pipeline`: the batches to come are made on other threads while the current one is learned.
//!
//! The sampler thread owns a copy of the sampling network. Each request carries a snapshot of the
//! EMA weights as they were when it was sent. Without external scorers one request is ahead: the
//! batch learned at step k was sampled with the EMA weights of step k − 2, one update staler than
//! without the pipeline (the reference's sampling workers are stale in the same way). With external
//! scorers a scoring thread follows the sampler, so that a slow scorer works on batch k + 1 while
//! the sampler draws k + 2 and the learner learns k: two requests are ahead, and the batch learned
//! at step k was sampled with the weights of step k − 3. Each batch's lag is recorded
//! (`policy_lag`).
//!
//! The scoring thread keeps the oracle budget itself, over the molecules called so far, in batch
//! order: the same admission as scoring in the learner's thread.
//!
//! Random numbers: the learner draws none, so the sampler reseeding libtorch's generator per step
//! keeps a pipelined run reproducible for a given thread count.

use std::collections::HashSet;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::thread::JoinHandle;

use tch::nn::VarStore;
use tch::{Device, Tensor};

use super::error::TrainError;
use super::sampler::{sample_batch, SampledBatch};
use super::score::{score_trajectories, Admission, ScoredTrajectories};
use crate::env::{FragmentMdp, MoleculeBuilder};
use crate::models::{GraphTransformerConfig, GraphTransformerGfn};
use crate::reward::{Objective, ScorerError};

/// What the sampler thread is asked for: `n` trajectories from these weights (those after `after`
/// updates) with this seed, for step `step`.
struct Request {
    weights: Vec<(String, Tensor)>,
    seed: i64,
    n: usize,
    decoupled: bool,
    step: usize,
    after: usize,
}

/// A batch made ahead: sampled (its policy recorded) with the weights after `after` updates, and,
/// with a scoring thread, scored there.
pub struct Ahead {
    pub batch: SampledBatch,
    pub after: usize,
    pub scored: Option<ScoredTrajectories>,
}

/// What the scoring thread needs: the run's objective (moved there: it then scores every batch),
/// and its oracle budget with the molecules called so far.
pub struct Scoring {
    pub objective: Objective,
    pub budget: Option<usize>,
    pub called: HashSet<String>,
}

/// Where the sampler thread sends a batch: to the learner, or to the scoring thread with the step it
/// is for.
enum Destination {
    Learner(Sender<Result<Ahead, ScorerError>>),
    Scorer(Sender<(Ahead, usize)>),
}

/// The sampler thread (and, with [`Scoring`], the scoring thread after it).
pub struct Pipeline {
    requests: Option<Sender<Request>>,
    results: Receiver<Result<Ahead, ScorerError>>,
    threads: Vec<JoinHandle<()>>,
    /// Requests sent and not yet received.
    in_flight: usize,
    /// Requests kept ahead of the learner: 1, or 2 with a scoring thread.
    depth: usize,
}

impl Pipeline {
    pub fn start(
        mdp: FragmentMdp,
        network: GraphTransformerConfig,
        device: Device,
        scoring: Option<Scoring>,
    ) -> Self {
        let (requests, inbox) = channel::<Request>();
        let (outbox, results) = channel::<Result<Ahead, ScorerError>>();
        let depth = if scoring.is_some() { 2 } else { 1 };
        let mut threads = Vec::new();
        let sampled_to = match scoring {
            None => Destination::Learner(outbox),
            Some(scoring) => {
                let (to_scorer, scorer_inbox) = channel();
                let scorer_mdp = mdp.clone();
                threads.push(std::thread::spawn(move || {
                    score_ahead(&scorer_mdp, scoring, scorer_inbox, outbox)
                }));
                Destination::Scorer(to_scorer)
            }
        };
        threads.push(std::thread::spawn(move || {
            crate::runtime::flush_denormals();
            let vars = VarStore::new(device);
            let net = GraphTransformerGfn::with_config(&vars.root(), network);
            // Shallow handles on the network's own storage.
            let mut own = vars.variables();
            for request in inbox {
                tch::no_grad(|| {
                    for (name, value) in &request.weights {
                        if let Some(t) = own.get_mut(name) {
                            t.copy_(value);
                        }
                    }
                });
                let batch = super::rng::with_seed(request.seed, || {
                    sample_batch(&net, &mdp, request.n, request.decoupled)
                });
                let ahead = Ahead {
                    batch,
                    after: request.after,
                    scored: None,
                };
                let sent = match &sampled_to {
                    Destination::Learner(to) => to.send(Ok(ahead)).is_ok(),
                    Destination::Scorer(to) => to.send((ahead, request.step)).is_ok(),
                };
                if !sent {
                    break;
                }
            }
        }));
        Pipeline {
            requests: Some(requests),
            results,
            threads,
            in_flight: 0,
            depth,
        }
    }

    /// Asks for the batch of step `step`, sampled with a copy of `weights` (those after `after`
    /// updates).
    pub fn request(
        &mut self,
        weights: &VarStore,
        seed: i64,
        (n, decoupled): (usize, bool),
        step: usize,
        after: usize,
    ) -> Result<(), TrainError> {
        let weights = tch::no_grad(|| {
            weights
                .variables()
                .into_iter()
                .map(|(name, t)| (name, t.copy()))
                .collect()
        });
        let request = Request {
            weights,
            seed,
            n,
            decoupled,
            step,
            after,
        };
        self.requests
            .as_ref()
            .and_then(|r| r.send(request).ok())
            .ok_or(TrainError::SamplerStopped)?;
        self.in_flight += 1;
        Ok(())
    }

    /// Requests kept ahead of the learner.
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// Requests sent and not yet received.
    pub fn in_flight(&self) -> usize {
        self.in_flight
    }

    /// The batch of the oldest request (waits for it); a scorer that could not score it is the
    /// error.
    pub fn receive(&mut self) -> Result<Ahead, TrainError> {
        let ahead = self
            .results
            .recv()
            .map_err(|_| TrainError::SamplerStopped)?;
        self.in_flight -= 1;
        Ok(ahead?)
    }
}

/// The scoring thread: each sampled batch, in order, scored under the objective and the budget.
/// A scorer that cannot score ends it, after sending the error.
fn score_ahead(
    mdp: &FragmentMdp,
    mut scoring: Scoring,
    inbox: Receiver<(Ahead, usize)>,
    outbox: Sender<Result<Ahead, ScorerError>>,
) {
    let builder = match MoleculeBuilder::new(mdp.library()) {
        Ok(builder) => builder,
        Err(e) => {
            tracing::error!("the pipeline's scoring thread could not start: {e}");
            return;
        }
    };
    for (mut ahead, step) in inbox {
        let mut admission = Admission::new(&scoring.called, scoring.budget);
        let scored = score_trajectories(
            mdp,
            &builder,
            &scoring.objective,
            &ahead.batch.trajectories,
            step,
            &mut |s| admission.admit(s),
        );
        let new = admission.into_new();
        let scored = match scored {
            Ok(scored) => scored,
            Err(e) => {
                let _ = outbox.send(Err(e));
                break;
            }
        };
        scoring.called.extend(new);
        ahead.scored = Some(scored);
        if outbox.send(Ok(ahead)).is_err() {
            break;
        }
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // Closing the request channel ends the threads' loops after their current batch.
        self.requests.take();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}
