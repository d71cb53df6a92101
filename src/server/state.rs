//! What every handler gets ([`AppState`]), and the helpers all resources answer with.

use std::sync::Arc;

use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;
use tokio::sync::{broadcast, Semaphore};

use super::error::ApiError;
use super::run_cache::RunCache;
use super::ServeConfig;
use crate::execution::{Execution, ProxyWeights};
use crate::storage::Store;

/// What every handler gets.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub config: Arc<ServeConfig>,
    /// Where runs and jobs execute.
    pub(super) execution: Execution,
    pub(super) proxy: Arc<ProxyWeights>,
    /// Permits of the sample requests in flight.
    pub(super) samplers: Arc<Semaphore>,
    /// Run ids with new events in the database.
    pub(super) events: broadcast::Sender<i64>,
    /// Runs' parsed metrics, for the comparison.
    pub(super) cache: Arc<RunCache>,
    /// Becomes true when the server shuts down: every open event stream then ends at once.
    pub(super) stopping: tokio::sync::watch::Receiver<bool>,
}

impl AppState {
    /// Whether queued work can execute: with this process executing, its proxy weights must be
    /// installed (503 with the fix otherwise); with `--no-execute` the workers bring their own.
    pub(super) fn can_execute(&self) -> Result<(), ApiError> {
        if self.config.execute {
            self.proxy.path()?;
        }
        Ok(())
    }

    /// Whether this service takes `objective`: one with an external scorer (a `command` component
    /// runs a program here, an `http` one sends molecules and a token to a host it names) only
    /// when its operator allowed them.
    pub(super) fn takes_objective(
        &self,
        objective: &crate::reward::ObjectiveConfig,
    ) -> Result<(), ApiError> {
        if objective.uses_external() && !self.config.allow_external {
            return Err(ApiError::forbidden(
                "objective: this service does not run external scorers (`command` runs a \
                 program on its machine, `http` sends requests to the host it names); its \
                 operator may allow them with `fragflow serve --allow-external-scorers`",
            ));
        }
        Ok(())
    }
}

/// The answer to a request that made something: `status` (201 made, 202 queued), `Location` its
/// URL and its JSON.
pub(super) fn located<T: Serialize>(status: StatusCode, location: String, made: T) -> Response {
    (status, [(header::LOCATION, location)], Json(made)).into_response()
}
