//! The service's OpenAPI document (`/api/openapi.json`), listing every path and schema; the
//! dashboard's API page and scripts/schemathesis.sh read it.

use axum::routing::get;
use axum::{Json, Router};
use utoipa::OpenApi;

use super::error::{self, ApiQuery, NoQuery};
use super::health::{self, Health};
use super::state::AppState;
use super::{compare, events, gallery, jobs, pages, proxy, run_data, runs, studies};
use crate::execution::ProxyStatus;

/// `GET /api/openapi.json`.
pub fn router() -> Router<AppState> {
    Router::new().route("/api/openapi.json", get(openapi))
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "fragflow",
        description = "Fragment-based molecule generation: trajectory balance vs decoupled PCL-SQL, as a service. \
            Every error is a JSON `{error, detail}`. Mutating requests need `Authorization: Bearer <token>` \
            when the server has a token."
    ),
    paths(
        runs::create,
        runs::list,
        runs::get,
        runs::delete,
        runs::stop,
        runs::resume,
        runs::sample,
        run_data::modes,
        run_data::modes_csv,
        run_data::metrics,
        run_data::metrics_csv,
        run_data::molecules,
        run_data::molecules_csv,
        events::stream_events,
        events::stream_progress,
        jobs::create,
        jobs::list,
        jobs::get,
        jobs::results,
        jobs::cancel,
        jobs::delete,
        proxy::status,
        proxy::upload,
        studies::create,
        studies::list,
        studies::get,
        studies::report,
        compare::compare,
        compare::finals,
        gallery::modes,
        gallery::distributions,
        gallery::molecule,
        pages::depict,
        health::health
    ),
    components(schemas(
        error::ErrorBody,
        runs::RunRequest,
        runs::ResumeRequest,
        runs::SampleRequest,
        jobs::JobRequest,
        crate::storage::RunRow,
        crate::storage::RunStatus,
        crate::storage::MoleculeRow,
        crate::storage::ModeRow,
        crate::storage::JobRow,
        crate::storage::JobStatus,
        crate::train::Sample,
        crate::train::IterationMetrics,
        ProxyStatus,
        Health,
        events::StreamEvent,
        run_data::Order,
        jobs::Format,
        studies::StudyRequest,
        studies::StudyView,
        studies::StudySummary,
        crate::storage::StudyRow,
        compare::Comparison,
        compare::GroupRuns,
        compare::Chart,
        compare::GroupCurve,
        compare::BandColumns,
        compare::RunLine,
        compare::RunLatest,
        crate::study::report::GroupFinals,
        crate::study::report::Column,
        crate::study::report::XAxis,
        gallery::GroupModes,
        gallery::GalleryMode,
        gallery::GroupDistributions,
        gallery::MoleculeDetail,
        gallery::FoundBy,
        gallery::TreeFragment
    ))
)]
struct ApiDoc;

async fn openapi(ApiQuery(_no_query): ApiQuery<NoQuery>) -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
