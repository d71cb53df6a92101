//! libtorch's default CPU generator, which Gumbel-max sampling and weight initialisation draw from,
//! is one per process. A run is exact (resume equals a straight run) because it reseeds that
//! generator from (seed, step) before sampling each batch; a second sampler in the same process (a
//! run beside it in the service, an evaluate job, `/sample`) reseeding or drawing in between would
//! silently change the batch. So every seed-then-draw section holds this lock: concurrent users of
//! the generator take turns, each with the stream its seed gives.

use std::sync::Mutex;

static GENERATOR: Mutex<()> = Mutex::new(());

/// Seeds libtorch's generator with `seed` and runs `draw` while no other thread can use it.
pub fn with_seed<T>(seed: i64, draw: impl FnOnce() -> T) -> T {
    // A panic while drawing leaves nothing to repair: the next user reseeds.
    let _turn = GENERATOR
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    tch::manual_seed(seed);
    draw()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Threads drawing at the same time each get their own seed's stream.
    #[test]
    fn concurrent_draws_are_each_their_seeds() {
        let draw = |seed| {
            with_seed(seed, || {
                Vec::<f32>::try_from(tch::Tensor::rand(
                    [64],
                    (tch::Kind::Float, tch::Device::Cpu),
                ))
                .unwrap()
            })
        };
        let alone: Vec<Vec<f32>> = (0..4).map(draw).collect();
        let together: Vec<Vec<f32>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..4)
                .map(|seed| s.spawn(move || (0..20).map(|_| draw(seed)).collect::<Vec<_>>()))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap().pop().unwrap())
                .collect()
        });
        assert_eq!(alone, together);
    }
}
