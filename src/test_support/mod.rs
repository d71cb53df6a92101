//! What tests and benchmarks stand up, never used by a run or the service: a synthetic service
//! database (`fixture`, for `fragflow bench dashboard` and `bench fleet`), a throwaway PostgreSQL
//! server (`temp_postgres`), headless Chromium (`browser`), and, for unit tests, gradient checks against finite differences.

pub mod browser;
pub mod fixture;
#[cfg(test)]
pub(crate) mod gradient_check;
pub mod temp_postgres;
