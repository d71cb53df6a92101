//! The external scorers' protocol, one JSON object each way per batch, the same for a `command`
//! component (one line on stdin, one on stdout) and an `http` component (a POST body and its
//! response):
//!
//!   request: {"id": 7, "smiles": ["CCO", "c1ccccc1"]}
//!   reply:   {"id": 7, "scores": [0.41, null], "errors": [null, "no 3D conformer"]}
//!
//! `scores` has one number or null per SMILES, in order; `errors` (optional) one message or null
//! per SMILES, saying why a score is null. A scorer that cannot keep to it ends in [`ScorerError`].

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why an external scorer could not score a batch at all, whichever way it is reached (a molecule
/// it rejects is not this).
#[derive(Debug, Clone, Error)]
pub enum ScorerError {
    #[error(
        "the scorer of component `{component}` failed {failures} time(s) in a row; the last: \
         {last}. Fix the scorer and resume the run. Its last stderr lines:\n{stderr}"
    )]
    CrashLoop {
        component: String,
        failures: u32,
        last: String,
        stderr: String,
    },
    #[error(
        "the endpoint of component `{component}` failed {failures} time(s) in a row; the last: \
         {last}. Fix the endpoint (or its URL) and resume the run"
    )]
    Endpoint {
        component: String,
        failures: u32,
        last: String,
    },
    #[error(
        "component `{component}` sends a bearer token from the environment variable `{variable}`, \
         which is not set (or not UTF-8) in the process that scores"
    )]
    NoToken { component: String, variable: String },
    /// The thread scoring a batch's external components panicked.
    #[error("the thread scoring a batch's external components panicked (see the log)")]
    Panicked,
    /// The shared score cache (the database) could not be read or written.
    #[error("the score cache: {0}")]
    Cache(String),
}

/// One score, or the scorer's reason for giving none, per SMILES of a request, in order.
pub type Scores = Vec<Result<f64, String>>;

/// One batch's request.
#[derive(Serialize)]
pub struct Request<'a> {
    pub id: u64,
    pub smiles: &'a [String],
}

impl Request<'_> {
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a request of strings serialises")
    }
}

#[derive(Deserialize)]
struct Reply {
    id: u64,
    scores: Vec<Option<f64>>,
    #[serde(default)]
    errors: Option<Vec<Option<String>>>,
}

/// The scores of a reply to request `id` for `n` SMILES: one score or the scorer's reason per
/// SMILES; or why the reply is not the protocol's (which makes the attempt a failed one).
pub fn read_reply(text: &str, id: u64, n: usize) -> Result<Scores, String> {
    let reply: Reply = serde_json::from_str(text).map_err(|e| {
        format!(
            "its reply is not the protocol's ({e}): {:?}",
            text.chars().take(200).collect::<String>()
        )
    })?;
    if reply.id != id {
        return Err(format!(
            "it replied to request {} while request {id} was waiting",
            reply.id
        ));
    }
    if reply.scores.len() != n {
        return Err(format!(
            "it gave {} scores for {n} SMILES",
            reply.scores.len()
        ));
    }
    let errors = reply.errors.unwrap_or_default();
    if !errors.is_empty() && errors.len() != n {
        return Err(format!(
            "it gave {} errors for {n} SMILES (give none, or one per SMILES)",
            errors.len()
        ));
    }
    Ok(reply
        .scores
        .into_iter()
        .enumerate()
        .map(|(k, score)| {
            score.ok_or_else(|| match errors.get(k) {
                Some(Some(message)) => format!("the scorer rejected it: {message}"),
                _ => "the scorer gave no score (null) and no error".to_owned(),
            })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_read_whole_or_refused() {
        let ok = read_reply(
            r#"{"id": 3, "scores": [0.5, null], "errors": [null, "bad"]}"#,
            3,
            2,
        );
        let ok = ok.unwrap();
        assert_eq!(ok[0], Ok(0.5));
        assert!(ok[1].as_ref().unwrap_err().contains("bad"));
        let silent = read_reply(r#"{"id": 3, "scores": [null]}"#, 3, 1).unwrap();
        assert!(silent[0].as_ref().unwrap_err().contains("no error"));
        for (text, why) in [
            (r#"{"id": 4, "scores": [1]}"#, "request 3"),
            (r#"{"id": 3, "scores": [1, 2]}"#, "2 scores for 1"),
            (
                r#"{"id": 3, "scores": [1], "errors": [null, null]}"#,
                "2 errors",
            ),
            (r#"{"id": 3, "scores": ["1"]}"#, "not the protocol's"),
            ("hello", "not the protocol's"),
        ] {
            let err = read_reply(text, 3, 1).unwrap_err();
            assert!(err.contains(why), "{text}: {err}");
        }
    }
}
