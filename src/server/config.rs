//! How the server runs (`fragflow serve`), and its fixed limits.

use std::net::SocketAddr;
use std::path::PathBuf;

use crate::storage::Database;

/// How the server runs (`fragflow serve`).
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub addr: SocketAddr,
    pub db: Database,
    pub data_dir: PathBuf,
    /// Training runs executing at once; the rest queue.
    pub max_concurrent_runs: usize,
    /// Score and evaluate jobs executing at once, on slots of their own.
    pub max_concurrent_jobs: usize,
    /// Runs queued or running at most (more are refused with 429).
    pub max_queued_runs: usize,
    /// libtorch's intra-op threads, process-wide (set once by `fragflow serve`; runs record it).
    pub threads: usize,
    /// Where runs, jobs and samples compute (`serve --device`).
    pub device: tch::Device,
    /// Required as `Authorization: Bearer` on mutating requests when set.
    pub token: Option<String>,
    /// The sEH proxy weights as found at start, or why none were.
    pub proxy: Result<PathBuf, String>,
    /// The original weights' path in the user's cache, where uploads are installed.
    pub proxy_cache: PathBuf,
    pub checkpoint_every: usize,
    /// Largest request body, bytes (a weights upload may be larger: `MAX_UPLOAD_BYTES`).
    pub max_body_bytes: usize,
    /// Whether this process executes runs and jobs (`serve --no-execute`: on PostgreSQL, workers do).
    pub execute: bool,
    /// How long a worker's claim on a run or job lasts without a heartbeat (PostgreSQL).
    pub lease: std::time::Duration,
    /// What one input molecule may cost (score jobs, depictions, the molecule view).
    pub input: crate::reward::InputBounds,
    /// Whether objectives may have `command` or `http` components (`serve
    /// --allow-external-scorers`): such a component runs a program of the requester's choosing on
    /// this machine, or sends requests to a host of their choosing.
    pub allow_external: bool,
}

/// How long a claim on a run or job lasts without a heartbeat, by default: long beside the
/// heartbeat (0.5 s) and a slow database write, short beside a run.
pub const DEFAULT_LEASE: std::time::Duration = std::time::Duration::from_secs(15);

/// Largest weights upload (the original file is 2.6 MB, its safetensors conversion 2.5 MB).
pub const MAX_UPLOAD_BYTES: usize = 16 << 20;
/// `POST /api/runs/{id}/sample` requests served at once (more get 429).
pub const MAX_CONCURRENT_SAMPLES: usize = 2;
