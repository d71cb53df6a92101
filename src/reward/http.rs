//! The `http` component: a scorer behind an HTTP endpoint. A batch is split into requests of at
//! most `max_batch` SMILES, at most `concurrency` of them in flight (across the batches being
//! scored at once: the limit is the component's); each is a POST of the request
//! ([`super::protocol`]) whose 2xx response body is the reply.
//!
//! A request that fails for a reason that may pass (no connection, a timeout, HTTP 429 or 5xx, a
//! reply that is not the protocol's) is sent again after an exponential backoff with jitter,
//! d_k = min(30 s, 0.25 s · 2^(k−1)) · u, u uniform in [0.5, 1.5), up to `max_failures` failed
//! attempts in a row; another 4xx (a wrong token, a wrong path) ends scoring at once. The bearer
//! token, when `token_env` names a variable, is read from the environment when scoring and sent
//! in the `Authorization` header only: it is in no config, log line or error.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Duration;

use rand::Rng;

use super::protocol::{read_reply, Request, ScorerError, Scores};

/// How an `http` component reaches its endpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct HttpSettings {
    pub url: String,
    /// How long one request may take, connection to response body.
    pub timeout: Duration,
    /// Failed attempts in a row, for one request, that end scoring.
    pub max_failures: u32,
    /// Requests in flight at once.
    pub concurrency: usize,
    /// Most SMILES in one request.
    pub max_batch: usize,
    /// The environment variable holding the bearer token, if the endpoint wants one.
    pub token_env: Option<String>,
}

/// Defaults of the keys only `http` takes.
pub const DEFAULT_CONCURRENCY: usize = 4;
pub const DEFAULT_MAX_BATCH: usize = 64;

/// One attempt's failure: worth another try, or not.
enum Failure {
    Retry(String),
    Fatal(String),
}

/// An `http` component's scorer (requests may run on several threads at once).
pub struct HttpScorer {
    component: String,
    settings: HttpSettings,
    agent: ureq::Agent,
    next_id: AtomicU64,
    /// Requests in flight, over every call scoring at once (at most `concurrency`).
    in_flight: Mutex<usize>,
    freed: Condvar,
}

impl HttpScorer {
    pub fn new(component: &str, settings: HttpSettings) -> Self {
        let agent = ureq::AgentBuilder::new()
            .timeout(settings.timeout)
            .max_idle_connections_per_host(settings.concurrency)
            .build();
        HttpScorer {
            component: component.to_owned(),
            settings,
            agent,
            next_id: AtomicU64::new(1),
            in_flight: Mutex::new(0),
            freed: Condvar::new(),
        }
    }

    /// Waits for a request's place under the concurrency limit, and holds it until `send` returns.
    fn within_limit<T>(&self, send: impl FnOnce() -> T) -> T {
        let limit = self.settings.concurrency.max(1);
        {
            let mut n = self.in_flight.lock().unwrap_or_else(|e| e.into_inner());
            while *n >= limit {
                n = self.freed.wait(n).unwrap_or_else(|e| e.into_inner());
            }
            *n += 1;
        }
        let result = send();
        *self.in_flight.lock().unwrap_or_else(|e| e.into_inner()) -= 1;
        self.freed.notify_one();
        result
    }

    /// One score or the endpoint's reason per SMILES, in order.
    pub fn score(&self, smiles: &[String]) -> Result<Scores, ScorerError> {
        if smiles.is_empty() {
            return Ok(Vec::new());
        }
        let token = match &self.settings.token_env {
            Some(variable) => Some(std::env::var(variable).map_err(|_| ScorerError::NoToken {
                component: self.component.clone(),
                variable: variable.clone(),
            })?),
            None => None,
        };
        let chunks: Vec<&[String]> = smiles.chunks(self.settings.max_batch.max(1)).collect();
        let results: Vec<Mutex<Option<Result<Scores, ScorerError>>>> =
            chunks.iter().map(|_| Mutex::new(None)).collect();
        let next = AtomicUsize::new(0);
        let failed = AtomicBool::new(false);
        std::thread::scope(|scope| {
            for _ in 0..self.settings.concurrency.clamp(1, chunks.len()) {
                scope.spawn(|| loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= chunks.len() || failed.load(Ordering::SeqCst) {
                        return;
                    }
                    let result = self.request(chunks[k], token.as_deref());
                    if result.is_err() {
                        failed.store(true, Ordering::SeqCst);
                    }
                    if let Ok(mut slot) = results[k].lock() {
                        *slot = Some(result);
                    }
                });
            }
        });
        let mut scores = Vec::with_capacity(smiles.len());
        let mut first_error = None;
        for slot in results {
            match slot.into_inner().unwrap_or_default() {
                Some(Ok(part)) => scores.extend(part),
                Some(Err(e)) => {
                    first_error.get_or_insert(e);
                }
                // Not sent: another request had failed for good.
                None => {}
            }
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(scores),
        }
    }

    /// One request's attempts, with backoff between them. Each attempt holds a place under the
    /// concurrency limit; the backoff does not, so that another call scoring at once can use it.
    fn request(&self, smiles: &[String], token: Option<&str>) -> Result<Scores, ScorerError> {
        let mut failures = 0;
        loop {
            let id = self.next_id.fetch_add(1, Ordering::SeqCst);
            let why = match self.within_limit(|| self.attempt(id, smiles, token)) {
                Ok(scores) => return Ok(scores),
                Err(Failure::Fatal(why)) => {
                    return Err(self.failed(failures + 1, why));
                }
                Err(Failure::Retry(why)) => why,
            };
            failures += 1;
            if failures >= self.settings.max_failures {
                return Err(self.failed(failures, why));
            }
            let delay = backoff(failures);
            tracing::warn!(
                "endpoint of component `{}`: {why}; sending the request again in {:.2} s \
                 (failure {failures} of at most {} in a row)",
                self.component,
                delay.as_secs_f64(),
                self.settings.max_failures
            );
            std::thread::sleep(delay);
        }
    }

    fn failed(&self, failures: u32, last: String) -> ScorerError {
        ScorerError::Endpoint {
            component: self.component.clone(),
            failures,
            last,
        }
    }

    fn attempt(&self, id: u64, smiles: &[String], token: Option<&str>) -> Result<Scores, Failure> {
        let mut request = self
            .agent
            .post(&self.settings.url)
            .set("Content-Type", "application/json");
        if let Some(token) = token {
            request = request.set("Authorization", &format!("Bearer {token}"));
        }
        let body = match request.send_string(&Request { id, smiles }.to_json()) {
            Ok(response) => response
                .into_string()
                .map_err(|e| Failure::Retry(format!("reading the response failed: {e}")))?,
            Err(ureq::Error::Status(code, response)) => {
                let text: String = response
                    .into_string()
                    .unwrap_or_default()
                    .chars()
                    .take(200)
                    .collect();
                let why = format!("it answered HTTP {code}: {text:?}");
                return Err(if code == 429 || code >= 500 {
                    Failure::Retry(why)
                } else {
                    Failure::Fatal(why)
                });
            }
            Err(ureq::Error::Transport(t)) => {
                return Err(Failure::Retry(format!(
                    "the request did not complete ({}; timeout_s is {:.1} s)",
                    t.kind(),
                    self.settings.timeout.as_secs_f64()
                )))
            }
        };
        read_reply(&body, id, smiles.len()).map_err(Failure::Retry)
    }
}

/// d_k = min(30 s, 0.25 s · 2^(k−1)) · u, u uniform in [0.5, 1.5): exponential, with jitter so that
/// clients that failed together do not retry together.
fn backoff(failures: u32) -> Duration {
    let base = (0.25 * 2f64.powi(failures.saturating_sub(1).min(16) as i32)).min(30.0);
    Duration::from_secs_f64(base * rand::thread_rng().gen_range(0.5..1.5))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_grows_exponentially_within_its_jitter_and_is_capped() {
        for k in 1..=12u32 {
            let base = (0.25 * 2f64.powi(k as i32 - 1)).min(30.0);
            for _ in 0..20 {
                let d = backoff(k).as_secs_f64();
                assert!(d >= 0.5 * base && d < 1.5 * base, "{k}: {d}");
            }
        }
        assert!(backoff(60).as_secs_f64() < 45.0);
    }
}
