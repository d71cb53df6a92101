//! The sEH proxy weights the service and its workers score with: found at start or not (a machine
//! that cannot reach the published file), and installable later by upload without a restart.

use std::path::PathBuf;
use std::sync::RwLock;

use serde::Serialize;

use crate::reward::{install_weights, ProxyError};

/// Where the weights stand, as anyone may see it: the file's name, never where on the server's
/// disk it is (`/api/health` and `GET /api/proxy` need no token).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum ProxyStatus {
    /// Found (given, cached, downloaded or installed): the weights file's name.
    Ready { file: String },
    /// Not found: why, and what an operator can do.
    Missing { reason: String, fix: String },
}

/// What an operator can do about missing weights, in every message that reports them.
pub const FIX: &str = "upload the original best_params.pkl.gz (or bengio2021flow_proxy.safetensors) \
    with `POST /api/proxy` (Content-Type: application/octet-stream), or run `fragflow proxy install \
    FILE` and upload or restart, or restart with --proxy PATH";

/// The weights' state, shared by the handlers and the executor.
#[derive(Debug)]
pub struct ProxyWeights {
    /// The weights' path, or why there are none.
    state: RwLock<Result<PathBuf, String>>,
    /// The original's path in the cache (`locate_weights`' cache); installs go beside it.
    cache: PathBuf,
}

impl ProxyWeights {
    /// `found` is the outcome of looking for the weights at start.
    pub fn new(found: Result<PathBuf, String>, cache: PathBuf) -> Self {
        ProxyWeights {
            state: RwLock::new(found),
            cache,
        }
    }

    pub fn status(&self) -> ProxyStatus {
        match &*self.state.read().expect("not poisoned") {
            Ok(path) => ProxyStatus::Ready {
                file: path
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            },
            Err(reason) => ProxyStatus::Missing {
                reason: reason.clone(),
                fix: FIX.into(),
            },
        }
    }

    /// The weights file, or why there is none.
    pub fn path(&self) -> Result<PathBuf, WeightsMissing> {
        match &*self.state.read().expect("not poisoned") {
            Ok(path) => Ok(path.clone()),
            Err(reason) => Err(WeightsMissing {
                reason: reason.clone(),
            }),
        }
    }

    /// Checks and installs uploaded weights into the cache, and uses them from now on.
    pub fn install(&self, bytes: &[u8]) -> Result<PathBuf, ProxyError> {
        let installed = install_weights(bytes, &self.cache)?;
        let path = installed.path().to_owned();
        *self.state.write().expect("not poisoned") = Ok(path.clone());
        Ok(path)
    }
}

/// Work that needs the weights was asked for while none are installed.
#[derive(Debug, thiserror::Error)]
#[error("the sEH proxy weights are not installed ({reason}); {FIX}")]
pub struct WeightsMissing {
    pub reason: String,
}
