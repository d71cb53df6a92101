//! The Python references of the benchmarks and parity checks (bench/*.py, each in the throwaway
//! environment that bench/setup_reference.sh makes, or in the paper code's that
//! ../shared/reference/setup.sh makes): finding one, running it, reading the JSON report it prints,
//! and the trajectories they are given.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use fragflow::env::{FragmentMdp, State, Trajectory};
use fragflow::objectives::TrajectoryBatch;
use fragflow::reward::{default_cache_path, locate_weights, ORIGINAL_URL};
use serde_json::{json, Value};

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
        let script = script_path(given, default);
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

    /// A script of bench/ (`default`, or the one `given`) that runs in the paper code's environment:
    /// its python `python`, else ~/.cache/fragflow-reference/venv/bin/python, where
    /// ../shared/reference/setup.sh is told to build it (it needs a snapshot of the paper's
    /// repository, so it is not built here).
    pub fn paper_code(
        python: Option<&Path>,
        given: Option<&Path>,
        default: &str,
    ) -> anyhow::Result<Reference> {
        let python = match python {
            Some(p) => p.to_owned(),
            None => PathBuf::from(std::env::var_os("HOME").context("HOME is not set")?)
                .join(".cache/fragflow-reference/venv/bin/python"),
        };
        if !python.is_file() {
            bail!(
                "no python of the paper code's environment at {}: build it with \
                 ../shared/reference/setup.sh GIT_DIR VENV (GIT_DIR: a snapshot of \
                 github:SobhanMP/decoupled-soft-RL) and pass --python VENV/bin/python",
                python.display()
            );
        }
        let script = script_path(given, default);
        Ok(Reference {
            script,
            python: python.to_string_lossy().into_owned(),
        })
    }

    /// Runs the script with the arguments `args` adds; the JSON report it prints. Its stderr comes
    /// with the error if it fails, unless `args` sends it elsewhere (a long check lets it through,
    /// as its progress).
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
            let stderr = String::from_utf8_lossy(&out.stderr);
            if stderr.trim().is_empty() {
                bail!(
                    "the reference script failed ({}); its messages are above",
                    out.status
                );
            }
            bail!("the reference script failed:\n{stderr}");
        }
        serde_json::from_slice(&out.stdout).context("reading the reference's report")
    }
}

/// The script `given`, else bench/`default` of this checkout.
fn script_path(given: Option<&Path>, default: &str) -> PathBuf {
    given.map_or_else(
        || {
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("bench")
                .join(default)
        },
        Path::to_owned,
    )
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

/// One state as the reference script builds its `Data`: fragments, edges (u, v, stem of u, stem of
/// v; −1 unset) and the masks.
fn state_json(mdp: &FragmentMdp, s: &State) -> Value {
    let masks = mdp.masks(s);
    let bits = |rows: &[bool]| rows.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>();
    let stem = |a: Option<u8>| a.map_or(-1, i32::from);
    json!({
        "frags": s.frags(),
        "edges": s.edges().iter().map(|e| [i32::from(e.u), i32::from(e.v), stem(e.u_attach), stem(e.v_attach)]).collect::<Vec<_>>(),
        "stop": u8::from(masks.stop),
        "add_node": bits(&masks.add_node.concat()),
        "set_edge_attr": bits(&masks.set_edge_attr.concat()),
        "num_actions": masks.count(),
    })
}

/// A trajectory as the reference scripts rebuild it: its states, actions (kind, row, column),
/// ln P_B per step, SMILES ("" for an invalid molecule) and the log-reward it was learned with.
pub(super) fn trajectory_json(
    mdp: &FragmentMdp,
    t: &Trajectory,
    smiles: &str,
    log_reward: f32,
) -> Value {
    let batch = TrajectoryBatch::new(std::slice::from_ref(t), vec![log_reward]);
    json!({
        "states": t.states.iter().map(|s| state_json(mdp, s)).collect::<Vec<_>>(),
        "actions": t.actions.iter().map(|a| { let i = a.index(); [i.kind as usize, i.row, i.col] }).collect::<Vec<_>>(),
        "log_pb": batch.log_pb,
        "smiles": smiles,
        "log_reward": log_reward,
    })
}
