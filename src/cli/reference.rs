//! The Python references of the benchmarks (bench/*.py, each in the throwaway environment that
//! bench/setup_reference.sh makes): finding one, running it, reading the JSON report it prints.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use fragflow::reward::{default_cache_path, locate_weights, ORIGINAL_URL};

use super::proxy::ProxyArgs;

/// A reference script and the python of its environment.
pub struct Reference {
    script: PathBuf,
    python: String,
}

impl Reference {
    /// The script `given`, else bench/`default` of this checkout; sets up its environment on first
    /// use (the script `setup` beside it, e.g. bench/setup_reference.sh, prints its python).
    pub fn locate(given: Option<&Path>, default: &str, setup: &str) -> anyhow::Result<Reference> {
        let script = given.map_or_else(
            || {
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("bench")
                    .join(default)
            },
            Path::to_owned,
        );
        let setup = script.with_file_name(setup);
        let out = Command::new(&setup)
            .output()
            .with_context(|| format!("running {}", setup.display()))?;
        if !out.status.success() {
            bail!(
                "{} failed:\n{}",
                setup.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let python = String::from_utf8(out.stdout)?.trim().to_owned();
        Ok(Reference { script, python })
    }

    /// Runs the script with the arguments `args` adds; the JSON report it prints.
    pub fn run(
        &self,
        args: impl FnOnce(&mut Command) -> &mut Command,
    ) -> anyhow::Result<serde_json::Value> {
        let mut command = Command::new(&self.python);
        command.arg(&self.script);
        let out = args(&mut command)
            .output()
            .with_context(|| format!("running {} {}", self.python, self.script.display()))?;
        if !out.status.success() {
            bail!(
                "the reference script failed:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        serde_json::from_slice(&out.stdout).context("reading the reference's report")
    }
}

/// The original pickle for the reference (which loads it as the paper's code does): beside the given
/// weights, or the cached or downloaded original.
pub(super) fn original_pickle(args: &ProxyArgs) -> anyhow::Result<PathBuf> {
    if let Some(given) = &args.proxy {
        let dir = if given.is_dir() {
            given.clone()
        } else {
            given.parent().unwrap_or(Path::new(".")).to_owned()
        };
        for name in ["best_params.pkl.gz", "bengio2021flow_proxy.pkl.gz"] {
            if dir.join(name).is_file() {
                return Ok(dir.join(name));
            }
        }
        if given.to_string_lossy().ends_with(".pkl.gz") {
            return Ok(given.clone());
        }
    }
    Ok(locate_weights(None, &default_cache_path(), ORIGINAL_URL)?
        .path()
        .to_owned())
}
