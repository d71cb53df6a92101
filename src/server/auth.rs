//! The bearer token that mutating requests need when the server has one.

use axum::extract::{Request, State};
use axum::http::{header, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::ApiError;
use super::state::AppState;

/// The token of an `Authorization` header: the `Bearer` scheme, in any case (RFC 9110 §11.1).
fn bearer(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim().split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then(|| token.trim_start())
}

/// Mutating requests need the bearer token when the server has one.
pub(super) async fn authorize(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let mutating = !matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
    if let (true, Some(token)) = (mutating, &s.config.token) {
        let given = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(bearer);
        if given != Some(token.as_str()) {
            // The unread body is drained by `linger`, so the client reads this 401.
            return ApiError::unauthorized().into_response();
        }
    }
    next.run(req).await
}
