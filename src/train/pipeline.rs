//! `--pipeline`: the next batch is sampled on a second thread while the current one is learned.
//!
//! The sampler thread owns a copy of the sampling network. Each request carries a snapshot of the
//! EMA weights as they were when it was sent, i.e. before the update that is learned meanwhile: the
//! batch learned at step k was sampled with the EMA weights of step k − 2, one update staler than
//! without the pipeline (the reference's sampling workers are stale in the same way).
//!
//! Random numbers: the learner draws none, so the sampler reseeding libtorch's generator per step
//! keeps a pipelined run reproducible for a given thread count.

use std::sync::mpsc::{channel, Receiver, Sender};
use std::thread::JoinHandle;
use std::time::Instant;

use tch::nn::VarStore;
use tch::{Device, Tensor};

use super::error::TrainError;
use super::sampler::{sample_batch, SampledBatch};
use crate::env::FragmentMdp;
use crate::models::{GraphTransformerConfig, GraphTransformerGfn};

/// What the sampler thread is asked for: `n` trajectories from these weights with this seed.
struct Request {
    weights: Vec<(String, Tensor)>,
    seed: i64,
    n: usize,
    decoupled: bool,
}

/// A batch (its policy recorded) and the seconds the sampler spent on it.
type Batch = (SampledBatch, f64);

/// A sampling network on its own thread, one request in flight at a time.
pub struct BackgroundSampler {
    requests: Option<Sender<Request>>,
    results: Receiver<Batch>,
    thread: Option<JoinHandle<()>>,
}

impl BackgroundSampler {
    pub fn start(mdp: FragmentMdp, network: GraphTransformerConfig, device: Device) -> Self {
        let (requests, inbox) = channel::<Request>();
        let (outbox, results) = channel::<Batch>();
        let thread = std::thread::spawn(move || {
            crate::runtime::flush_denormals();
            let vars = VarStore::new(device);
            let net = GraphTransformerGfn::with_config(&vars.root(), network);
            // Shallow handles on the network's own storage.
            let mut own = vars.variables();
            for request in inbox {
                let start = Instant::now();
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
                if outbox.send((batch, start.elapsed().as_secs_f64())).is_err() {
                    break;
                }
            }
        });
        BackgroundSampler {
            requests: Some(requests),
            results,
            thread: Some(thread),
        }
    }

    /// Asks for the next batch, sampled with a copy of `weights`.
    pub fn request(
        &self,
        weights: &VarStore,
        seed: i64,
        n: usize,
        decoupled: bool,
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
        };
        self.requests
            .as_ref()
            .and_then(|r| r.send(request).ok())
            .ok_or(TrainError::SamplerStopped)
    }

    /// The batch of the last request (waits for it).
    pub fn receive(&self) -> Result<Batch, TrainError> {
        self.results.recv().map_err(|_| TrainError::SamplerStopped)
    }
}

impl Drop for BackgroundSampler {
    fn drop(&mut self) {
        // Closing the request channel ends the thread's loop after its current batch.
        self.requests.take();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
