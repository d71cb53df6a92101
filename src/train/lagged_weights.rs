//! The EMA sampling weights after each of a pipelined run's last updates, the ones its batches
//! ahead are sampled with, kept so that a checkpoint can hold them.
//!
//! With `pipeline_depth` = L, the batch learned as update j is sampled with the weights after
//! a(j) = max(0, j − 1 − L) updates. After s updates an uninterrupted run has the batches of steps
//! s + 1 ..= s + L requested, made with the weights after max(0, s − L) ..= s − 1 updates: the
//! checkpoint keeps those, and a resumed run requests the same batches with the same weights and
//! seeds, so that it makes exactly the batches of the uninterrupted run (also when it is resumed
//! to more steps than it was started with, whose last requests were never sent).

use std::collections::VecDeque;
use std::path::Path;

use tch::nn::VarStore;
use tch::Tensor;

use super::error::TrainError;

/// A network's weights by variable name.
pub type Weights = Vec<(String, Tensor)>;

/// The weights after each of the last updates, oldest first, by the number of updates.
pub struct LaggedWeights {
    depth: usize,
    kept: VecDeque<(usize, Weights)>,
}

impl LaggedWeights {
    pub fn new(depth: usize) -> Self {
        LaggedWeights {
            depth,
            kept: VecDeque::new(),
        }
    }

    /// Requests kept ahead of the learner, L.
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// The update after which the batch learned as update `step` is sampled, a(step).
    pub fn sampled_after(&self, step: usize) -> usize {
        step.saturating_sub(1 + self.depth)
    }

    /// Keeps a copy of `sampling` as the weights after `after` updates (once), and returns handles
    /// on it.
    pub fn keep(&mut self, after: usize, sampling: &VarStore) -> Weights {
        let at = match self.kept.iter().position(|(a, _)| *a == after) {
            Some(at) => at,
            None => {
                let copy = tch::no_grad(|| {
                    sampling
                        .variables()
                        .into_iter()
                        .map(|(name, t)| (name, t.copy()))
                        .collect()
                });
                self.kept.push_back((after, copy));
                self.kept.len() - 1
            }
        };
        handles(&self.kept[at].1)
    }

    /// Drops what no later request needs once the requests after `step` updates are sent: the
    /// checkpoint after the next update keeps a(step + 2) ..= step, that is from step + 1 − L.
    pub fn forget_once_sent(&mut self, step: usize) {
        let oldest = (step + 1).saturating_sub(self.depth);
        self.kept.retain(|(a, _)| *a >= oldest);
    }

    /// The weights after `after` updates (handles on the kept tensors), if they are kept.
    pub fn get(&self, after: usize) -> Option<Weights> {
        self.kept
            .iter()
            .find(|(a, _)| *a == after)
            .map(|(_, w)| handles(w))
    }

    /// The kept update counts, oldest first (the checkpoint's record of the file).
    pub fn afters(&self) -> Vec<usize> {
        self.kept.iter().map(|(a, _)| *a).collect()
    }

    /// Writes every kept set as safetensors, each variable named `{after}/{name}`.
    pub fn save(&self, path: &Path) -> Result<(), TrainError> {
        let named: Vec<(String, &Tensor)> = self
            .kept
            .iter()
            .flat_map(|(a, w)| w.iter().map(move |(name, t)| (format!("{a}/{name}"), t)))
            .collect();
        Ok(Tensor::write_safetensors(&named, path)?)
    }

    /// Reads the sets `afters` from `path` (written by [`LaggedWeights::save`]); each must have
    /// exactly the variables and shapes of `sampling`, the network they will be copied into.
    pub fn load(
        &mut self,
        path: &Path,
        afters: &[usize],
        sampling: &VarStore,
    ) -> Result<(), TrainError> {
        let mismatch = |what: String| TrainError::Io(format!("{}: {what}", path.display()));
        let mut read = Tensor::read_safetensors(path)?;
        let expected = sampling.variables();
        self.kept.clear();
        for &after in afters {
            let prefix = format!("{after}/");
            let mut weights: Weights = Vec::new();
            read.retain(|(name, t)| match name.strip_prefix(&prefix) {
                Some(var) => {
                    weights.push((var.to_owned(), t.shallow_clone()));
                    false
                }
                None => true,
            });
            if weights.len() != expected.len() {
                return Err(mismatch(format!(
                    "{} variables after {after} updates, where the network has {}",
                    weights.len(),
                    expected.len()
                )));
            }
            for (var, t) in &weights {
                match expected.get(var) {
                    Some(e) if e.size() == t.size() => {}
                    _ => {
                        return Err(mismatch(format!(
                            "{var} after {after} updates is not a variable of this network's \
                             shape"
                        )))
                    }
                }
            }
            self.kept.push_back((after, weights));
        }
        Ok(())
    }
}

/// Handles on the same tensors (no copy).
fn handles(weights: &Weights) -> Weights {
    weights
        .iter()
        .map(|(name, t)| (name.clone(), t.shallow_clone()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn store(value: f64) -> VarStore {
        let vars = VarStore::new(tch::Device::Cpu);
        let _ = vars.root().var("w", &[2], tch::nn::Init::Const(value));
        vars
    }

    #[test]
    fn the_schedule_and_what_is_kept_follow_the_depth() {
        let mut lagged = LaggedWeights::new(3);
        assert_eq!(
            (1..=7).map(|j| lagged.sampled_after(j)).collect::<Vec<_>>(),
            [0, 0, 0, 0, 1, 2, 3]
        );
        for after in 0..6 {
            lagged.keep(after, &store(after as f64));
            lagged.keep(after, &store(-1.0));
            lagged.forget_once_sent(after);
        }
        // After 6 updates the requests of steps 7, 8 and 9 were made after 3, 4 and 5.
        assert_eq!(lagged.afters(), [3, 4, 5]);
        let w = lagged.get(4).unwrap();
        assert_eq!(w[0].1.double_value(&[0]), 4.0);
        assert!(lagged.get(2).is_none());
    }

    #[test]
    fn a_saved_set_loads_back_and_a_foreign_network_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lagged.safetensors");
        let mut lagged = LaggedWeights::new(2);
        lagged.keep(0, &store(0.5));
        lagged.keep(1, &store(1.5));
        lagged.save(&path).unwrap();
        let mut back = LaggedWeights::new(2);
        back.load(&path, &[0, 1], &store(0.0)).unwrap();
        assert_eq!(back.afters(), [0, 1]);
        assert_eq!(back.get(1).unwrap()[0].1.double_value(&[1]), 1.5);
        let other = VarStore::new(tch::Device::Cpu);
        let _ = other.root().var("w", &[3], tch::nn::Init::Const(0.0));
        let err = back.load(&path, &[0, 1], &other).unwrap_err().to_string();
        assert!(
            err.contains("not a variable of this network's shape"),
            "{err}"
        );
        let err = back.load(&path, &[7], &store(0.0)).unwrap_err().to_string();
        assert!(err.contains("0 variables after 7 updates"), "{err}");
    }
}
