//! The REST service (axum on tokio): launch training runs and follow them live, sample from them,
//! run batch jobs, and a dashboard. HTTP only: each resource module has its handlers and its
//! `router()`; state is passed explicitly in [`AppState`] (`state`); handlers are thin over
//! `storage` (the database) and `execution` (the threads and workers that train and score).

mod auth;
mod compare;
mod config;
mod error;
mod events;
mod export;
mod gallery;
mod health;
mod jobs;
mod linger;
mod openapi;
mod pages;
mod proxy;
mod router;
mod run_cache;
mod run_data;
mod runs;
mod serve;
mod state;
mod studies;

pub use config::{ServeConfig, DEFAULT_LEASE, MAX_CONCURRENT_SAMPLES, MAX_UPLOAD_BYTES};
pub use error::ApiError;
pub use router::router;
pub use serve::serve;
pub use state::AppState;
