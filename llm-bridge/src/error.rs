//! Typed errors. Every operation has its own enum so callers can match on what went
//! wrong; nothing in the bridge panics on server behaviour.

use serde::Serialize;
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
    /// A line of the event stream was not valid SSE, or an event's data was not the JSON
    /// the dialect expects.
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
            _ => false,
        }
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
    /// Spawning the accept thread failed.
    #[error("cannot spawn server thread: {0}")]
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
