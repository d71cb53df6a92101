//! Listings: the bounds of a JSON page (`limit`, `offset`) and its total count in `X-Total-Count`;
//! CSV downloads, the whole result by default, streamed from the database a page at a time (never
//! built in memory), with a `Content-Disposition` file name.

use std::collections::BTreeMap;
use std::future::Future;
use std::marker::PhantomData;

use axum::body::{Body, Bytes};
use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{header, HeaderName, HeaderValue};
use axum::response::{IntoResponse, Response};
use futures_util::stream;
use serde::de::DeserializeOwned;
use serde::Deserialize;

use utoipa::openapi::header::HeaderBuilder;
use utoipa::openapi::schema::ArrayBuilder;
use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};

use super::error::{ApiError, ErrorBody};
use crate::csv_cell::cell;
use crate::storage::{JobRow, MoleculeRow, Page, RunRow, StorageError};

/// Rows fetched per database query while streaming.
const PAGE: i64 = 2000;

/// The header of a paginated JSON listing that carries the number of items of all its pages.
pub static TOTAL_COUNT: HeaderName = HeaderName::from_static("x-total-count");

/// The most items a page of a JSON listing holds.
pub const MAX_PAGE: i64 = 1000;

/// The page of a JSON listing: `limit` (1 to [`MAX_PAGE`]) and `offset` (each endpoint says its
/// default).
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    /// At most this many items (1 to 1000).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
    /// Skip this many items first.
    #[param(minimum = 0)]
    pub offset: Option<i64>,
}

/// The rows of a CSV download: all of them from `offset`, or `limit` of them (no maximum).
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct WindowQuery {
    /// At most this many rows (default: all of them).
    #[param(minimum = 1)]
    pub limit: Option<i64>,
    /// Skip this many rows first.
    #[param(minimum = 0)]
    pub offset: Option<i64>,
}

impl WindowQuery {
    /// The rows asked for: all of them after `offset`, or `limit` of them.
    pub fn window(&self) -> Result<Window, ApiError> {
        let offset = self.offset.unwrap_or(0);
        if let Some(limit) = self.limit.filter(|&l| l < 1) {
            return Err(ApiError::bad_request(format!(
                "limit must be at least 1, got {limit}"
            )));
        }
        if offset < 0 {
            return Err(ApiError::bad_request(format!(
                "offset must be at least 0, got {offset}"
            )));
        }
        Ok(Window {
            offset,
            limit: self.limit,
        })
    }
}

impl PageQuery {
    /// The bounds of a listing of runs or jobs: [`MAX_PAGE`] a page at most, the default.
    pub fn listing(&self) -> Result<(i64, i64), ApiError> {
        self.bounds(MAX_PAGE, MAX_PAGE)
    }

    /// `limit` (1 to `max`, default `default`) and `offset` (at least 0) of a JSON listing.
    pub fn bounds(&self, default: i64, max: i64) -> Result<(i64, i64), ApiError> {
        let limit = self.limit.unwrap_or(default);
        let offset = self.offset.unwrap_or(0);
        if !(1..=max).contains(&limit) || offset < 0 {
            return Err(ApiError::bad_request(format!(
                "limit must be 1 to {max} and offset at least 0, got {limit} and {offset}"
            )));
        }
        Ok((limit, offset))
    }

    /// The rows of a CSV download of an endpoint that pages its JSON with these bounds: all of them
    /// after `offset`, or `limit` (at most [`MAX_PAGE`], as in JSON) of them.
    pub fn window(&self) -> Result<Window, ApiError> {
        if let Some(limit) = self.limit.filter(|&l| l > MAX_PAGE) {
            return Err(ApiError::bad_request(format!(
                "limit must be 1 to {MAX_PAGE} (leave it out for every row), got {limit}"
            )));
        }
        WindowQuery {
            limit: self.limit,
            offset: self.offset,
        }
        .window()
    }
}

/// A listing's query string: its page `P` ([`PageQuery`], or [`WindowQuery`] for a CSV download),
/// and the endpoint's own parameters `F`. As everywhere, a parameter that is neither is refused (400).
pub struct Paged<F, P = PageQuery> {
    pub page: P,
    pub query: F,
}

impl<S, F, P> FromRequestParts<S> for Paged<F, P>
where
    F: DeserializeOwned,
    P: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        let refused = |e: &dyn std::fmt::Display| {
            ApiError::bad_request(format!("Failed to deserialize query string: {e}"))
        };
        let pairs: Vec<(String, String)> =
            serde_urlencoded::from_str(parts.uri.query().unwrap_or_default())
                .map_err(|e| refused(&e))?;
        let (page, query): (Vec<_>, Vec<_>) = pairs
            .into_iter()
            .partition(|(key, _)| key == "limit" || key == "offset");
        // Each part back into a query string of its own, read into its type.
        let encode = |pairs: Vec<(String, String)>| -> Result<String, ApiError> {
            serde_urlencoded::to_string(pairs).map_err(|e| refused(&e))
        };
        Ok(Paged {
            page: serde_urlencoded::from_str(&encode(page)?).map_err(|e| refused(&e))?,
            query: serde_urlencoded::from_str(&encode(query)?).map_err(|e| refused(&e))?,
        })
    }
}

/// What a paginated JSON listing holds, named for its OpenAPI responses ([`PageResponses`]).
pub trait Listed: utoipa::ToSchema {
    /// The items, plural, capitalised as the start of a sentence ("Runs").
    const ITEMS: &'static str;
}

impl Listed for RunRow {
    const ITEMS: &'static str = "Runs";
}

impl Listed for JobRow {
    const ITEMS: &'static str = "Jobs";
}

impl Listed for MoleculeRow {
    const ITEMS: &'static str = "Molecules";
}

/// The responses of a listing answered by [`paged`] or [`counted`]: 200 with a page of `T` and its
/// `X-Total-Count`, 400 for an unknown parameter or a bad value. Declared here, beside the code
/// that makes them, for the OpenAPI document (`responses(PageResponses<RunRow>, ...)`).
pub struct PageResponses<T>(PhantomData<T>);

impl<T: Listed> utoipa::IntoResponses for PageResponses<T> {
    fn responses() -> BTreeMap<String, RefOr<utoipa::openapi::Response>> {
        let rows = ArrayBuilder::new().items(Ref::from_schema_name(T::name()));
        let total = HeaderBuilder::new()
            .schema(<i64 as utoipa::PartialSchema>::schema())
            .description(Some(format!("{} that pass the filters", T::ITEMS)))
            .build();
        let page = ResponseBuilder::new()
            .description(format!("A page of {}", T::ITEMS.to_lowercase()))
            .header(TOTAL_COUNT.as_str(), total)
            .content(
                "application/json",
                ContentBuilder::new().schema(Some(rows)).build(),
            )
            .build();
        let refused = ResponseBuilder::new()
            .description("Unknown parameter or bad value")
            .content(
                "application/json",
                ContentBuilder::new()
                    .schema(Some(Ref::from_schema_name(
                        <ErrorBody as utoipa::ToSchema>::name(),
                    )))
                    .build(),
            )
            .build();
        BTreeMap::from([
            ("200".to_owned(), page.into()),
            ("400".to_owned(), refused.into()),
        ])
    }
}

/// A stored listing's page as JSON, its total count in `X-Total-Count`.
pub fn paged<T: serde::Serialize>(page: Page<T>) -> Response {
    counted(page.rows, page.total)
}

/// A JSON listing's page with its total count.
pub fn counted<T: serde::Serialize>(items: T, total: i64) -> Response {
    (
        [(TOTAL_COUNT.clone(), HeaderValue::from(total))],
        axum::Json(items),
    )
        .into_response()
}

/// Which rows of a result a CSV download holds: all, or a window of them.
#[derive(Debug, Clone, Copy)]
pub struct Window {
    pub offset: i64,
    /// None: to the end.
    pub limit: Option<i64>,
}

impl Window {
    /// Every row.
    pub const ALL: Window = Window {
        offset: 0,
        limit: None,
    };
}

/// A CSV response named `filename` with `header` and the rows of `window`: `fetch(offset, limit)`
/// returns up to `limit` rows from `offset`, each as its fields. A database error mid-stream ends
/// the body early (the client sees a truncated transfer, not a complete-looking file).
pub fn csv<F, Fut>(filename: &str, header: &[&str], window: Window, fetch: F) -> Response
where
    F: Fn(i64, i64) -> Fut + Send + Sync + 'static,
    Fut: Future<Output = Result<Vec<Vec<String>>, StorageError>> + Send + 'static,
{
    /// Where the stream is: the header to send, rows from an offset, or the end.
    enum Next {
        Header(Bytes),
        Rows(i64),
        Done,
    }
    let end = window.limit.map(|l| window.offset.saturating_add(l));
    let first = Next::Header(record(header.iter().map(|h| h.to_string())));
    let body = stream::unfold(first, move |next| {
        let rows = match &next {
            Next::Rows(offset) => {
                let limit = end.map_or(PAGE, |e| (e - offset).min(PAGE));
                (limit > 0).then(|| (*offset, limit, fetch(*offset, limit)))
            }
            _ => None,
        };
        async move {
            match (next, rows) {
                (Next::Header(h), _) => Some((Ok(h), Next::Rows(window.offset))),
                (Next::Rows(_), Some((offset, limit, rows))) => match rows.await {
                    Ok(rows) => {
                        let n = rows.len() as i64;
                        let chunk: Vec<u8> = rows.into_iter().flat_map(record).collect();
                        let next = if n < limit {
                            Next::Done
                        } else {
                            Next::Rows(offset + n)
                        };
                        Some((Ok(Bytes::from(chunk)), next))
                    }
                    Err(e) => {
                        tracing::error!("CSV export: {e}");
                        Some((Err(std::io::Error::other(e.to_string())), Next::Done))
                    }
                },
                _ => None,
            }
        }
    });
    let disposition = format!("attachment; filename=\"{filename}\"");
    (
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        Body::from_stream(body),
    )
        .into_response()
}

/// One CSV line (quoted where needed, formula-like cells escaped: `csv_cell`), as bytes.
fn record(fields: impl IntoIterator<Item = String>) -> Bytes {
    let mut writer = ::csv::Writer::from_writer(Vec::new());
    writer
        .write_record(fields.into_iter().map(|f| cell(&f).into_owned()))
        .expect("writing to memory");
    Bytes::from(writer.into_inner().expect("writing to memory"))
}

/// A JSON value as a CSV field: strings as they are, null and absent as empty, the rest as JSON.
pub fn field(value: Option<&serde_json::Value>) -> String {
    match value {
        None | Some(serde_json::Value::Null) => String::new(),
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use utoipa::IntoParams;

    #[test]
    fn the_documented_page_maximum_is_the_one_applied() {
        let params = PageQuery::into_params(|| None);
        let limit = params.iter().find(|p| p.name == "limit").unwrap();
        let schema = serde_json::to_value(&limit.schema).unwrap();
        assert_eq!(schema["maximum"], MAX_PAGE, "{schema}");
        let over = PageQuery {
            limit: Some(MAX_PAGE + 1),
            offset: None,
        };
        assert!(over.listing().is_err());
    }
}
