//! `--pipeline`: the batches to come are made on other threads while the current one is learned.
//!
//! The sampler thread owns a copy of the sampling network. Each request carries a snapshot of the
//! EMA weights as they were when it was sent. Without external scorers one request is ahead: the
//! batch learned at step k was sampled with the EMA weights of step k − 2, one update staler than
//! without the pipeline (the reference's sampling workers are stale in the same way). With external
//! scorers a scoring thread follows the sampler, so that a slow scorer works on batch k + 1 while
//! the sampler draws k + 2 and the learner learns k: two requests are ahead, and the batch learned
//! at step k was sampled with the weights of step k − 3. `pipeline_depth` = L keeps L requests
//! ahead instead: once the first L + 1 batches (all sampled by the initial weights) are learned,
//! every batch is L updates stale, as the paper code's 8 data-loader workers make them with
//! L = 16 (each worker 2 batches ahead). Each batch's lag is recorded (`policy_lag`). The trainer
//! keeps the weights of the requests ahead (train::lagged_weights) and its checkpoint holds them,
//! so that a resumed pipelined run sends the requests of the uninterrupted run.
//!
//! The scoring thread keeps the oracle budget itself, over the molecules called so far, in batch
//! order: the same admission as scoring in the learner's thread. It hands each batch's external
//! requests to a thread of their own and goes on to the next batch, so that the scorer is not idle
//! while a batch's last requests are answered (see `score_ahead`). When the learner is done with the
//! pipeline (a stop, an error, the run's end) the threads take no new batch, and the scoring thread
//! ends only once the verdicts it asked for are had: they reach the score cache, where a resumed
//! run finds them, and no scorer is left working for a process that has gone.
//!
//! Random numbers: the learner draws none, so the sampler reseeding libtorch's generator per step
//! keeps a pipelined run reproducible for a given thread count.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::{bounded, never, select, unbounded, Receiver, RecvError, Sender};
use tch::nn::VarStore;
use tch::Device;

use super::error::TrainError;
use super::lagged_weights::Weights;
use super::sampler::{sample_batch, SampledBatch};
use super::score::{build_molecules, samples_of, Admission, ScoredTrajectories};
use crate::chem::Fingerprint;
use crate::env::{FragmentMdp, MoleculeBuilder};
use crate::models::{GraphTransformerConfig, GraphTransformerGfn};
use crate::reward::{combine, proxy_pass, Objective, Proxied, ScorerError, Verdicts};

/// What the sampler thread is asked for: `n` trajectories from these weights (those after `after`
/// updates) with this seed, for step `step`.
struct Request {
    weights: Weights,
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
/// and its oracle budget with the molecules called so far (only kept under a budget).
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
    /// Requests kept ahead of the learner ([`depth`]).
    depth: usize,
    /// Set when the learner is done (a stop, an error, the run's end): the threads take no new
    /// batch, and finish only the verdicts already asked for.
    cancelled: Arc<AtomicBool>,
}

/// Requests kept ahead of the learner: `pipeline_depth`, by default 1, or 2 with a scoring thread.
pub fn depth(configured: Option<usize>, scoring: bool) -> usize {
    configured.unwrap_or(if scoring { 2 } else { 1 })
}

impl Pipeline {
    pub fn start(
        mdp: FragmentMdp,
        network: GraphTransformerConfig,
        device: Device,
        scoring: Option<Scoring>,
        depth: usize,
    ) -> Self {
        let (requests, inbox) = unbounded::<Request>();
        let (outbox, results) = unbounded::<Result<Ahead, ScorerError>>();
        let cancelled = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let sampled_to = match scoring {
            None => Destination::Learner(outbox),
            Some(scoring) => {
                let (to_scorer, scorer_inbox) = unbounded();
                let scorer_mdp = mdp.clone();
                let cancelled = Arc::clone(&cancelled);
                threads.push(std::thread::spawn(move || {
                    score_ahead(&scorer_mdp, scoring, scorer_inbox, outbox, &cancelled)
                }));
                Destination::Scorer(to_scorer)
            }
        };
        let sampler_cancelled = Arc::clone(&cancelled);
        threads.push(std::thread::spawn(move || {
            crate::runtime::flush_denormals();
            let vars = VarStore::new(device);
            let net = GraphTransformerGfn::with_config(&vars.root(), network);
            // Shallow handles on the network's own storage.
            let mut own = vars.variables();
            for request in inbox {
                if sampler_cancelled.load(Ordering::Relaxed) {
                    break;
                }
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
            cancelled,
        }
    }

    /// Asks for the batch of step `step`, sampled with `weights` (those after `after` updates; the
    /// sampler thread only reads them).
    pub fn request(
        &mut self,
        weights: Weights,
        seed: i64,
        (n, decoupled): (usize, bool),
        step: usize,
        after: usize,
    ) -> Result<(), TrainError> {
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

/// A batch whose external verdicts are being had on a thread of their own, with what the rest of
/// its scoring needs.
struct InFlight {
    ahead: Ahead,
    step: usize,
    kept: Vec<usize>,
    fingerprints: Vec<Option<Fingerprint>>,
    proxied: Proxied,
    smiles: Vec<Option<String>>,
    /// Where its verdicts thread sends them; closed without a message if that thread panicked.
    verdicts: Receiver<Outcome>,
}

/// A batch's external verdicts, or why the scorers could not give them.
type Outcome = Result<Verdicts, ScorerError>;

/// What the scoring thread waits for: the next sampled batch (an error once the sampler is gone), or
/// the verdicts of the batch in flight.
enum Event {
    Sampled(Result<(Ahead, usize), RecvError>),
    Verdicts(Result<Outcome, RecvError>),
}

/// The scoring thread: each sampled batch, in order, built into molecules under the budget and
/// through the proxy here, then its external verdicts on a thread of their own, so that the next
/// batch's requests start while this one's last are still out: a slow scorer is kept busy across
/// batch boundaries (the components' concurrency limits hold across both). A batch's SMILES that
/// the batch before it is sending are deferred, and read from the cache once that one is done:
/// nothing is sent twice. A scorer that cannot score ends the thread, after sending the error.
/// The thread never ends with verdicts still being had: those asked for are awaited, so that they
/// reach the cache (and its store) and the scorer is not left working for a process that is gone.
fn score_ahead(
    mdp: &FragmentMdp,
    mut scoring: Scoring,
    inbox: Receiver<(Ahead, usize)>,
    outbox: Sender<Result<Ahead, ScorerError>>,
    cancelled: &AtomicBool,
) {
    let builder = match MoleculeBuilder::new(mdp.library()) {
        Ok(builder) => builder,
        Err(e) => {
            tracing::error!("the pipeline's scoring thread could not start: {e}");
            return;
        }
    };
    let objective = &scoring.objective;
    let external = objective.external();
    let finish = |f: InFlight, verdicts: Result<Outcome, RecvError>| -> bool {
        let verdicts = verdicts
            .unwrap_or(Err(ScorerError::Panicked))
            .and_then(|mut verdicts| {
                external.resolve(&f.smiles, &mut verdicts)?;
                Ok(verdicts)
            });
        let verdicts = match verdicts {
            Ok(verdicts) => verdicts,
            Err(e) => {
                let _ = outbox.send(Err(e));
                return false;
            }
        };
        let (scored, counts) = combine(objective, f.proxied, verdicts);
        let mut ahead = f.ahead;
        ahead.scored = Some(samples_of(
            mdp,
            &ahead.batch.trajectories,
            f.step,
            f.kept,
            f.fingerprints,
            scored,
            counts,
        ));
        outbox.send(Ok(ahead)).is_ok()
    };
    // Stands for the verdicts while none are out: a channel that never delivers.
    let idle = never();
    let mut flying: Option<InFlight> = None;
    loop {
        // The next batch, or the verdicts in flight if they come first.
        let event = {
            let verdicts = flying.as_ref().map_or(&idle, |f| &f.verdicts);
            select! {
                recv(inbox) -> sampled => Event::Sampled(sampled),
                recv(verdicts) -> verdicts => Event::Verdicts(verdicts),
            }
        };
        let (ahead, step) = match event {
            Event::Verdicts(verdicts) => {
                if let Some(f) = flying.take() {
                    if !finish(f, verdicts) {
                        return;
                    }
                }
                continue;
            }
            Event::Sampled(Ok(next)) if !cancelled.load(Ordering::Relaxed) => next,
            // The sampler is gone, or the learner: only the verdicts in flight are awaited.
            Event::Sampled(_) => {
                if let Some(f) = flying.take() {
                    let verdicts = f.verdicts.recv();
                    finish(f, verdicts);
                }
                return;
            }
        };
        let mut admission = Admission::new(&scoring.called, scoring.budget);
        let built = build_molecules(&builder, objective, &ahead.batch.trajectories, &mut |s| {
            admission.admit(s)
        });
        let new = admission.into_new();
        scoring.called.extend(new);
        let proxied = proxy_pass(objective, built.prepared, usize::MAX);
        let smiles = proxied.smiles();
        let defer: HashSet<String> = flying
            .as_ref()
            .map(|f| f.smiles.iter().flatten().cloned().collect())
            .unwrap_or_default();
        let (asked, scorers) = (smiles.clone(), objective.external());
        let (verdicts_to, verdicts) = bounded(1);
        std::thread::spawn(move || {
            let _ = verdicts_to.send(scorers.verdicts(&asked, &defer));
        });
        if let Some(f) = flying.take() {
            let earlier = f.verdicts.recv();
            if !finish(f, earlier) {
                let _ = verdicts.recv();
                return;
            }
        }
        flying = Some(InFlight {
            ahead,
            step,
            kept: built.kept,
            fingerprints: built.fingerprints,
            proxied,
            smiles,
            verdicts,
        });
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // The requests not yet taken are dropped; the batch being sampled and the verdicts being
        // had are finished (the verdicts reach the cache, for a resumed run), then the threads end.
        self.cancelled.store(true, Ordering::Relaxed);
        self.requests.take();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}
