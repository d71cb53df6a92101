//! The service's router: every resource's routes, then what applies to all of them (the token,
//! the body limit, the lingering close of refused bodies, the security headers, the JSON answers to unknown paths and methods).

use axum::extract::DefaultBodyLimit;
use axum::http::{header, HeaderValue};
use axum::{middleware, Router};
use tower_http::set_header::SetResponseHeaderLayer;

use super::auth::authorize;
use super::error::ApiError;
use super::linger::linger;
use super::state::AppState;
use super::{
    compare, events, gallery, health, jobs, openapi, pages, proxy, run_data, runs, studies,
};

/// The router over a state (the integration tests serve it on a random port).
pub fn router(state: AppState) -> Router {
    let limit = state.config.max_body_bytes;
    Router::new()
        .merge(pages::router())
        .merge(health::router())
        .merge(openapi::router())
        .merge(proxy::router())
        .merge(runs::router())
        .merge(events::router())
        .merge(run_data::router())
        .merge(studies::router())
        .merge(compare::router())
        .merge(gallery::router())
        .merge(jobs::router())
        .fallback(|| async { ApiError::not_found("no such endpoint") })
        .method_not_allowed_fallback(|| async { ApiError::method_not_allowed() })
        .layer(middleware::from_fn_with_state(state.clone(), authorize))
        .layer(DefaultBodyLimit::max(limit))
        .layer(middleware::from_fn(linger))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::X_CONTENT_TYPE_OPTIONS,
            HeaderValue::from_static("nosniff"),
        ))
        .layer(SetResponseHeaderLayer::if_not_present(
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        ))
        .with_state(state)
}
