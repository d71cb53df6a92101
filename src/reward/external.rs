//! External scorers: components scored outside fragflow, on a batch's canonical SMILES after the
//! molecules are prepared: a child process (`command`) or an HTTP endpoint (`http`), both speaking
//! [`super::protocol`].

use std::sync::Mutex;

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
