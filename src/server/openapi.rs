//! The service's OpenAPI document (`/api/openapi.json`), listing every path and schema; the
//! dashboard's API page and scripts/schemathesis.sh read it.

use axum::routing::get;
use axum::{Json, Router};
use serde_json::{json, Value};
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

async fn openapi(ApiQuery(_no_query): ApiQuery<NoQuery>) -> Json<&'static Value> {
    // The document depends on nothing but the code: built on the first request, then served.
    static DOCUMENT: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    Json(DOCUMENT.get_or_init(document))
}

/// The document: what utoipa derives, then the rules the server applies that its attributes
/// cannot state, so that every request the document allows is one the server takes.
fn document() -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).unwrap_or_default();
    // Trajectory balance has no temperature: neither an α (null is none) nor the decoupled one
    // (runs.rs, and TrainConfig::validate).
    let tb_with = |key: &str, value: Value, words: &str| {
        json!({"description": words, "not": {"required": ["algo", key],
            "properties": {"algo": {"const": "tb"}, key: value}}})
    };
    if let Some(run) = doc.pointer_mut("/components/schemas/RunRequest") {
        run["allOf"] = json!([
            tb_with("alpha", json!({"type": "number"}), "algo tb takes no alpha"),
            tb_with(
                "decoupled",
                json!({"const": true}),
                "algo tb cannot be decoupled"
            )
        ]);
    }
    // Each job kind and each transform takes its own fields only (serde's deny_unknown_fields on
    // the enum, which utoipa states for structs but not for an enum's variants).
    for tagged in ["JobRequest", "Transform"] {
        let pointer = format!("/components/schemas/{tagged}/oneOf");
        if let Some(Value::Array(kinds)) = doc.pointer_mut(&pointer) {
            for kind in kinds {
                kind["additionalProperties"] = json!(false);
            }
        }
    }
    // The metrics a comparison draws, from the one list (compare::METRICS).
    let names = compare::metric_names().join("|");
    let pattern = format!("^({names})(,({names}))*$");
    // A Last-Event-ID is an event id: absent, never null (utoipa makes an optional header nullable).
    let event_id = json!({"type": "integer", "format": "int64"});
    if let Some(Value::Object(paths)) = doc.get_mut("paths") {
        for (path, operations) in paths {
            let Value::Object(operations) = operations else {
                continue;
            };
            for operation in operations.values_mut() {
                let Some(Value::Array(params)) = operation.get_mut("parameters") else {
                    continue;
                };
                for param in params {
                    match param["name"].as_str() {
                        Some("Last-Event-ID") => param["schema"] = event_id.clone(),
                        Some("metrics") if path == "/api/compare" => {
                            param["schema"]["pattern"] = json!(pattern)
                        }
                        _ => {}
                    }
                }
            }
        }
    }
    doc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_document_states_the_rules_utoipa_cannot() {
        let doc = document();
        let rules = doc.pointer("/components/schemas/RunRequest/allOf");
        assert_eq!(rules.and_then(Value::as_array).map(Vec::len), Some(2));
        for tagged in ["JobRequest", "Transform"] {
            let kinds = doc
                .pointer(&format!("/components/schemas/{tagged}/oneOf"))
                .unwrap();
            for kind in kinds.as_array().unwrap() {
                assert_eq!(kind["additionalProperties"], false, "{kind}");
            }
        }
        let params: Vec<&Value> = doc["paths"]
            .as_object()
            .unwrap()
            .values()
            .flat_map(|ops| ops.as_object().unwrap().values())
            .filter_map(|op| op["parameters"].as_array())
            .flatten()
            .collect();
        let event_ids: Vec<&&Value> = params
            .iter()
            .filter(|p| p["name"] == "Last-Event-ID")
            .collect();
        assert_eq!(event_ids.len(), 2);
        assert!(event_ids.iter().all(|p| p["schema"]["type"] == "integer"));
        let metrics = &doc["paths"]["/api/compare"]["get"]["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "metrics")
            .unwrap()["schema"]["pattern"];
        assert!(
            metrics
                .as_str()
                .unwrap()
                .starts_with("^(reward_median|modes|"),
            "{metrics}"
        );
    }
}
