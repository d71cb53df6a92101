//! The service's contract with its users, over real HTTP: inputs taken whole or refused, CSV
//! exports that are the whole result, parameters implemented or refused, jobs beside training,
//! a service that starts without proxy weights and takes them by upload, and run management.
//! One file per resource; the helpers are tests/common's.

#[path = "../common/mod.rs"]
mod common;

mod exports;
mod inputs;
mod runs;
mod service;
