//! Server-Sent Events replayed from the database: `GET /api/runs/{id}/events`, everything of one run,
//! which ends after a final status (finished, failed, stopped, interrupted); and `GET /api/events`,
//! the progress of every run (status and metrics, no molecules) on one connection, which stays open:
//! what a page that follows many runs needs, since a browser holds at most 6 connections to a host.
//! Every event has the database id as its SSE `id`; a client that connects late first gets what it
//! missed, and `Last-Event-ID` (or `?after=`) resumes without gaps or duplicates.
//!
//! When the server shuts down every stream ends at once with a last `shutdown` event (no id, data
//! `{"reconnect": true}`): the client reconnects with its `Last-Event-ID` once the server is back.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::time::Duration;

use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::routing::get;
use axum::Router;
use futures_util::stream::{self, Stream};
use serde::Deserialize;

use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody};
use super::state::AppState;
use crate::storage::{EventRow, RunStatus};

/// This resource's routes: `/api/runs/{id}/events`, `/api/events`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/runs/{id}/events", get(stream_events))
        .route("/api/events", get(stream_progress))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct EventsQuery {
    /// Resume after this event id (as the `Last-Event-ID` header does).
    pub after: Option<i64>,
}

/// One Server-Sent Event as it goes on the wire.
#[derive(Debug, utoipa::ToSchema)]
pub struct StreamEvent {
    /// The event's database id (for `Last-Event-ID`).
    pub id: String,
    /// `status`, `metrics`, `molecule` or `mode`; last, `shutdown` when the server stops.
    #[schema(example = "metrics")]
    pub event: String,
    /// The event's JSON: a status and step; a step's metrics; a molecule; a mode.
    pub data: String,
}

impl From<StreamEvent> for Event {
    fn from(e: StreamEvent) -> Event {
        Event::default().id(e.id).event(e.event).data(e.data)
    }
}

/// Which events a stream follows.
#[derive(Debug, Clone, Copy)]
enum Scope {
    /// Every event of one run; the stream ends after its final status.
    Run(i64),
    /// The status and metrics events of every run, each with its `run`; the stream stays open.
    Progress,
}

struct Cursor {
    state: AppState,
    scope: Scope,
    last: i64,
    buffer: VecDeque<EventRow>,
    ending: bool,
    updates: tokio::sync::broadcast::Receiver<i64>,
    /// The server's shutdown; once it is true the stream sends its `shutdown` event and ends.
    stopping: tokio::sync::watch::Receiver<bool>,
    /// Whether the `shutdown` event went out.
    said_shutdown: bool,
}

impl Cursor {
    fn stopping(&self) -> bool {
        *self.stopping.borrow()
    }
}

/// The last event of a stream that the server's shutdown ends.
fn shutdown_event() -> Event {
    Event::default()
        .event("shutdown")
        .data(r#"{"reconnect":true}"#)
}

/// The run's events as Server-Sent Events (`status`, `metrics`, `molecule`, `mode`), history first.
/// Event ids are the database's, increasing and unique across all runs (so one run's ids have gaps).
#[utoipa::path(get, path = "/api/runs/{id}/events", tag = "runs",
    params(("id" = i64, Path, description = "The run's id"), EventsQuery,
        ("Last-Event-ID" = Option<i64>, Header, description = "Resume after this event id")),
    responses(
        (status = 200, content_type = "text/event-stream", body = StreamEvent, description = "The stream; it ends after a final status"),
        (status = 400, body = ErrorBody, description = "Unknown parameter, or a bad id or Last-Event-ID"),
        (status = 404, body = ErrorBody, description = "No such run")))]
pub async fn stream_events(
    State(s): State<AppState>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<EventsQuery>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    super::runs::find(&s, id).await?;
    let after = resume_point(&headers, &q)?;
    Ok(stream(s, Scope::Run(id), after))
}

/// The progress of every run as Server-Sent Events, history first: `status` and `metrics`
/// events (no molecules, no modes), each `data` with the event's `run` added. It stays open; a
/// dashboard follows all its runs on this one connection.
#[utoipa::path(get, path = "/api/events", tag = "runs",
    params(EventsQuery,
        ("Last-Event-ID" = Option<i64>, Header, description = "Resume after this event id")),
    responses(
        (status = 200, content_type = "text/event-stream", body = StreamEvent, description = "The stream of every run's status and metrics"),
        (status = 400, body = ErrorBody, description = "Unknown parameter, or a bad Last-Event-ID")))]
pub async fn stream_progress(
    State(s): State<AppState>,
    ApiQuery(q): ApiQuery<EventsQuery>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let after = resume_point(&headers, &q)?;
    Ok(stream(s, Scope::Progress, after))
}

/// Where a stream starts: after `Last-Event-ID`, else after `?after=`, else from the first event.
fn resume_point(headers: &HeaderMap, q: &EventsQuery) -> Result<i64, ApiError> {
    let from_header = match headers.get("last-event-id") {
        Some(v) => Some(
            v.to_str()
                .ok()
                .and_then(|t| t.trim().parse::<i64>().ok())
                .ok_or_else(|| ApiError::bad_request("Last-Event-ID must be an event id"))?,
        ),
        None => None,
    };
    Ok(from_header.or(q.after).unwrap_or(0).max(0))
}

fn stream(
    state: AppState,
    scope: Scope,
    after: i64,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let cursor = Cursor {
        updates: state.events.subscribe(),
        stopping: state.stopping.clone(),
        said_shutdown: false,
        state,
        scope,
        last: after,
        buffer: VecDeque::new(),
        ending: false,
    };
    let events = stream::unfold(cursor, |mut c| async move {
        loop {
            if c.stopping() {
                if c.said_shutdown {
                    return None;
                }
                c.said_shutdown = true;
                return Some((Ok(shutdown_event()), c));
            }
            if let Some(e) = c.buffer.pop_front() {
                c.last = e.id;
                let mut data = e.data;
                match c.scope {
                    Scope::Run(_) if e.kind == "status" => {
                        c.ending = serde_json::from_value::<RunStatus>(data["status"].clone())
                            .is_ok_and(RunStatus::is_final);
                    }
                    Scope::Run(_) => {}
                    Scope::Progress => {
                        if let Some(fields) = data.as_object_mut() {
                            fields.insert("run".to_owned(), e.run.into());
                        }
                    }
                }
                let event = StreamEvent {
                    id: e.id.to_string(),
                    event: e.kind,
                    data: data.to_string(),
                };
                return Some((Ok(event.into()), c));
            }
            let fetched = match c.scope {
                Scope::Run(run) => c.state.store.events_after(run, c.last, 500).await,
                Scope::Progress => c.state.store.progress_after(c.last, 500).await,
            };
            match fetched {
                Ok(rows) if !rows.is_empty() => {
                    c.ending = false;
                    c.buffer.extend(rows);
                    continue;
                }
                Ok(_) if c.ending => return None,
                Ok(_) => {}
                Err(e) => {
                    tracing::error!("{:?} events: {e}", c.scope);
                    return None;
                }
            }
            // Wait for news of this run, or of any run (or poll again after a while), or the
            // server's shutdown.
            let wait = async {
                loop {
                    match (c.updates.recv().await, c.scope) {
                        (Ok(run), Scope::Run(id)) if run != id => continue,
                        _ => break,
                    }
                }
            };
            let mut stopping = c.stopping.clone();
            tokio::select! {
                _ = tokio::time::timeout(Duration::from_secs(1), wait) => {}
                _ = stopping.wait_for(|&s| s) => {}
            }
        }
    });
    Sse::new(events).keep_alive(KeepAlive::default())
}
