//! The score cache: each external scorer's verdict on a molecule (a score, or its reason for none),
//! kept under the scorer's identity ([`super::component::Component::scorer_identity`]) and the
//! molecule's canonical SMILES, so that a molecule is sent to a scorer once: within a batch, over a
//! run, and, with a [`ScoreStore`] (the service's database), across runs, jobs and the workers of a
//! fleet. A rejection is a verdict too, and is kept: a scorer that rejected a molecule is not asked
//! again until its `version` changes. A scorer that could not answer at all leaves nothing here.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use serde::Serialize;

use super::protocol::{ScorerError, Scores};

/// One scorer's verdict on one molecule: its raw score, or why it gave none.
pub type Verdict = Result<f64, String>;

/// Verdicts kept where every process that scores can read them (the service's database).
pub trait ScoreStore: Send + Sync {
    /// The stored verdicts of scorer `scorer` on each SMILES, in order (None where there is none).
    fn get(&self, scorer: &str, smiles: &[String]) -> Result<Vec<Option<Verdict>>, String>;

    /// Stores verdicts of `scorer`; one already stored (by another process meanwhile) is kept.
    fn put(&self, scorer: &str, verdicts: &[(String, Verdict)]) -> Result<(), String>;
}

/// How a batch's external verdicts were had, summed over the external components: `cached` from
/// the cache (a SMILES repeated within the batch counts as cached after its first), `fresh` from
/// the scorer, and `failed` the verdicts of either kind that were rejections.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct OracleCounts {
    pub cached: usize,
    pub fresh: usize,
    pub failed: usize,
}

impl OracleCounts {
    pub fn add(&mut self, other: OracleCounts) {
        self.cached += other.cached;
        self.fresh += other.fresh;
        self.failed += other.failed;
    }
}

/// The verdicts this process has seen, in front of an optional shared [`ScoreStore`].
#[derive(Default)]
pub struct ScoreCache {
    memory: Mutex<HashMap<(String, String), Verdict>>,
    /// Set once, before scoring starts (scoring may then be on another thread).
    store: OnceLock<Arc<dyn ScoreStore>>,
}

impl ScoreCache {
    /// Puts `store` behind this cache; a cache that has one keeps it.
    pub fn set_store(&self, store: Arc<dyn ScoreStore>) {
        let _ = self.store.set(store);
    }

    /// The verdicts of scorer `identity` on `smiles`, in order: each distinct SMILES not cached is
    /// sent once through `score`, and its verdict kept (in the store too) before this returns.
    pub fn score(
        &self,
        identity: &str,
        smiles: &[String],
        score: impl FnOnce(&[String]) -> Result<Scores, ScorerError>,
    ) -> Result<(Vec<Verdict>, OracleCounts), ScorerError> {
        let mut known: HashMap<String, Verdict> = HashMap::new();
        let mut missing: Vec<String> = Vec::new();
        {
            let memory = self.memory.lock().unwrap_or_else(|e| e.into_inner());
            for s in smiles {
                if known.contains_key(s) || missing.contains(s) {
                    continue;
                }
                match memory.get(&(identity.to_owned(), s.clone())) {
                    Some(v) => {
                        known.insert(s.clone(), v.clone());
                    }
                    None => missing.push(s.clone()),
                }
            }
        }
        if let (Some(store), false) = (self.store.get(), missing.is_empty()) {
            let stored = store.get(identity, &missing).map_err(ScorerError::Cache)?;
            let mut still = Vec::new();
            for (s, verdict) in missing.into_iter().zip(stored) {
                match verdict {
                    Some(v) => {
                        known.insert(s, v);
                    }
                    None => still.push(s),
                }
            }
            missing = still;
        }
        if !missing.is_empty() {
            let fresh: Vec<(String, Verdict)> =
                missing.iter().cloned().zip(score(&missing)?).collect();
            if let Some(store) = self.store.get() {
                store.put(identity, &fresh).map_err(ScorerError::Cache)?;
            }
            known.extend(fresh);
        }
        {
            let mut memory = self.memory.lock().unwrap_or_else(|e| e.into_inner());
            for (s, v) in &known {
                memory
                    .entry((identity.to_owned(), s.clone()))
                    .or_insert_with(|| v.clone());
            }
        }
        let mut unsent: std::collections::HashSet<&String> = missing.iter().collect();
        let mut counts = OracleCounts::default();
        let verdicts = smiles
            .iter()
            .map(|s| {
                if unsent.remove(s) {
                    counts.fresh += 1;
                } else {
                    counts.cached += 1;
                }
                let verdict = known[s].clone();
                counts.failed += usize::from(verdict.is_err());
                verdict
            })
            .collect();
        Ok((verdicts, counts))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A store in memory, counting what it is asked.
    #[derive(Default)]
    struct Shared {
        rows: Mutex<HashMap<(String, String), Verdict>>,
    }

    impl ScoreStore for Shared {
        fn get(&self, scorer: &str, smiles: &[String]) -> Result<Vec<Option<Verdict>>, String> {
            let rows = self.rows.lock().unwrap();
            Ok(smiles
                .iter()
                .map(|s| rows.get(&(scorer.to_owned(), s.clone())).cloned())
                .collect())
        }

        fn put(&self, scorer: &str, verdicts: &[(String, Verdict)]) -> Result<(), String> {
            let mut rows = self.rows.lock().unwrap();
            for (s, v) in verdicts {
                rows.entry((scorer.to_owned(), s.clone()))
                    .or_insert_with(|| v.clone());
            }
            Ok(())
        }
    }

    fn strings(xs: &[&str]) -> Vec<String> {
        xs.iter().map(|s| (*s).to_owned()).collect()
    }

    /// A scorer giving each SMILES its length, rejecting "X", and recording what it was sent.
    fn scorer(sent: &Mutex<Vec<String>>) -> impl Fn(&[String]) -> Result<Scores, ScorerError> + '_ {
        move |smiles| {
            sent.lock().unwrap().extend(smiles.iter().cloned());
            Ok(smiles
                .iter()
                .map(|s| {
                    if s == "X" {
                        Err("rejected".to_owned())
                    } else {
                        Ok(s.len() as f64)
                    }
                })
                .collect())
        }
    }

    #[test]
    fn each_molecule_is_sent_once_per_scorer() {
        let sent = Mutex::new(Vec::new());
        let cache = ScoreCache::default();
        let (v, counts) = cache
            .score("a", &strings(&["CC", "X", "CC", "CCO"]), scorer(&sent))
            .unwrap();
        assert_eq!(
            v,
            vec![Ok(2.0), Err("rejected".to_owned()), Ok(2.0), Ok(3.0)]
        );
        assert_eq!(
            counts,
            OracleCounts {
                cached: 1,
                fresh: 3,
                failed: 1
            }
        );
        let (v, counts) = cache
            .score("a", &strings(&["X", "CCO", "N"]), scorer(&sent))
            .unwrap();
        assert_eq!(v[0], Err("rejected".to_owned()));
        assert_eq!(v[2], Ok(1.0));
        assert_eq!(
            counts,
            OracleCounts {
                cached: 2,
                fresh: 1,
                failed: 1
            }
        );
        // Another scorer (another identity) is asked afresh.
        cache.score("b", &strings(&["CC"]), scorer(&sent)).unwrap();
        assert_eq!(
            *sent.lock().unwrap(),
            strings(&["CC", "X", "CCO", "N", "CC"])
        );
    }

    #[test]
    fn a_shared_store_serves_another_process() {
        let shared: Arc<dyn ScoreStore> = Arc::new(Shared::default());
        let sent = Mutex::new(Vec::new());
        let first = ScoreCache::default();
        first.set_store(shared.clone());
        first
            .score("a", &strings(&["CC", "X"]), scorer(&sent))
            .unwrap();
        let second = ScoreCache::default();
        second.set_store(shared);
        let (v, counts) = second
            .score("a", &strings(&["X", "CC", "N"]), scorer(&sent))
            .unwrap();
        assert_eq!(v, vec![Err("rejected".to_owned()), Ok(2.0), Ok(1.0)]);
        assert_eq!((counts.cached, counts.fresh, counts.failed), (2, 1, 1));
        assert_eq!(*sent.lock().unwrap(), strings(&["CC", "X", "N"]));
    }

    #[test]
    fn a_scorer_that_cannot_answer_leaves_nothing_cached() {
        let cache = ScoreCache::default();
        let err = cache.score("a", &strings(&["CC"]), |_| {
            Err(ScorerError::Cache("down".into()))
        });
        assert!(err.is_err());
        let sent = Mutex::new(Vec::new());
        let (_, counts) = cache.score("a", &strings(&["CC"]), scorer(&sent)).unwrap();
        assert_eq!(counts.fresh, 1);
    }
}
