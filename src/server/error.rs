//! JSON error bodies `{error, detail}` with the right status, for every failure a handler returns,
//! and the extractors whose rejections are such errors.

use std::collections::BTreeMap;

use axum::extract::rejection::{JsonRejection, PathRejection, QueryRejection};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;
use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};

/// An API failure: the HTTP status, a short machine-readable `error` and a human `detail`.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub error: &'static str,
    pub detail: String,
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    pub error: String,
    pub detail: String,
}

/// The refusals of every mutating endpoint that takes a JSON body, beside its own: the token check
/// (`auth.rs`), the body limit and [`JsonBody`]'s rejections, each an [`ErrorBody`]. Named once
/// here for the OpenAPI document (`responses(..., JsonBodyRefusals)`).
pub struct JsonBodyRefusals;

impl utoipa::IntoResponses for JsonBodyRefusals {
    fn responses() -> BTreeMap<String, RefOr<utoipa::openapi::Response>> {
        [
            ("401", "No or wrong bearer token"),
            ("413", "Body too large"),
            ("415", "Not application/json"),
            ("422", "Wrong fields or types"),
        ]
        .into_iter()
        .map(|(status, description)| {
            let body = ContentBuilder::new()
                .schema(Some(Ref::from_schema_name("ErrorBody")))
                .build();
            let response = ResponseBuilder::new()
                .description(description)
                .content("application/json", body)
                .build();
            (status.to_string(), response.into())
        })
        .collect()
    }
}

impl ApiError {
    pub fn bad_request(detail: impl Into<String>) -> Self {
        ApiError {
            status: StatusCode::BAD_REQUEST,
            error: "bad_request",
            detail: detail.into(),
        }
    }

    /// A body that `serde_json` refused, by the rule every JSON body follows ([`JsonBody`]'s, which
    /// is axum's): 400 when it is not JSON, 422 when it is JSON with the wrong fields or types.
    pub fn from_json(e: serde_json::Error) -> Self {
        match e.classify() {
            serde_json::error::Category::Data => ApiError {
                status: StatusCode::UNPROCESSABLE_ENTITY,
                error: "invalid_body",
                detail: without_position(&e.to_string()).to_owned(),
            },
            _ => ApiError::bad_request(e.to_string()),
        }
    }

    pub fn not_found(what: impl Into<String>) -> Self {
        ApiError {
            status: StatusCode::NOT_FOUND,
            error: "not_found",
            detail: what.into(),
        }
    }

    pub fn conflict(detail: impl Into<String>) -> Self {
        ApiError {
            status: StatusCode::CONFLICT,
            error: "conflict",
            detail: detail.into(),
        }
    }

    /// 403: the request is understood and allowed to no one on this service.
    pub fn forbidden(detail: impl Into<String>) -> Self {
        ApiError {
            status: StatusCode::FORBIDDEN,
            error: "forbidden",
            detail: detail.into(),
        }
    }

    pub fn unauthorized() -> Self {
        ApiError {
            status: StatusCode::UNAUTHORIZED,
            error: "unauthorized",
            detail: "this server needs `Authorization: Bearer <token>` on mutating requests".into(),
        }
    }

    /// 429: a limit on concurrent work is reached; the client may retry later.
    pub fn too_many_requests(error: &'static str, detail: impl Into<String>) -> Self {
        ApiError {
            status: StatusCode::TOO_MANY_REQUESTS,
            error,
            detail: detail.into(),
        }
    }

    /// 503: the service cannot do this until an operator acts (e.g. installs the proxy weights).
    pub fn unavailable(error: &'static str, detail: impl Into<String>) -> Self {
        ApiError {
            status: StatusCode::SERVICE_UNAVAILABLE,
            error,
            detail: detail.into(),
        }
    }

    pub fn method_not_allowed() -> Self {
        ApiError {
            status: StatusCode::METHOD_NOT_ALLOWED,
            error: "method_not_allowed",
            detail: "this endpoint does not take this method; see /api/docs".into(),
        }
    }

    pub fn internal(detail: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {detail}");
        ApiError {
            status: StatusCode::INTERNAL_SERVER_ERROR,
            error: "internal",
            detail: detail.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.error.to_owned(),
            detail: self.detail,
        };
        (self.status, Json(body)).into_response()
    }
}

impl From<crate::storage::StorageError> for ApiError {
    fn from(e: crate::storage::StorageError) -> Self {
        match e {
            crate::storage::StorageError::TooManyRuns { .. } => {
                ApiError::too_many_requests("too_many_runs", e.to_string())
            }
            e => ApiError::internal(e),
        }
    }
}

impl From<crate::execution::WeightsMissing> for ApiError {
    fn from(e: crate::execution::WeightsMissing) -> Self {
        ApiError::unavailable("proxy_missing", e.to_string())
    }
}

/// JSON bodies whose rejection (bad JSON, wrong types, too large) is an [`ApiError`] too.
#[derive(axum::extract::FromRequest)]
#[from_request(via(axum::Json), rejection(ApiError))]
pub struct JsonBody<T>(pub T);

/// The `error` of a refused body, by its status (JSON and raw bodies alike).
fn body_refusal(status: StatusCode) -> &'static str {
    match status {
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid_body",
        _ => "bad_request",
    }
}

/// A JSON body's wrong field in words: `steps: must be a whole number, at least 0, got -5`, not
/// axum's preamble and serde's `at line 1 column 41` (a form's user has no lines and columns; a
/// syntax error keeps them, since there they say where).
fn data_error_in_words(text: &str) -> &str {
    let text = text
        .strip_prefix("Failed to deserialize the JSON body into the target type: ")
        .unwrap_or(text);
    without_position(text)
}

/// `text` less serde_json's trailing ` at line L column C`.
fn without_position(text: &str) -> &str {
    let Some((message, position)) = text.rsplit_once(" at line ") else {
        return text;
    };
    let numbers = position
        .split_once(" column ")
        .is_some_and(|(l, c)| [l, c].iter().all(|n| n.parse::<u64>().is_ok()));
    if numbers {
        message
    } else {
        text
    }
}

impl From<JsonRejection> for ApiError {
    fn from(rejection: JsonRejection) -> Self {
        let text = rejection.body_text();
        let detail = match rejection {
            JsonRejection::JsonDataError(_) => data_error_in_words(&text).to_owned(),
            _ => text,
        };
        ApiError {
            status: rejection.status(),
            error: body_refusal(rejection.status()),
            detail,
        }
    }
}

/// A raw request body (bytes) whose rejection (too large, unreadable) is an [`ApiError`] too, so a
/// refused upload gets the same JSON error as everything else.
pub struct RawBody(pub axum::body::Bytes);

impl<S: Send + Sync> axum::extract::FromRequest<S> for RawBody {
    type Rejection = ApiError;

    async fn from_request(req: axum::extract::Request, state: &S) -> Result<Self, ApiError> {
        axum::body::Bytes::from_request(req, state)
            .await
            .map(RawBody)
            .map_err(|rejection| ApiError {
                status: rejection.status(),
                error: body_refusal(rejection.status()),
                detail: rejection.body_text(),
            })
    }
}

/// Path parameters whose rejection is an [`ApiError`] (400 with a JSON body).
#[derive(axum::extract::FromRequestParts)]
#[from_request(via(axum::extract::Path), rejection(ApiError))]
pub struct ApiPath<T>(pub T);

impl From<PathRejection> for ApiError {
    fn from(rejection: PathRejection) -> Self {
        ApiError::bad_request(rejection.body_text())
    }
}

/// Query strings whose rejection is an [`ApiError`] (400 with a JSON body).
#[derive(axum::extract::FromRequestParts)]
#[from_request(via(axum::extract::Query), rejection(ApiError))]
pub struct ApiQuery<T>(pub T);

impl From<QueryRejection> for ApiError {
    fn from(rejection: QueryRejection) -> Self {
        ApiError::bad_request(rejection.body_text())
    }
}

/// The query of an endpoint that takes no parameters: any parameter is refused (400), as unknown
/// parameters are everywhere.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoQuery {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_field_is_told_in_words_and_a_syntax_error_keeps_its_place() {
        let data = "Failed to deserialize the JSON body into the target type: steps: must be a \
                    whole number, at least 0, got -5 at line 1 column 41";
        assert_eq!(
            data_error_in_words(data),
            "steps: must be a whole number, at least 0, got -5"
        );
        // Only serde's own suffix goes.
        assert_eq!(without_position("name: at line 3"), "name: at line 3");
        assert_eq!(without_position("x at line 1 column 2"), "x");
    }
}
