//! A run's directory, for molecule and control runs alike: its layout, its config.toml
//! ([`RunConfig`]), its checkpoint record written last, and its JSONL logs trimmed back to the
//! checkpoint on resume.

mod config;
mod layout;

pub use config::{RunConfig, RunKind};
pub use layout::{RunDir, RunDirError};
