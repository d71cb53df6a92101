//! Shared by the integration tests: where the golden reference files and the proxy weights are.
// Each test crate includes this module and uses only part of it.
#![allow(dead_code)]

use std::path::PathBuf;

/// A directory of ../shared: `$variable`, else `../shared/<default>` beside the checkout, accepted when
/// it holds `marker` (a file given in the variable stands for its directory).
///
/// Returns `None` (and says so loudly) only when it is missing and we are not in CI; in CI, or when
/// the variable names a missing directory, a missing directory fails the test.
fn shared_dir(variable: &str, default: &str, marker: &str) -> Option<PathBuf> {
    let from_env = std::env::var_os(variable).map(PathBuf::from);
    let dir = from_env.clone().unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../shared")
            .join(default)
    });
    let dir = match dir.parent() {
        Some(parent) if dir.is_file() => parent.to_owned(),
        _ => dir,
    };
    if dir.join(marker).is_file() {
        return Some(dir);
    }
    if from_env.is_some() || std::env::var_os("CI").is_some() {
        panic!(
            "{} is missing or incomplete; set {variable} to shared/{default}",
            dir.display()
        );
    }
    eprintln!(
        "\n!!!!!!!! SKIPPED: nothing at {} — set {variable} to run these tests !!!!!!!!\n",
        dir.display()
    );
    None
}

/// The golden directory: `FRAGFLOW_GOLDEN_DIR`, else `../shared/golden`.
pub fn golden_dir() -> Option<PathBuf> {
    shared_dir("FRAGFLOW_GOLDEN_DIR", "golden", "seh_proxy_sample.jsonl")
}

/// The proxy weights directory: `FRAGFLOW_PROXY`, else `../shared/proxy`.
pub fn proxy_dir() -> Option<PathBuf> {
    shared_dir(
        "FRAGFLOW_PROXY",
        "proxy",
        "bengio2021flow_proxy.safetensors",
    )
}

/// The lines of a golden JSONL file, parsed.
pub fn read_jsonl(dir: &std::path::Path, name: &str) -> Vec<serde_json::Value> {
    let text =
        std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("reading {name}: {e}"));
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {e}")))
        .collect()
}
