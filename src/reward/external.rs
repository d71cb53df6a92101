//! External scorers: components scored outside fragflow, on a batch's canonical SMILES after the
//! molecules are prepared: a child process (`command`) or an HTTP endpoint (`http`), both speaking
//! [`super::protocol`], their verdicts kept in the objective's [`ScoreCache`].
//!
//! A batch's external verdicts are had in one step of their own ([`External::verdicts`], between
//! the proxy's forward pass and the combination), so that a thread may run it for one batch while
//! the next is prepared (train::pipeline). Such a step may defer the SMILES that another batch in
//! flight is sending: they are resolved afterwards ([`External::resolve`]), from the cache, so that no
//! molecule is sent twice.

use std::collections::HashSet;
use std::sync::Mutex;

use super::cache::{OracleCounts, ScoreCache, Verdict};
use super::command::CommandScorer;
use super::http::HttpScorer;
use super::protocol::{ScorerError, Scores};

/// One external component's scorer.
pub enum ExternalScorer {
    /// A process serves one batch at a time.
    Command(Mutex<CommandScorer>),
    Http(HttpScorer),
}

impl ExternalScorer {
    /// One score or the scorer's reason per SMILES, in order.
    pub fn score(&self, smiles: &[String]) -> Result<Scores, ScorerError> {
        match self {
            // A scorer that panicked mid-batch was left to be killed and restarted: take it back.
            ExternalScorer::Command(scorer) => scorer
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .score(smiles),
            ExternalScorer::Http(scorer) => scorer.score(smiles),
        }
    }
}

/// An external component: where its value goes in a molecule's raw values, its identity in the
/// score cache, and its scorer.
pub struct ExternalSlot {
    pub slot: usize,
    pub identity: String,
    pub scorer: ExternalScorer,
}

/// A molecule still standing for a component: its index in the batch and its SMILES.
type Standing<'a> = (usize, &'a String);

/// An objective's external components and the cache of their verdicts.
#[derive(Default)]
pub struct External {
    pub slots: Vec<ExternalSlot>,
    pub cache: ScoreCache,
}

/// A batch's external verdicts: per external component (in the objective's order), per molecule
/// that stood when it was asked, its index in the batch and its verdict (None: deferred); and how
/// they were had.
#[derive(Debug, Default)]
pub struct Verdicts {
    pub per_slot: Vec<Vec<(usize, Option<Verdict>)>>,
    pub counts: OracleCounts,
}

impl External {
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Each component's verdicts on the molecules `smiles` names (None: no molecule), through the
    /// cache, one request per component for what it has no verdict on; a molecule an earlier
    /// component rejected is not sent to the next. SMILES in `defer` are neither looked up nor
    /// sent: their verdicts are left None, for [`External::resolve`].
    pub fn verdicts(
        &self,
        smiles: &[Option<String>],
        defer: &HashSet<String>,
    ) -> Result<Verdicts, ScorerError> {
        let mut rejected = vec![false; smiles.len()];
        let mut verdicts = Verdicts::default();
        for ExternalSlot {
            identity, scorer, ..
        } in &self.slots
        {
            let (now, later): (Vec<Standing>, Vec<Standing>) = smiles
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.as_ref().filter(|_| !rejected[i]).map(|s| (i, s)))
                .partition(|(_, s)| !defer.contains(*s));
            let asked: Vec<String> = now.iter().map(|(_, s)| (*s).clone()).collect();
            let (had, counts) = self.cache.score(identity, &asked, |s| scorer.score(s))?;
            verdicts.counts.add(counts);
            let mut entries: Vec<(usize, Option<Verdict>)> = now
                .iter()
                .zip(had)
                .map(|(&(i, _), v)| {
                    rejected[i] |= v.is_err();
                    (i, Some(v))
                })
                .collect();
            entries.extend(later.iter().map(|&(i, _)| (i, None)));
            entries.sort_by_key(|(i, _)| *i);
            verdicts.per_slot.push(entries);
        }
        Ok(verdicts)
    }

    /// Fills in the deferred verdicts, through the cache (where the batch that was sending them
    /// has put them by now: they count as cached). A molecule an earlier component rejected is
    /// dropped from the later ones, as [`External::verdicts`] would not have sent it.
    pub fn resolve(
        &self,
        smiles: &[Option<String>],
        verdicts: &mut Verdicts,
    ) -> Result<(), ScorerError> {
        let mut rejected = vec![false; smiles.len()];
        for (slot, entries) in self.slots.iter().zip(&mut verdicts.per_slot) {
            entries.retain(|(i, v)| v.is_some() || !rejected[*i]);
            let deferred: Vec<usize> = (0..entries.len())
                .filter(|&k| entries[k].1.is_none())
                .collect();
            if !deferred.is_empty() {
                let asked: Vec<String> = deferred
                    .iter()
                    .map(|&k| smiles[entries[k].0].clone().unwrap_or_default())
                    .collect();
                let (had, counts) = self
                    .cache
                    .score(&slot.identity, &asked, |s| slot.scorer.score(s))?;
                verdicts.counts.add(counts);
                for (k, v) in deferred.into_iter().zip(had) {
                    entries[k].1 = Some(v);
                }
            }
            for (i, v) in entries.iter() {
                rejected[*i] |= matches!(v, Some(Err(_)));
            }
        }
        Ok(())
    }
}
