//! The HTTP/1.1 side of the synthetic server, served by hyper on a current-thread tokio
//! runtime: hyper parses the requests (a malformed one is answered 400 and its connection
//! closed), keeps connections alive, and frames the responses (`Content-Length` for JSON,
//! chunked transfer encoding for event streams).
//!
//! The runtime's thread only moves bytes. Every completions request is generated on a
//! thread of its own (the model sleeps between tokens), which hands its response to the
//! connection through a bounded channel, [`Out`]: first the head (a whole JSON response or
//! the start of an event stream), then one message per stream chunk, each written and
//! flushed as soon as it arrives. When the client goes away, hyper sees the end of file on
//! the busy connection (or the failed write) and drops the response body and with it the
//! channel's receiver: the generator's next send fails and generation stops.
//!
//! One fault is out of hyper's reach: `drop_after` wants an *incomplete* chunk and then an
//! abrupt close, and hyper only ever writes whole chunks. For it each connection keeps a
//! duplicate handle of its socket; the response body, told to drop the connection, first
//! lets hyper flush what it holds, then writes the start of a chunk on that handle, shuts
//! the socket down and fails, which makes hyper close the connection without ending the
//! chunked body.
//!
//! `tiny_http` 0.12, the first choice, was ruled out on reading its source: a connection's
//! socket is private to it (a request yields at most a writer), a connection is closed only
//! after the client ends it or asks for `Connection: close`, and a `Response` with a reader
//! goes through a chunk encoder that buffers 8 KiB before writing. So it could neither drop
//! a connection mid-chunk nor close connections on `stop`, and a paced stream would have
//! needed framing by hand on the raw writer.

use super::{Shared, completions};
use bytes::Bytes;
use http_body::{Body, Frame, SizeHint};
use hyper::body::Incoming;
use hyper::header::{AUTHORIZATION, CACHE_CONTROL, CONTENT_TYPE, HeaderValue, RETRY_AFTER};
use hyper::server::conn::http1;
use hyper::service::service_fn;
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::TokioIo;
use serde_json::json;
use std::convert::Infallible;
use std::io::{self, Write};
use std::net::{Shutdown, TcpStream};
use std::pin::{Pin, pin};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll, ready};
use std::time::Duration;
use tokio::sync::{Notify, mpsc};

/// Request bodies larger than this are refused (413).
const MAX_BODY_BYTES: usize = 64 * 1024 * 1024;

/// Messages a generator may have sent but the connection not yet written. Small: a client
/// that stops reading soon holds the generator up (its send blocks), as a full socket did.
const CHANNEL_MESSAGES: usize = 16;

/// What `drop_after` leaves on the wire before the shutdown: a chunk of 5 bytes (`data:`,
/// the start of an event) without the CRLF that ends it.
const DROP_FAULT_BYTES: &[u8] = b"5\r\ndata:";

/// What a generator thread sends to its connection.
#[derive(Debug)]
enum Msg {
    /// A whole JSON response (the first and only message).
    Json {
        status: u16,
        body: String,
        retry_after: Option<u32>,
    },
    /// The head of an event stream (the first message); chunks follow.
    SseStart,
    /// One chunk of the event stream: the bytes of one or more SSE events.
    Chunk(Bytes),
    /// The clean end of the chunked body (`0\r\n\r\n`).
    End,
    /// Fault `drop_after`: an incomplete chunk, then the socket is shut.
    Drop,
}

/// Where a generator writes its response. Every method returns `false` once the
/// connection is gone (the client disconnected, or the server stopped).
#[derive(Debug)]
pub(crate) struct Out {
    tx: mpsc::Sender<Msg>,
}

impl Out {
    fn send(&self, m: Msg) -> bool {
        self.tx.blocking_send(m).is_ok()
    }

    /// A complete JSON response; `retry_after` adds a `Retry-After` header (seconds).
    pub(crate) fn json(&self, status: u16, body: String, retry_after: Option<u32>) -> bool {
        self.send(Msg::Json {
            status,
            body,
            retry_after,
        })
    }

    /// Starts the `text/event-stream` response (chunked).
    pub(crate) fn start_sse(&self) -> bool {
        self.send(Msg::SseStart)
    }

    /// Writes one chunk (the bytes of one or more SSE events) and flushes it.
    pub(crate) fn chunk(&self, data: &[u8]) -> bool {
        data.is_empty() || self.send(Msg::Chunk(Bytes::copy_from_slice(data)))
    }

    /// Ends the chunked body cleanly.
    pub(crate) fn end(&self) -> bool {
        self.send(Msg::End)
    }

    /// Fault: drops the connection in the middle of a chunk.
    pub(crate) fn drop_mid_chunk(&self) {
        let _ = self.send(Msg::Drop);
    }
}

/// A response body: a whole one, or the event stream a generator feeds.
enum ResBody {
    Full(Option<Bytes>),
    Stream {
        rx: mpsc::Receiver<Msg>,
        /// The connection's socket (for the `drop_after` fault).
        raw: Arc<TcpStream>,
        /// The generator asked to drop the connection; hyper has been given a turn to
        /// flush what it holds.
        dropping: bool,
    },
}

fn aborted(what: &str) -> io::Error {
    io::Error::new(io::ErrorKind::ConnectionAborted, what.to_string())
}

impl Body for ResBody {
    type Data = Bytes;
    type Error = io::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, io::Error>>> {
        match self.get_mut() {
            Self::Full(b) => Poll::Ready(b.take().map(|b| Ok(Frame::data(b)))),
            Self::Stream { rx, raw, dropping } => {
                if *dropping {
                    // hyper flushed its buffer when this body last returned `Pending`.
                    let _ = (&**raw).write_all(DROP_FAULT_BYTES);
                    let _ = raw.shutdown(Shutdown::Both);
                    return Poll::Ready(Some(Err(aborted("injected fault: dropped mid-chunk"))));
                }
                match ready!(rx.poll_recv(cx)) {
                    Some(Msg::Chunk(b)) => Poll::Ready(Some(Ok(Frame::data(b)))),
                    Some(Msg::End) => Poll::Ready(None),
                    Some(Msg::Drop) => {
                        *dropping = true;
                        cx.waker().wake_by_ref();
                        Poll::Pending
                    }
                    // The generator stopped without ending the stream (the server is
                    // stopping): close the connection mid-body, as a dying server does.
                    Some(Msg::Json { .. } | Msg::SseStart) | None => {
                        Poll::Ready(Some(Err(aborted("the stream was abandoned"))))
                    }
                }
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        matches!(self, Self::Full(None))
    }

    fn size_hint(&self) -> SizeHint {
        match self {
            Self::Full(b) => SizeHint::with_exact(b.as_ref().map_or(0, |b| b.len() as u64)),
            Self::Stream { .. } => SizeHint::default(),
        }
    }
}

fn json_response(status: u16, body: String, retry_after: Option<u32>) -> Response<ResBody> {
    let mut r = Response::new(ResBody::Full(Some(Bytes::from(body))));
    *r.status_mut() = StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    r.headers_mut()
        .insert(CONTENT_TYPE, HeaderValue::from_static("application/json"));
    if let Some(s) = retry_after {
        r.headers_mut().insert(RETRY_AFTER, HeaderValue::from(s));
    }
    r
}

fn error_response(status: u16, message: &str) -> Response<ResBody> {
    json_response(
        status,
        json!({"error": {"message": message}}).to_string(),
        None,
    )
}

/// Serves until `stop` is notified: accepts connections and runs each on the runtime.
/// Returns when the accept loop ends; dropping the runtime afterwards closes every
/// connection still open.
pub(super) async fn serve(listener: tokio::net::TcpListener, sh: Arc<Shared>, stop: Arc<Notify>) {
    let mut stopped = pin!(stop.notified());
    loop {
        let accepted = std::future::poll_fn(|cx| {
            if stopped.as_mut().poll(cx).is_ready() {
                return Poll::Ready(None);
            }
            listener.poll_accept(cx).map(Some)
        })
        .await;
        let stream = match accepted {
            None => return,
            Some(Ok((stream, _))) => stream,
            Some(Err(e)) => {
                // E.g. out of file descriptors: wait instead of spinning.
                tracing::warn!("synthetic server: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(10)).await;
                continue;
            }
        };
        if sh.shutdown.load(Ordering::Acquire) {
            return;
        }
        let Some((stream, raw)) = with_raw_handle(stream) else {
            continue;
        };
        let sh = sh.clone();
        tokio::spawn(async move {
            let service = service_fn(move |req| handle(sh.clone(), raw.clone(), req));
            if let Err(e) = http1::Builder::new()
                .serve_connection(TokioIo::new(stream), service)
                .await
            {
                // Malformed requests (answered 400 by hyper), clients gone mid-stream,
                // injected drops.
                tracing::debug!("synthetic server connection ended: {e}");
            }
        });
    }
}

/// Sets `TCP_NODELAY` (every token is its own small write) and duplicates the socket's
/// handle for the `drop_after` fault.
fn with_raw_handle(
    stream: tokio::net::TcpStream,
) -> Option<(tokio::net::TcpStream, Arc<TcpStream>)> {
    let _ = stream.set_nodelay(true);
    let std = stream.into_std().ok()?;
    let raw = std.try_clone().ok()?;
    let stream = tokio::net::TcpStream::from_std(std).ok()?;
    Some((stream, Arc::new(raw)))
}

async fn handle(
    sh: Arc<Shared>,
    raw: Arc<TcpStream>,
    req: Request<Incoming>,
) -> Result<Response<ResBody>, Infallible> {
    sh.stats.requests.fetch_add(1, Ordering::Relaxed);
    // The whole body first, so the connection stays usable whatever the answer.
    let (head, body) = req.into_parts();
    let body = match read_body(body).await {
        Ok(b) => b,
        Err(r) => return Ok(r),
    };
    if let Some(key) = &sh.cfg.api_key {
        let auth = head.headers.get(AUTHORIZATION).map(HeaderValue::as_bytes);
        if auth != Some(format!("Bearer {key}").as_bytes()) {
            return Ok(error_response(401, "missing or wrong API key"));
        }
    }
    let chat = match (&head.method, head.uri.path()) {
        // A server that answers requests with an error status is not healthy either.
        (&Method::GET, "/health") => {
            return Ok(match sh.faults.lock().http_status {
                Some(status) => error_response(status, "injected fault"),
                None => json_response(200, r#"{"status":"ok"}"#.into(), None),
            });
        }
        (&Method::POST, "/admin/faults") if sh.cfg.admin => {
            let spec = serde_json::from_slice::<super::FaultsSpec>(&body)
                .map_err(|e| e.to_string())
                .and_then(|f| f.faults());
            return Ok(match spec {
                Ok(f) => {
                    tracing::info!("faults now {f:?}");
                    *sh.faults.lock() = f;
                    json_response(200, r#"{"status":"ok"}"#.into(), None)
                }
                Err(e) => error_response(400, &format!("faults: {e}")),
            });
        }
        (&Method::GET, "/v1/models") => {
            let body = json!({"object": "list", "data": [{"id": sh.cfg.model_name, "object": "model", "owned_by": "pace"}]}).to_string();
            return Ok(json_response(200, body, None));
        }
        (&Method::POST, "/v1/completions") => false,
        (&Method::POST, "/v1/chat/completions") => true,
        (_, "/health" | "/v1/models" | "/v1/completions" | "/v1/chat/completions") => {
            return Ok(error_response(405, "method not allowed"));
        }
        _ => return Ok(error_response(404, "not found")),
    };
    let (tx, mut rx) = mpsc::channel(CHANNEL_MESSAGES);
    let gen_sh = sh.clone();
    let spawned = std::thread::Builder::new()
        .name("pace-synth-gen".into())
        .spawn(move || completions(&gen_sh, &Out { tx }, &body, chat));
    if let Err(e) = spawned {
        return Ok(error_response(
            503,
            &format!("cannot start a generator: {e}"),
        ));
    }
    Ok(match rx.recv().await {
        Some(Msg::Json {
            status,
            body,
            retry_after,
        }) => json_response(status, body, retry_after),
        Some(Msg::SseStart) => {
            let mut r = Response::new(ResBody::Stream {
                rx,
                raw,
                dropping: false,
            });
            let h = r.headers_mut();
            h.insert(CONTENT_TYPE, HeaderValue::from_static("text/event-stream"));
            h.insert(CACHE_CONTROL, HeaderValue::from_static("no-cache"));
            r
        }
        // The generator ended without a response (the server is stopping).
        _ => error_response(503, "the server is stopping"),
    })
}

/// The whole request body, or the response that refuses it.
async fn read_body(mut body: Incoming) -> Result<Vec<u8>, Response<ResBody>> {
    let too_large = || error_response(413, "request body too large");
    if body.size_hint().lower() > MAX_BODY_BYTES as u64 {
        return Err(too_large());
    }
    let mut buf = Vec::new();
    while let Some(frame) = std::future::poll_fn(|cx| Pin::new(&mut body).poll_frame(cx)).await {
        match frame {
            Ok(f) => {
                if let Ok(d) = f.into_data() {
                    if buf.len() + d.len() > MAX_BODY_BYTES {
                        return Err(too_large());
                    }
                    buf.extend_from_slice(&d);
                }
            }
            Err(e) => {
                return Err(error_response(
                    400,
                    &format!("cannot read the request body: {e}"),
                ));
            }
        }
    }
    Ok(buf)
}
