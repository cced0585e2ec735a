//! Typed errors. Every operation has its own enum so callers can match on what went
//! wrong; nothing in the bridge panics on server behaviour.

use serde::Serialize;
use serde_json::Value;
use std::fmt;

/// Which part of a reasoning session an error or timeout happened in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Opening the connection and sending the request.
    Connect,
    /// Waiting for the response headers / the first token.
    FirstToken,
    /// Streaming the thought.
    Thinking,
    /// The answer request or the answer part of the stream.
    Answer,
    /// A control request (llama.cpp live `reasoning_end`).
    Control,
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Connect => "connect",
            Self::FirstToken => "first token",
            Self::Thinking => "thinking",
            Self::Answer => "answer",
            Self::Control => "control",
        })
    }
}

/// Why [`crate::Session::think`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ThinkError {
    /// The server refused the connection, or it could not be reached (after the bounded
    /// connect retries).
    #[error("cannot connect to {url} ({phase}) after {attempts} attempt(s): {detail}")]
    Connect {
        /// The URL that was requested.
        url: String,
        /// Request phase (thinking or answer request).
        phase: Phase,
        /// How many attempts were made.
        attempts: u32,
        /// The underlying error text.
        detail: String,
    },
    /// The host name did not resolve.
    #[error("cannot resolve host of {url}")]
    Dns {
        /// The URL that was requested.
        url: String,
    },
    /// No progress within the configured time.
    #[error("timeout in the {phase} phase after {waited_ms} ms")]
    Timeout {
        /// Where it stalled.
        phase: Phase,
        /// How long was waited.
        waited_ms: u64,
    },
    /// The server answered with an HTTP error status.
    #[error("HTTP {status} in the {phase} phase: {body}")]
    Http {
        /// The status code.
        status: u16,
        /// Request phase.
        phase: Phase,
        /// The start of the response body (at most 300 bytes).
        body: String,
    },
    /// The server refused the request as invalid (HTTP 400), e.g. a prompt longer than the
    /// context, or one the synthetic server's oracle cannot read. `error` is the reason
    /// from the response body (its `message` is the body excerpt if the body was not an
    /// error object). Retrying the same request does not help.
    #[error("HTTP 400 in the {phase} phase, request refused: {error}")]
    BadRequest {
        /// Request phase.
        phase: Phase,
        /// The server's error object.
        error: ApiError,
    },
    /// The server reported an error inside the event stream after it had started: a
    /// `data: {"error": {...}}` event (vLLM, SGLang, newer llama.cpp, followed by
    /// `data: [DONE]`) or an older llama.cpp `error: {...}` line.
    #[error("server error in the {phase} phase ({form}): {error}")]
    ServerError {
        /// Request phase.
        phase: Phase,
        /// How the server sent it.
        form: StreamErrorForm,
        /// The server's code, type and message.
        error: ApiError,
    },
    /// A line of the event stream was not valid SSE, an event's data was not the JSON the
    /// dialect expects, or the response had no event at all (e.g. an HTML page).
    #[error("malformed stream line {line} in the {phase} phase ({reason}): {excerpt}")]
    MalformedSse {
        /// Request phase.
        phase: Phase,
        /// 1-based line number in the stream.
        line: u64,
        /// The start of the line.
        excerpt: String,
        /// What was wrong.
        reason: String,
    },
    /// The stream ended cleanly but without the `[DONE]` marker (or the dialect's final
    /// chunk).
    #[error("stream ended without [DONE] in the {phase} phase")]
    NoDone {
        /// Request phase.
        phase: Phase,
    },
    /// The connection broke mid-stream (server killed, reset, truncated chunk).
    #[error("server closed the stream early in the {phase} phase: {detail}")]
    ServerClosed {
        /// Request phase.
        phase: Phase,
        /// The underlying error text.
        detail: String,
    },
    /// The answer phase produced no text.
    #[error("the answer phase returned no text")]
    EmptyAnswer,
    /// The request could not be built (bad URL, inconsistent options).
    #[error("invalid request: {0}")]
    InvalidRequest(String),
}

impl ThinkError {
    /// Whether retrying the same request could help (connect errors and 429/503).
    pub fn is_transient(&self) -> bool {
        match self {
            Self::Connect { .. } | Self::Timeout { .. } | Self::ServerClosed { .. } => true,
            Self::Http { status, .. } => *status == 429 || *status == 503,
            Self::ServerError { error, .. } => {
                matches!(error.code, Some(ErrorCode::Number(429 | 503)))
            }
            _ => false,
        }
    }

    /// Whether the server failed rather than the request: it is down, unreachable,
    /// stalled, overloaded, answered 5xx or sent a broken stream. Another server may
    /// answer the same request; a refused request (400, other 4xx), an empty answer or
    /// a request that could not be built would fail there too.
    pub fn is_server_failure(&self) -> bool {
        match self {
            Self::Connect { .. }
            | Self::Dns { .. }
            | Self::Timeout { .. }
            | Self::ServerError { .. }
            | Self::MalformedSse { .. }
            | Self::NoDone { .. }
            | Self::ServerClosed { .. } => true,
            Self::Http { status, .. } => *status >= 500 || matches!(*status, 408 | 429),
            Self::BadRequest { .. } | Self::EmptyAnswer | Self::InvalidRequest(_) => false,
        }
    }
}

/// How a server put an error into its event stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamErrorForm {
    /// An event whose data is a JSON object with an `error` member:
    /// `data: {"error": {"message": ..., "type": ..., "code": ...}}`.
    DataEvent,
    /// The non-standard `error: {...}` line older llama.cpp servers sent.
    LegacyErrorLine,
}

impl fmt::Display for StreamErrorForm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::DataEvent => "error event",
            Self::LegacyErrorLine => "legacy error: line",
        })
    }
}

/// The `code` of a server's error object, as the server gave it: a number (vLLM and
/// llama.cpp send the HTTP status) or a string (OpenAI, e.g. `"context_length_exceeded"`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(untagged)]
pub enum ErrorCode {
    /// A numeric code.
    Number(i64),
    /// A string code (a non-integer number is kept here as its JSON text).
    Text(String),
}

impl fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Number(n) => write!(f, "{n}"),
            Self::Text(s) => f.write_str(s),
        }
    }
}

/// An error object a server sent, OpenAI style: `{"error": {"message", "type", "code"}}`,
/// or the same members at the top level (vLLM's `{"object": "error", ...}`, llama.cpp's
/// legacy `error:` line).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ApiError {
    /// `code`, if the server sent one.
    pub code: Option<ErrorCode>,
    /// `type` (e.g. `invalid_request_error`, `server_error`), if the server sent one.
    #[serde(rename = "type")]
    pub kind: Option<String>,
    /// `message` (at most 500 bytes; empty if the server sent none).
    pub message: String,
}

impl fmt::Display for ApiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if self.message.is_empty() {
            "(no message)"
        } else {
            &self.message
        })?;
        match (&self.kind, &self.code) {
            (Some(k), Some(c)) => write!(f, " (type {k}, code {c})"),
            (Some(k), None) => write!(f, " (type {k})"),
            (None, Some(c)) => write!(f, " (code {c})"),
            (None, None) => Ok(()),
        }
    }
}

impl ApiError {
    /// Reads an error value: an object with `message` / `type` / `code` members, wrapped
    /// in an `error` member or not; a bare string is the message. `None` for anything
    /// else (an object with none of those members, a number, ...).
    pub fn from_value(v: &Value) -> Option<Self> {
        match v {
            Value::String(s) => Some(Self {
                code: None,
                kind: None,
                message: excerpt(s, 500),
            }),
            Value::Object(m) => {
                if let Some(inner) = m.get("error").filter(|e| !e.is_null()) {
                    return Self::from_value(inner).or_else(|| {
                        Some(Self {
                            code: None,
                            kind: None,
                            message: excerpt(&inner.to_string(), 500),
                        })
                    });
                }
                let message = m.get("message").or_else(|| m.get("content"));
                let kind = m.get("type").and_then(Value::as_str);
                let code = m.get("code").and_then(|c| match c {
                    Value::Number(n) => Some(match n.as_i64() {
                        Some(i) => ErrorCode::Number(i),
                        None => ErrorCode::Text(n.to_string()),
                    }),
                    Value::String(s) => Some(ErrorCode::Text(s.clone())),
                    _ => None,
                });
                if message.is_none() && kind.is_none() && code.is_none() {
                    return None;
                }
                Some(Self {
                    code,
                    kind: kind.map(str::to_string),
                    message: match message {
                        Some(Value::String(s)) => excerpt(s, 500),
                        Some(Value::Null) | None => String::new(),
                        Some(other) => excerpt(&other.to_string(), 500),
                    },
                })
            }
            _ => None,
        }
    }

    /// Reads an error response body or the value of an `error:` line: JSON as in
    /// [`ApiError::from_value`]; anything else becomes the message (at most 500 bytes).
    pub fn from_text(text: &str) -> Self {
        serde_json::from_str::<Value>(text)
            .ok()
            .and_then(|v| Self::from_value(&v))
            .unwrap_or_else(|| Self {
                code: None,
                kind: None,
                message: excerpt(text.trim(), 500),
            })
    }
}

/// Why a probe (`/health`, `/v1/models`) failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProbeError {
    /// Could not connect.
    #[error("cannot connect to {url}: {detail}")]
    Connect {
        /// The URL.
        url: String,
        /// The underlying error text.
        detail: String,
    },
    /// HTTP error status.
    #[error("HTTP {status} from {url}: {body}")]
    Http {
        /// The URL.
        url: String,
        /// The status.
        status: u16,
        /// Body excerpt.
        body: String,
    },
    /// Body was not the expected JSON.
    #[error("unexpected body from {url}: {detail}")]
    Body {
        /// The URL.
        url: String,
        /// What was wrong.
        detail: String,
    },
}

/// Why the synthetic server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// Binding the listening socket failed.
    #[error("cannot bind {addr}: {source}")]
    Bind {
        /// The address.
        addr: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A parameter is out of range.
    #[error("invalid synthetic-model parameter: {0}")]
    InvalidConfig(String),
    /// Starting the server's thread or its runtime failed.
    #[error("cannot start the server thread: {0}")]
    Spawn(std::io::Error),
}

/// An oracle could not tell the right action for a prompt.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("oracle: {0}")]
pub struct OracleError(pub String);

pub(crate) fn excerpt(s: &str, max: usize) -> String {
    if s.len() <= max {
        return s.to_string();
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}...", &s[..end])
}
