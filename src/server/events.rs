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

use super::error::{ApiError, ApiPath, ApiQuery};
use super::AppState;
use crate::storage::EventRow;

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct EventsQuery {
    /// Resume after this event id (as the `Last-Event-ID` header does).
    pub after: Option<i64>,
}

struct Cursor {
    state: AppState,
    run: i64,
    last: i64,
    buffer: VecDeque<EventRow>,
    ending: bool,
    updates: tokio::sync::broadcast::Receiver<i64>,
}

#[utoipa::path(get, path = "/api/runs/{id}/events", params(EventsQuery),
    responses((status = 200, content_type = "text/event-stream"), (status = 400), (status = 404)))]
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
                    let status = e.data["status"].as_str().unwrap_or_default();
                    c.ending = matches!(status, "finished" | "failed" | "stopped" | "interrupted");
                }
                let event = Event::default()
                    .id(e.id.to_string())
                    .event(e.kind)
                    .data(e.data.to_string());
                return Some((Ok(event), c));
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
