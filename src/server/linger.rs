//! Lingering close: a request refused before its body was read (a 401 for a missing token, a 413
//! for a body over the limit) still has a client sending that body. Closing at once would reset
//! the connection under the client, which then reports a broken pipe instead of the refusal; and a
//! kept-alive connection with unread bytes cannot carry the next request. So the rest of such a
//! body is read and thrown away (at most [`DRAIN_BYTES`] for at most [`DRAIN_TIME`]) before the
//! answer goes out, and the answer says `Connection: close`.

use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::body::{Body, Bytes, HttpBody};
use axum::extract::Request;
use axum::http::{header, HeaderValue};
use axum::middleware::Next;
use axum::response::Response;
use futures_util::StreamExt;
use http_body::{Frame, SizeHint};
use tokio::sync::oneshot;

/// The most bytes of an unread body thrown away before answering (4 x the upload limit).
const DRAIN_BYTES: usize = 64 << 20;
/// The longest a client may take to send the rest of a refused body.
const DRAIN_TIME: Duration = Duration::from_secs(10);

/// The middleware: the handler sees the body as usual; what it left unread is drained after it.
pub(super) async fn linger(req: Request, next: Next) -> Response {
    let (back, mut unread) = oneshot::channel();
    let req = req.map(|body| {
        Body::new(Returning {
            inner: Some(body),
            back: Some(back),
            ended: false,
        })
    });
    let mut resp = next.run(req).await;
    // The handler has returned, so its request (and the body) is gone: sent back or read out.
    if let Ok(rest) = unread.try_recv() {
        drain(rest).await;
        resp.headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    resp
}

/// Reads and discards `rest` within the bounds.
async fn drain(rest: Body) {
    let mut stream = rest.into_data_stream();
    let _ = tokio::time::timeout(DRAIN_TIME, async {
        let mut read = 0;
        while let Some(Ok(chunk)) = stream.next().await {
            read += chunk.len();
            if read > DRAIN_BYTES {
                break;
            }
        }
    })
    .await;
}

/// A request body that, dropped before its end, hands what is left back to [`linger`].
struct Returning {
    inner: Option<Body>,
    back: Option<oneshot::Sender<Body>>,
    /// The body said it has no more frames (not every body knows it before that).
    ended: bool,
}

impl HttpBody for Returning {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        let Some(body) = self.inner.as_mut() else {
            return Poll::Ready(None);
        };
        let frame = Pin::new(body).poll_frame(cx);
        if let Poll::Ready(None) = frame {
            self.ended = true;
        }
        frame
    }

    fn is_end_stream(&self) -> bool {
        self.ended || self.inner.as_ref().is_none_or(HttpBody::is_end_stream)
    }

    fn size_hint(&self) -> SizeHint {
        self.inner
            .as_ref()
            .map_or_else(|| SizeHint::with_exact(0), HttpBody::size_hint)
    }
}

impl Drop for Returning {
    fn drop(&mut self) {
        if let (Some(body), Some(back)) = (self.inner.take(), self.back.take()) {
            if !self.ended && !body.is_end_stream() {
                // linger is waiting for this; if it is gone, so is the connection.
                let _ = back.send(body);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::routing::post;
    use axum::Router;
    use tower::ServiceExt;

    async fn refuse_unread() -> axum::http::StatusCode {
        axum::http::StatusCode::UNAUTHORIZED
    }

    async fn read_all(body: Bytes) -> String {
        body.len().to_string()
    }

    /// POSTs a body of `chunks` chunks of 1 KiB to `path` through [`linger`]: the response, and
    /// how many chunks were taken from the body.
    async fn post_chunks(path: &str, chunks: usize) -> (Response, usize) {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let taken = std::sync::Arc::new(AtomicUsize::new(0));
        let seen = taken.clone();
        let stream = futures_util::stream::iter(0..chunks).map(move |_| {
            seen.fetch_add(1, Ordering::SeqCst);
            Ok::<_, std::io::Error>(Bytes::from(vec![0u8; 1024]))
        });
        let app = Router::new()
            .route("/refuse", post(refuse_unread))
            .route("/read", post(read_all))
            .layer(axum::middleware::from_fn(linger));
        let req = Request::post(path).body(Body::from_stream(stream)).unwrap();
        let resp = app.oneshot(req).await.unwrap();
        (resp, taken.load(Ordering::SeqCst))
    }

    #[tokio::test]
    async fn an_unread_body_is_drained_and_the_connection_closed() {
        let (resp, taken) = post_chunks("/refuse", 100).await;
        assert_eq!(resp.status(), 401);
        assert_eq!(resp.headers()[header::CONNECTION], "close");
        assert_eq!(taken, 100);
    }

    #[tokio::test]
    async fn a_read_body_keeps_the_connection() {
        let (resp, taken) = post_chunks("/read", 3).await;
        assert_eq!(resp.status(), 200);
        assert!(resp.headers().get(header::CONNECTION).is_none());
        assert_eq!(taken, 3);
    }

    #[tokio::test]
    async fn draining_stops_at_its_bound() {
        let chunks = DRAIN_BYTES / 1024 + 10;
        let (resp, taken) = post_chunks("/refuse", chunks).await;
        assert_eq!(resp.headers()[header::CONNECTION], "close");
        assert!(taken > DRAIN_BYTES / 1024 && taken < chunks, "{taken}");
    }
}
