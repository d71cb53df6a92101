//! Shared by the integration tests: where the golden reference files are.
// Each test crate includes this module and uses only part of it.
#![allow(dead_code)]

use std::path::PathBuf;

/// The golden directory: `FRAGFLOW_GOLDEN_DIR`, else `../shared/golden` beside the checkout.
///
/// Returns `None` (and says so loudly) only when neither exists and we are not in CI; in CI, or when
/// the variable names a missing directory, a missing golden directory fails the test.
pub fn golden_dir() -> Option<PathBuf> {
    let from_env = std::env::var_os("FRAGFLOW_GOLDEN_DIR").map(PathBuf::from);
    let dir = from_env
        .clone()
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/golden"));
    if dir.join("seh_proxy_sample.jsonl").is_file() {
        return Some(dir);
    }
    if from_env.is_some() || std::env::var_os("CI").is_some() {
        panic!(
            "golden directory {} is missing or incomplete; set FRAGFLOW_GOLDEN_DIR to shared/golden",
            dir.display()
        );
    }
    eprintln!(
        "\n!!!!!!!! SKIPPED: no golden files at {} — set FRAGFLOW_GOLDEN_DIR to run the golden tests !!!!!!!!\n",
        dir.display()
    );
    None
}

/// The lines of a golden JSONL file, parsed.
pub fn read_jsonl(dir: &std::path::Path, name: &str) -> Vec<serde_json::Value> {
    let text =
        std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("reading {name}: {e}"));
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {e}")))
        .collect()
}

/// The proxy weights directory: `FRAGFLOW_PROXY`, else `../shared/proxy`; same rules as `golden_dir`.
pub fn proxy_dir() -> Option<PathBuf> {
    let from_env = std::env::var_os("FRAGFLOW_PROXY").map(PathBuf::from);
    let dir = from_env
        .clone()
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/proxy"));
    let dir = if dir.is_file() {
        dir.parent()?.to_owned()
    } else {
        dir
    };
    if dir.join("bengio2021flow_proxy.safetensors").is_file() {
        return Some(dir);
    }
    if from_env.is_some() || std::env::var_os("CI").is_some() {
        panic!(
            "proxy weights {} are missing; set FRAGFLOW_PROXY to shared/proxy",
            dir.display()
        );
    }
    eprintln!(
        "\n!!!!!!!! SKIPPED: no proxy weights at {} — set FRAGFLOW_PROXY to run the proxy tests !!!!!!!!\n",
        dir.display()
    );
    None
}
