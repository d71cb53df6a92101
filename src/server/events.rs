//! `GET /api/runs/{id}/events`: Server-Sent Events replayed from the database. Every event has the
//! database id as its SSE `id`; a client that connects late first gets what it missed, and
//! `Last-Event-ID` (or `?after=`) resumes without gaps or duplicates. The stream ends after a final
//! status (finished, failed, stopped, interrupted).

use std::collections::VecDeque;
use std::convert::Infallible;
use std::time::Duration;

use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream};
use serde::Deserialize;

use super::error::{ApiError, ApiPath, ApiQuery, ErrorBody};
use super::AppState;
use crate::storage::{EventRow, RunStatus};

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
    /// `status`, `metrics`, `molecule` or `mode`.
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

struct Cursor {
    state: AppState,
    run: i64,
    last: i64,
    buffer: VecDeque<EventRow>,
    ending: bool,
    updates: tokio::sync::broadcast::Receiver<i64>,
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
    let from_header = match headers.get("last-event-id") {
        Some(v) => Some(
            v.to_str()
                .ok()
                .and_then(|t| t.trim().parse::<i64>().ok())
                .ok_or_else(|| ApiError::bad_request("Last-Event-ID must be an event id"))?,
        ),
        None => None,
    };
    let cursor = Cursor {
        updates: s.events.subscribe(),
        state: s,
        run: id,
        last: from_header.or(q.after).unwrap_or(0).max(0),
        buffer: VecDeque::new(),
        ending: false,
    };
    let events = stream::unfold(cursor, |mut c| async move {
        loop {
            if let Some(e) = c.buffer.pop_front() {
                c.last = e.id;
                if e.kind == "status" {
                    c.ending = serde_json::from_value::<RunStatus>(e.data["status"].clone())
                        .is_ok_and(RunStatus::is_final);
                }
                let event = StreamEvent {
                    id: e.id.to_string(),
                    event: e.kind,
                    data: e.data.to_string(),
                };
                return Some((Ok(event.into()), c));
            }
            match c.state.store.events_after(c.run, c.last, 500).await {
                Ok(rows) if !rows.is_empty() => {
                    c.ending = false;
                    c.buffer.extend(rows);
                    continue;
                }
                Ok(_) if c.ending => return None,
                Ok(_) => {}
                Err(e) => {
                    tracing::error!("run {} events: {e}", c.run);
                    return None;
                }
            }
            // Wait for news of this run (or poll again after a while).
            let wait = async {
                loop {
                    match c.updates.recv().await {
                        Ok(run) if run == c.run => break,
                        Ok(_) => continue,
                        Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => break,
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                    }
                }
            };
            let _ = tokio::time::timeout(Duration::from_secs(1), wait).await;
        }
    });
    Ok(Sse::new(events).keep_alive(KeepAlive::default()))
}
