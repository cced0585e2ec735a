//! Budget-bounded streaming reasoning sessions.
//!
//! A [`Session`] belongs to one thread (the executive's reasoning thread) and one server.
//! [`Session::think`] streams a thought, stops it at the hard budget, at the request's
//! deadline, or when another thread calls [`Cutter::cut`], and then gets the answer.
//!
//! Threading: each HTTP request runs on a short-lived reader thread that parses the event
//! stream and forwards decoded chunks over a bounded channel; the session thread waits on
//! that channel, the cut channel and the deadline at once, so a cut or a deadline is acted
//! on immediately even while the server is silent. On a cut the session stops listening
//! at once (that instant is the *cut latency* end point) and tells the reader to drop the
//! connection, which it does as soon as its blocking read returns (the next chunk); the
//! server sees the disconnect then.

use crate::constraint::{ConstraintField, answer_texts};
use crate::dialect::{
    BodySpec, ChatAnswer, ChatBodySpec, ChatMessage, ChunkError, Delta, Dialect, Endpoint, Finish,
    Sampling, ServerBudgetSpec, ThinkEnd, build_body, build_chat_body, decode_chunk,
};
use crate::error::{ApiError, Phase, ProbeError, StreamErrorForm, ThinkError, excerpt};
use crate::speed::SpeedEstimator;
use crate::sse::{SseItem, SseParser};
use crate::template::{Delimiters, Template};
use crossbeam_channel::{Receiver, Sender, bounded, select};
use parking_lot::Mutex;
use serde::Serialize;
use serde_json::Value;
use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Where and how to reach a server.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Base URL, e.g. `http://127.0.0.1:8080` (no trailing `/v1`).
    pub base_url: String,
    /// The server's dialect.
    pub dialect: Dialect,
    /// How a thought is ended at the budget or the deadline.
    pub think_end: ThinkEnd,
    /// Which endpoint the requests go to (default: completions, with the bridge's
    /// template). On the chat endpoint `think_end` is `Portable` (the bridge cuts at the
    /// hard budget) or `ServerBudget` (the dialect's per-request budget field, vLLM and
    /// SGLang).
    pub endpoint: Endpoint,
    /// Chat endpoint: how the answer follows a cut thought.
    pub chat_answer: ChatAnswer,
    /// `model` field of requests (vLLM/SGLang need it when they serve several).
    pub model: Option<String>,
    /// Name of an environment variable holding an API key, sent as `Authorization: Bearer`.
    /// The key is read once at [`Session::new`] and never printed or logged.
    pub api_key_env: Option<String>,
    /// TCP connect timeout.
    pub connect_timeout: Duration,
    /// Time allowed from sending a request to its first chunk.
    pub first_token_timeout: Duration,
    /// Time allowed between two chunks of a running stream.
    pub stall_timeout: Duration,
    /// Retries after a connect error (only connect errors are retried).
    pub connect_retries: u32,
    /// First retry delay; doubles per retry.
    pub retry_backoff: Duration,
    /// Capacity of the reader-to-session channel (in batches of chunks).
    pub channel_capacity: usize,
}

impl ServerConfig {
    /// Defaults for `base_url` with `dialect`.
    pub fn new(base_url: impl Into<String>, dialect: Dialect) -> Self {
        Self {
            base_url: base_url.into().trim_end_matches('/').to_string(),
            dialect,
            think_end: ThinkEnd::Portable,
            endpoint: Endpoint::Completions,
            chat_answer: ChatAnswer::Auto,
            model: None,
            api_key_env: None,
            connect_timeout: Duration::from_secs(2),
            first_token_timeout: Duration::from_secs(60),
            stall_timeout: Duration::from_secs(30),
            connect_retries: 2,
            retry_backoff: Duration::from_millis(50),
            channel_capacity: 64,
        }
    }
}

/// One reasoning request.
#[derive(Debug, Clone)]
pub struct ThinkRequest {
    /// The full prompt, chat template already applied; for thinking templates it ends
    /// inside the opened thinking block (see [`Template::apply`]). The completions
    /// endpoint sends it.
    pub prompt: String,
    /// The untemplated system and user messages the chat endpoint sends (the server
    /// applies its own template). Set by [`ThinkRequest::from_template`]; a request
    /// without them cannot go to the chat endpoint.
    pub chat: Option<ChatParts>,
    /// Whether the prompt opened a thinking block. `false` (non-thinking baselines): no
    /// thinking phase, only the answer request.
    pub thinking: bool,
    /// Soft budget in tokens. The bridge does not enforce it (the caller states it in the
    /// prompt); it is reported back for the record.
    pub soft_budget: u32,
    /// Hard budget in thinking tokens: the thought is truncated there.
    pub hard_budget: u32,
    /// Cut the thought at this instant (monotonic clock).
    pub deadline: Option<Instant>,
    /// Answer reserve: `max_tokens` of the answer phase.
    pub c_output: u32,
    /// Stop sequences of the answer (e.g. `"\n"` after an `Action:` line).
    pub answer_stop: Vec<String>,
    /// Text the answer request starts with (e.g. `"Action:"`), so even a weak model
    /// answers in the asked format; it begins [`ThinkOutcome::answer`]. Used by the
    /// portable answer request (after a natural end, a budget stop or a cut, and for
    /// non-thinking requests); an in-stream ending (server budget, live control) cannot
    /// inject it.
    pub answer_prefix: String,
    /// The answers the answer phase may give (e.g. the valid actions), each the text
    /// after `answer_prefix`; empty: unconstrained. Every request that only asks for the
    /// answer carries them in the dialect's field ([`Dialect::constraint_field`]: a GBNF
    /// `grammar`, vLLM `structured_outputs.choice`, SGLang `regex`), never a thinking
    /// request. An answer that comes in the thinking stream (natural end on the chat
    /// endpoint, server budget, live control) and the generic dialect stay unconstrained;
    /// [`ThinkOutcome::answer_constraint`] and its note say which happened.
    pub answer_choices: Vec<String>,
    /// Sampling parameters.
    pub sampling: Sampling,
    /// Delimiters and early-stopping sentence.
    pub delimiters: Delimiters,
    /// The caller's id of this thought (e.g. the executive's job id): [`Cutter::cut_tagged`]
    /// cuts only the thought with this tag. Default 0.
    pub tag: u64,
}

/// The messages of a chat request: an optional system message and one user message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChatParts {
    /// The system message.
    pub system: Option<String>,
    /// The user message.
    pub user: String,
}

impl ThinkRequest {
    /// A request for either endpoint: `prompt` is `template` applied to `system` and
    /// `user` (completions), `chat` keeps the two (chat); `thinking` is
    /// [`Template::thinks`].
    pub fn from_template(
        template: Template,
        system: Option<&str>,
        user: &str,
        delimiters: &Delimiters,
        hard_budget: u32,
    ) -> Self {
        let mut r = Self::new(template.apply(system, user, delimiters), hard_budget);
        r.chat = Some(ChatParts {
            system: system.map(str::to_string),
            user: user.to_string(),
        });
        r.thinking = template.thinks();
        r.delimiters = delimiters.clone();
        r
    }

    /// A thinking request with paper defaults (`c_output` 30, soft = hard / 1.2).
    pub fn new(prompt: impl Into<String>, hard_budget: u32) -> Self {
        Self {
            prompt: prompt.into(),
            chat: None,
            thinking: true,
            soft_budget: (f64::from(hard_budget) / 1.2).round() as u32,
            hard_budget,
            deadline: None,
            c_output: 30,
            answer_stop: Vec::new(),
            answer_prefix: String::new(),
            answer_choices: Vec::new(),
            sampling: Sampling::default(),
            delimiters: Delimiters::default(),
            tag: 0,
        }
    }
}

impl ThinkOutcome {
    /// The outcome of `req` before anything arrived (no thinking, no answer yet).
    pub fn empty(req: &ThinkRequest, think_end: ThinkEnd) -> Self {
        ThinkOutcome {
            stop_reason: StopReason::NoThinking,
            ended_by: EndedBy::Model,
            thinking: String::new(),
            thinking_tokens: 0,
            token_source: TokenSource::Chunks,
            thinking_chunks: 0,
            answer: String::new(),
            answer_tokens: 0,
            soft_budget: req.soft_budget,
            hard_budget: req.hard_budget,
            timings: ThinkTimings::default(),
            tokens_per_s: None,
            server_timings: None,
            think_end,
            endpoint: Endpoint::Completions,
            budget_enforced_by: None,
            budget_note: None,
            chat_answer: None,
            answer_constraint: None,
            answer_constraint_note: None,
        }
    }
}

/// Why the thinking phase ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The model closed its thought itself (`</think>` or end of sequence).
    Natural,
    /// The hard budget was reached (by the server's `max_tokens` / thinking budget, or by
    /// the client's own count).
    HardBudget,
    /// The request's deadline passed.
    DeadlineCut,
    /// [`Cutter::cut`] was called.
    Cut,
    /// The server ended the stream for another reason (`finish_reason` other than stop or
    /// length, e.g. `abort`).
    ServerEnd,
    /// The request had no thinking phase.
    NoThinking,
}

/// How thinking tokens were counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TokenSource {
    /// Exact: the thinking request's `usage.completion_tokens` / `tokens_predicted`
    /// (completions endpoint).
    Usage,
    /// Exact: the reasoning tokens of the chat endpoint's usage
    /// (`usage.completion_tokens_details.reasoning_tokens`, SGLang `usage.reasoning_tokens`).
    UsageReasoning,
    /// Exact: the chat endpoint's `usage.completion_tokens` while the stream was still in
    /// the thought (vLLM `continuous_usage_stats`, or a stream that ended in the thought).
    UsageCompletion,
    /// One per stream chunk with text (exact where the server sends one token per chunk;
    /// an under-count where it batches, e.g. vLLM `--stream-interval`).
    Chunks,
}

impl TokenSource {
    /// Whether the count came from the server's usage (exact).
    pub fn is_exact(self) -> bool {
        !matches!(self, Self::Chunks)
    }
}

/// Who enforced the hard budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BudgetEnforcement {
    /// The server, by the thinking request's `max_tokens` (completions, portable).
    MaxTokens,
    /// The server, by its thinking-budget field (vLLM `thinking_token_budget`, SGLang
    /// `custom_params.thinking_budget`, llama.cpp `reasoning_budget_tokens`).
    ServerField,
    /// The bridge, by closing the stream when its count reached the budget (the chat
    /// endpoint without a per-request budget field; `budget_note` says why).
    ClientCut,
}

/// Which side ended the thought.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndedBy {
    /// The model.
    Model,
    /// The bridge (closed the stream, then asked for the answer).
    Client,
    /// The server forced the end delimiter (server thinking budget / live control).
    Server,
}

/// Timings of one thought, in milliseconds (cut latency in microseconds).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ThinkTimings {
    /// Request sent to first thinking token.
    pub ttft_ms: Option<f64>,
    /// Request sent to the end of the thinking phase.
    pub thinking_ms: f64,
    /// From `cut()` (or the deadline instant) to the bridge having stopped the stream
    /// (stream abandoned, reader told to close; or, with live control, the control request
    /// acknowledged).
    pub cut_latency_us: Option<f64>,
    /// From `cut()` / the deadline / the budget stop to the first answer token.
    pub cut_to_first_answer_token_ms: Option<f64>,
    /// Start of the answer phase to its last token.
    pub answer_ms: f64,
    /// Whole `think` call.
    pub total_ms: f64,
}

/// The result of [`Session::think`].
#[derive(Debug, Clone, Serialize)]
pub struct ThinkOutcome {
    /// Why thinking stopped.
    pub stop_reason: StopReason,
    /// Who ended the thought.
    pub ended_by: EndedBy,
    /// The thought (without delimiters).
    pub thinking: String,
    /// Thinking tokens.
    pub thinking_tokens: u32,
    /// How `thinking_tokens` was counted.
    pub token_source: TokenSource,
    /// Thinking chunks with text (always counted, for comparison with `thinking_tokens`).
    pub thinking_chunks: u32,
    /// The answer text.
    pub answer: String,
    /// Answer tokens (chunks, or usage when reported).
    pub answer_tokens: u32,
    /// The soft budget of the request (for the record).
    pub soft_budget: u32,
    /// The hard budget of the request.
    pub hard_budget: u32,
    /// Timings.
    pub timings: ThinkTimings,
    /// This thought's decode rate (tokens/s between first and last thinking token).
    pub tokens_per_s: Option<f64>,
    /// llama.cpp `timings` object of the last stream that reported one.
    pub server_timings: Option<Value>,
    /// How the thought was to be ended.
    pub think_end: ThinkEnd,
    /// The endpoint the requests went to.
    pub endpoint: Endpoint,
    /// Who enforced the hard budget (`None`: no thinking phase).
    pub budget_enforced_by: Option<BudgetEnforcement>,
    /// Why the budget could only be enforced by the bridge's cut, and how exact that is.
    pub budget_note: Option<String>,
    /// Chat endpoint: how the answer after a cut thought was asked for (`None`: the answer
    /// came in the thinking stream, or the completions endpoint).
    pub chat_answer: Option<ChatAnswer>,
    /// The field the answer request carried the request's answer choices in (`None`: no
    /// choices, or they could not be sent: see the note).
    pub answer_constraint: Option<ConstraintField>,
    /// Why the request's answer choices did not constrain the answer.
    pub answer_constraint_note: Option<String>,
}

/// Kind of a streamed event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// Thinking text.
    Thinking,
    /// Answer text.
    Answer,
}

/// One streamed piece of text, handed to the caller's callback as it arrives.
#[derive(Debug, Clone, Copy)]
pub struct ThinkEvent<'a> {
    /// Thinking or answer.
    pub kind: EventKind,
    /// The text of the chunk.
    pub text: &'a str,
    /// Running token count of this phase.
    pub tokens: u32,
    /// When the chunk reached the session thread.
    pub at: Instant,
}

#[derive(Debug)]
struct CutState {
    active: bool,
    tag: u64,
    cut_at: Option<Instant>,
}

#[derive(Debug)]
struct CutShared {
    tx: Sender<()>,
    /// The receiving end, for a session that takes the cutter over
    /// ([`Session::adopting`]).
    rx: Receiver<()>,
    state: Mutex<CutState>,
}

/// Ends the running thought of a [`Session`] from another thread. `Send + Sync`, cheap
/// to clone, valid for the session's lifetime.
#[derive(Debug, Clone)]
pub struct Cutter {
    shared: Arc<CutShared>,
}

impl Cutter {
    /// Cuts the thought now. Returns `false` if no thought was running or it was already
    /// cut. The instant of the call is the start of the measured cut latency.
    pub fn cut(&self) -> bool {
        self.cut_if(|_| true)
    }

    /// Cuts the thought now if it is the one whose request carried `tag`
    /// ([`ThinkRequest::tag`]). Returns `false` if that thought is not running (not
    /// started yet, already over, or another one runs) or was already cut, so a cut
    /// aimed at one thought never lands on the next.
    pub fn cut_tagged(&self, tag: u64) -> bool {
        self.cut_if(|t| t == tag)
    }

    fn cut_if(&self, matches: impl Fn(u64) -> bool) -> bool {
        let now = Instant::now();
        let mut s = self.shared.state.lock();
        if !s.active || s.cut_at.is_some() || !matches(s.tag) {
            return false;
        }
        s.cut_at = Some(now);
        drop(s);
        let _ = self.shared.tx.try_send(());
        true
    }

    /// Whether a thought is running.
    pub fn is_thinking(&self) -> bool {
        self.shared.state.lock().active
    }
}

/// An API key that never shows in `Debug` output.
#[derive(Clone)]
struct Secret(String);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(<redacted>)")
    }
}

/// A reasoning session against one server.
#[derive(Debug)]
pub struct Session {
    cfg: ServerConfig,
    agent: ureq::Agent,
    key: Option<Secret>,
    speed: SpeedEstimator,
    cut: Arc<CutShared>,
    cut_rx: Receiver<()>,
}

enum ReaderMsg {
    Opened,
    Deltas(Vec<Delta>),
    Done,
    Eof,
    Err(ThinkError),
}

/// One streaming request running on its reader thread.
struct Stream {
    rx: Receiver<ReaderMsg>,
    stop: Arc<AtomicBool>,
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

struct ThinkGuard<'a>(&'a CutShared);

impl Drop for ThinkGuard<'_> {
    fn drop(&mut self) {
        self.0.state.lock().active = false;
    }
}

impl Session {
    /// A session with a fresh keep-alive agent and a default speed estimator (150 tok/s
    /// prior).
    pub fn new(cfg: ServerConfig) -> Result<Self, ThinkError> {
        Self::with_speed(cfg, SpeedEstimator::default())
    }

    /// A session that records into the given estimator (share one per server).
    pub fn with_speed(cfg: ServerConfig, speed: SpeedEstimator) -> Result<Self, ThinkError> {
        let (agent, key) = Self::connect_parts(&cfg)?;
        let (tx, cut_rx) = bounded(1);
        Ok(Self {
            cfg,
            agent,
            key,
            speed,
            cut: Arc::new(CutShared {
                tx,
                rx: cut_rx.clone(),
                state: Mutex::new(CutState {
                    active: false,
                    tag: 0,
                    cut_at: None,
                }),
            }),
            cut_rx,
        })
    }

    /// A session that takes over `cutter`, the handle of an earlier session (whose
    /// thread died): whoever holds the handle (the watchdog) cuts this session's thoughts
    /// from now on. A cut pending from the old session is dropped.
    pub fn adopting(cfg: ServerConfig, cutter: &Cutter) -> Result<Self, ThinkError> {
        let (agent, key) = Self::connect_parts(&cfg)?;
        let cut = cutter.shared.clone();
        while cut.rx.try_recv().is_ok() {}
        {
            let mut s = cut.state.lock();
            s.active = false;
            s.cut_at = None;
        }
        Ok(Self {
            cfg,
            agent,
            key,
            speed: SpeedEstimator::default(),
            cut_rx: cut.rx.clone(),
            cut,
        })
    }

    /// Points the session at another server (a fallback): new connections, a fresh
    /// speed estimate (the rate is the server's), the same [`Cutter`]. Must not be called
    /// while a thought runs (it takes `&mut self`, as [`Session::think`] does).
    pub fn retarget(&mut self, cfg: ServerConfig) -> Result<(), ThinkError> {
        let (agent, key) = Self::connect_parts(&cfg)?;
        self.cfg = cfg;
        self.agent = agent;
        self.key = key;
        self.speed = SpeedEstimator::default();
        Ok(())
    }

    /// Checks `cfg` and builds its keep-alive agent and key.
    fn connect_parts(cfg: &ServerConfig) -> Result<(ureq::Agent, Option<Secret>), ThinkError> {
        if !(cfg.base_url.starts_with("http://") || cfg.base_url.starts_with("https://")) {
            return Err(ThinkError::InvalidRequest(format!(
                "base URL must start with http:// or https://: {}",
                cfg.base_url
            )));
        }
        if cfg.endpoint == Endpoint::Chat {
            if !cfg.dialect.has_chat() {
                return Err(ThinkError::InvalidRequest(format!(
                    "dialect {:?} has no chat endpoint (use llamacpp)",
                    cfg.dialect
                )));
            }
            let ok = match cfg.think_end {
                ThinkEnd::Portable => true,
                ThinkEnd::ServerBudget => cfg.dialect.chat_budget_field().is_some(),
                ThinkEnd::LiveControl => false,
            };
            if !ok {
                return Err(ThinkError::InvalidRequest(format!(
                    "dialect {:?} on the chat endpoint does not support think_end {:?} (no per-request thinking budget: use portable, the bridge cuts)",
                    cfg.dialect, cfg.think_end
                )));
            }
        } else if !cfg.dialect.supports(cfg.think_end) {
            return Err(ThinkError::InvalidRequest(format!(
                "dialect {:?} does not support think_end {:?}",
                cfg.dialect, cfg.think_end
            )));
        }
        let key = match &cfg.api_key_env {
            Some(var) => match std::env::var(var) {
                Ok(k) if !k.is_empty() => Some(Secret(k)),
                _ => {
                    return Err(ThinkError::InvalidRequest(format!(
                        "API key variable {var} is not set"
                    )));
                }
            },
            None => None,
        };
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_connect(Some(cfg.connect_timeout))
            .timeout_recv_response(Some(cfg.first_token_timeout))
            // A reader thread blocked on a silent server gives up after this; the session
            // itself reports the stall much earlier (stall_timeout).
            .timeout_per_read(Some(cfg.stall_timeout + cfg.first_token_timeout))
            .no_delay(true)
            .max_idle_connections_per_host(4)
            // Below common server keep-alive timeouts (llama-server: 5 s).
            .max_idle_age(Duration::from_secs(4))
            .build()
            .into();
        Ok((agent, key))
    }

    /// The server configuration.
    pub fn config(&self) -> &ServerConfig {
        &self.cfg
    }

    /// A handle that cuts this session's running thought.
    pub fn cutter(&self) -> Cutter {
        Cutter {
            shared: self.cut.clone(),
        }
    }

    /// The live speed estimate of this session's server.
    pub fn speed(&self) -> SpeedEstimator {
        self.speed.clone()
    }

    /// `GET /health`: `Ok` on a 2xx status.
    pub fn health(&self) -> Result<(), ProbeError> {
        self.get("/health").map(|_| ())
    }

    /// `GET /v1/models`: the model ids.
    pub fn models(&self) -> Result<Vec<String>, ProbeError> {
        let url = format!("{}/v1/models", self.cfg.base_url);
        let body = self.get("/v1/models")?;
        let v: Value = serde_json::from_str(&body).map_err(|e| ProbeError::Body {
            url: url.clone(),
            detail: e.to_string(),
        })?;
        let data = v["data"].as_array().ok_or_else(|| ProbeError::Body {
            url: url.clone(),
            detail: "no data array".into(),
        })?;
        Ok(data
            .iter()
            .filter_map(|m| m["id"].as_str().map(str::to_string))
            .collect())
    }

    fn get(&self, path: &str) -> Result<String, ProbeError> {
        let url = format!("{}{path}", self.cfg.base_url);
        let mut req = self.agent.get(&url);
        if let Some(k) = &self.key {
            req = req.header("Authorization", format!("Bearer {}", k.0));
        }
        let resp = req.call().map_err(|e| ProbeError::Connect {
            url: url.clone(),
            detail: e.to_string(),
        })?;
        let status = resp.status().as_u16();
        let body = resp
            .into_body()
            .with_config()
            .limit(1 << 20)
            .read_to_string()
            .map_err(|e| ProbeError::Body {
                url: url.clone(),
                detail: e.to_string(),
            })?;
        if !(200..300).contains(&status) {
            return Err(ProbeError::Http {
                url,
                status,
                body: excerpt(&body, 300),
            });
        }
        Ok(body)
    }

    /// Runs one budgeted thought and its answer.
    pub fn think(&mut self, req: &ThinkRequest) -> Result<ThinkOutcome, ThinkError> {
        self.think_with(req, &mut |_| {})
    }

    /// Like [`Session::think`], calling `on_event` for every chunk of text as it arrives
    /// (on this thread; keep it short, or forward into a channel).
    pub fn think_with(
        &mut self,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Result<ThinkOutcome, ThinkError> {
        if req.thinking && req.hard_budget == 0 {
            return Err(ThinkError::InvalidRequest("hard budget must be > 0".into()));
        }
        if req.c_output == 0 {
            return Err(ThinkError::InvalidRequest("c_output must be > 0".into()));
        }
        if let Some(i) = req.answer_choices.iter().position(|c| c.trim().is_empty()) {
            return Err(ThinkError::InvalidRequest(format!(
                "answer_choices[{i}] is empty"
            )));
        }
        // Arm the cutter: forget cuts aimed at an earlier thought.
        while self.cut_rx.try_recv().is_ok() {}
        {
            let mut s = self.cut.state.lock();
            s.active = true;
            s.tag = req.tag;
            s.cut_at = None;
        }
        let guard = ThinkGuard(&self.cut);
        let r = self.run(req, on_event);
        drop(guard);
        r
    }

    fn run(
        &self,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Result<ThinkOutcome, ThinkError> {
        if self.cfg.endpoint == Endpoint::Chat {
            return self.run_chat(req, on_event);
        }
        let t0 = Instant::now();
        let mut out = ThinkOutcome::empty(req, self.cfg.think_end);
        if req.thinking {
            out.budget_enforced_by = Some(if self.cfg.think_end == ThinkEnd::Portable {
                BudgetEnforcement::MaxTokens
            } else {
                BudgetEnforcement::ServerField
            });
        }
        if !req.thinking {
            // Non-thinking baseline: only the answer request.
            self.answer_request(req, &req.prompt, t0, &mut out, on_event)?;
            out.timings.total_ms = ms(t0.elapsed());
            return finish(out);
        }

        let single = self.cfg.think_end != ThinkEnd::Portable;
        let d = &req.delimiters;
        let portable_stop = [d.think_end.clone()];
        let spec = BodySpec {
            prompt: &req.prompt,
            max_tokens: if single {
                // room for the forced end (+ message) and the answer
                req.hard_budget
                    .saturating_add(req.c_output)
                    .saturating_add(64)
            } else {
                req.hard_budget
            },
            stop: if single { &[] } else { &portable_stop },
            model: self.cfg.model.as_deref(),
            sampling: &req.sampling,
            server_budget: single.then_some(ServerBudgetSpec {
                tokens: req.hard_budget,
                think_start: &d.think_start,
                think_end: &d.think_end,
                message: &d.early_stop,
            }),
            live_control: self.cfg.think_end == ThinkEnd::LiveControl,
            // The thought is free: choices bind the answer only.
            choices: None,
        };
        let body = build_body(self.cfg.dialect, &spec);
        let stream = self.open(self.cfg.dialect.completions_path(), &body, Phase::Thinking);

        let mut st = ThinkState::default();
        let mut deadline_rx = match req.deadline {
            Some(dl) => crossbeam_channel::at(dl),
            None => crossbeam_channel::never(),
        };
        let mut control_sent = false;
        let mut last_msg = t0;
        let mut opened = false;
        // The stop instant the cut-to-answer latency counts from.
        let mut stop_mark: Option<Instant> = None;
        let end: ThinkEnding = loop {
            let wait = if opened && st.first_token.is_some() {
                self.cfg.stall_timeout
            } else {
                self.cfg.first_token_timeout
            };
            let phase = if st.first_token.is_some() {
                Phase::Thinking
            } else {
                Phase::FirstToken
            };
            let timeout = crossbeam_channel::at(last_msg + wait);
            let cut: Option<(Instant, StopReason)> = select! {
                recv(stream.rx) -> msg => {
                    let now = Instant::now();
                    last_msg = now;
                    match msg {
                        Ok(ReaderMsg::Opened) => opened = true,
                        Ok(ReaderMsg::Deltas(batch)) => {
                            for delta in batch {
                                if st.apply(delta, now, req, on_event).is_some() {
                                    break;
                                }
                            }
                            if let Some(e) = st.ending.take() {
                                break e;
                            }
                            if !single && st.chunks > req.hard_budget && st.usage.is_none_or(|u| u > req.hard_budget) {
                                // Client-side safety net: the server ignored max_tokens.
                                break ThinkEnding::Portable { reason: StopReason::HardBudget, cut: true };
                            }
                        }
                        Ok(ReaderMsg::Done) => break st.stream_end(self.cfg.dialect, single, true)?,
                        Ok(ReaderMsg::Eof) => break st.stream_end(self.cfg.dialect, single, false)?,
                        Ok(ReaderMsg::Err(e)) => return Err(e),
                        Err(_) => return Err(ThinkError::ServerClosed { phase, detail: "reader thread ended".into() }),
                    }
                    None
                }
                recv(self.cut_rx) -> _ => {
                    let cut_at = self.cut.state.lock().cut_at.unwrap_or_else(Instant::now);
                    (!st.in_answer).then_some((cut_at, StopReason::Cut))
                }
                recv(deadline_rx) -> _ => {
                    deadline_rx = crossbeam_channel::never();
                    let dl = req.deadline.unwrap_or_else(Instant::now);
                    (!st.in_answer).then_some((dl, StopReason::DeadlineCut))
                }
                recv(timeout) -> _ => {
                    return Err(ThinkError::Timeout { phase, waited_ms: wait.as_millis() as u64 });
                }
            };
            let Some((mark, reason)) = cut else { continue };
            if self.cfg.think_end == ThinkEnd::LiveControl
                && !control_sent
                && !st.in_answer
                && let Some(id) = st.id.clone()
            {
                control_sent = true;
                if self.control_reasoning_end(&id).is_ok() {
                    // The server ends the thought; the answer follows in this stream.
                    out.timings.cut_latency_us = Some(us(mark.elapsed()));
                    out.ended_by = EndedBy::Server;
                    st.cut_reason = Some(reason);
                    stop_mark = Some(mark);
                    continue;
                }
            }
            drop(stream);
            out.timings.cut_latency_us = Some(us(mark.elapsed()));
            stop_mark = Some(mark);
            break ThinkEnding::Portable { reason, cut: true };
        };
        let think_done = Instant::now();
        // The thought is over: later cuts (during the answer) are no-ops.
        self.cut.state.lock().active = false;
        out.timings.ttft_ms = st.first_token.map(|t| ms(t - t0));
        out.timings.thinking_ms = ms(st.think_end_at.unwrap_or(think_done) - t0);
        out.thinking_chunks = st.chunks;
        out.thinking_tokens = st.usage.unwrap_or(st.chunks);
        out.token_source = if st.usage.is_some() {
            TokenSource::Usage
        } else {
            TokenSource::Chunks
        };
        out.server_timings = st.timings.take();
        self.record_overhead(
            t0,
            st.first_token,
            st.think_end_at.unwrap_or(think_done),
            out.server_timings.as_ref(),
        );
        if let (Some(a), Some(b)) = (st.first_token, st.last_token)
            && out.thinking_tokens >= 2
            && b > a
        {
            {
                out.tokens_per_s = Some(f64::from(out.thinking_tokens - 1) / (b - a).as_secs_f64());
                self.speed
                    .record(out.thinking_tokens, b - a, st.first_token.map(|t| t - t0));
            }
        }
        out.thinking = std::mem::take(&mut st.thinking);

        match end {
            ThinkEnding::InStream { reason, ended_by } => {
                // Single-stream: the answer was in the same stream.
                Self::note_in_stream_answer(req, &mut out);
                out.stop_reason = st.cut_reason.unwrap_or(reason);
                if st.cut_reason.is_none() {
                    out.ended_by = ended_by;
                }
                out.answer = std::mem::take(&mut st.answer);
                out.answer_tokens = st.answer_chunks;
                if let (Some(mark), Some(first)) = (stop_mark.or(st.think_end_at), st.first_answer)
                {
                    out.timings.cut_to_first_answer_token_ms =
                        Some(ms(first.saturating_duration_since(mark)));
                }
                if let Some(ta) = st.think_end_at {
                    out.timings.answer_ms = ms(st
                        .answer_last
                        .unwrap_or(think_done)
                        .saturating_duration_since(ta));
                }
            }
            ThinkEnding::Portable { reason, cut } => {
                let by = if cut { EndedBy::Client } else { EndedBy::Model };
                out.stop_reason = reason;
                out.ended_by = by;
                let mark = stop_mark.unwrap_or(think_done);
                let mut prompt2 =
                    String::with_capacity(req.prompt.len() + out.thinking.len() + 200);
                prompt2.push_str(&req.prompt);
                prompt2.push_str(&out.thinking);
                prompt2.push_str(&Template::close_thought(d, cut));
                self.answer_request(req, &prompt2, mark, &mut out, on_event)?;
            }
        }
        out.timings.total_ms = ms(t0.elapsed());
        finish(out)
    }

    /// The chat endpoint: one stream for the thought (reasoning field) and, after a
    /// natural end or the server's budget, the answer (`content`); after a cut, the
    /// answer by assistant-prefix continuation or the portable fallback.
    /// The per-request overhead a thought showed: its wait for the first token, or all of
    /// its wait when it ended before one came (prefill that outlasted the window), and the
    /// server's own prefill time where it reports one (llama.cpp `timings.prompt_ms`).
    fn record_overhead(
        &self,
        t0: Instant,
        first_token: Option<Instant>,
        think_end: Instant,
        server_timings: Option<&Value>,
    ) {
        self.speed
            .record_first_token_wait(first_token.unwrap_or(think_end) - t0);
        if let Some(p) = server_timings
            .and_then(|t| t.get("prompt_ms"))
            .and_then(Value::as_f64)
            .filter(|p| p.is_finite() && *p >= 0.0)
        {
            self.speed
                .record_server_prefill(Duration::from_secs_f64(p / 1e3));
        }
    }

    fn run_chat(
        &self,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Result<ThinkOutcome, ThinkError> {
        let t0 = Instant::now();
        let dialect = self.cfg.dialect;
        let mut out = ThinkOutcome::empty(req, self.cfg.think_end);
        out.endpoint = Endpoint::Chat;
        let parts = req.chat.as_ref().ok_or_else(|| {
            ThinkError::InvalidRequest(
                "the chat endpoint needs the system and user messages (ThinkRequest::from_template)"
                    .into(),
            )
        })?;
        let mut messages = Vec::with_capacity(3);
        if let Some(sys) = &parts.system {
            messages.push(ChatMessage {
                role: "system",
                content: sys.clone(),
            });
        }
        messages.push(ChatMessage {
            role: "user",
            content: parts.user.clone(),
        });
        let continuation = match self.cfg.chat_answer {
            ChatAnswer::Auto => dialect.continues_final_message(),
            ChatAnswer::Continue => true,
            ChatAnswer::Fallback => false,
        };
        let path = dialect.chat_path();
        let d = &req.delimiters;
        if !req.thinking {
            // Non-thinking baseline: only the answer, the answer line opened where the
            // server continues an assistant message.
            let prefixed = continuation && !req.answer_prefix.is_empty();
            if prefixed {
                messages.push(ChatMessage {
                    role: "assistant",
                    content: req.answer_prefix.clone(),
                });
                out.answer.push_str(&req.answer_prefix);
            }
            let choices = self.answer_constraint(req, prefixed, &mut out);
            let body = build_chat_body(
                dialect,
                &ChatBodySpec {
                    messages: &messages,
                    max_tokens: req.c_output,
                    stop: &req.answer_stop,
                    model: self.cfg.model.as_deref(),
                    sampling: &req.sampling,
                    thinking_budget: None,
                    continue_final: prefixed,
                    thinking: false,
                    choices: choices.as_deref(),
                },
            );
            self.answer_stream(&body, path, prefixed, t0, &mut out, on_event)?;
            out.timings.total_ms = ms(t0.elapsed());
            return finish(out);
        }

        let server_budget = self.cfg.think_end == ThinkEnd::ServerBudget;
        let field = dialect.chat_budget_field();
        let count_exact = dialect == Dialect::Vllm; // continuous usage stats
        if server_budget {
            out.budget_enforced_by = Some(BudgetEnforcement::ServerField);
            if dialect == Dialect::SgLang {
                out.budget_note = Some(
                    "SGLang honours custom_params.thinking_budget only with --enable-strict-thinking (or its Qwen3 logit processor); if it is ignored, the bridge cuts the thought"
                        .into(),
                );
            }
        } else {
            out.budget_enforced_by = Some(BudgetEnforcement::ClientCut);
            let why = match field {
                Some(f) => format!(
                    "its per-request budget field ({f}) was not asked for (think_end portable)"
                ),
                None => "the server has no per-request thinking budget".into(),
            };
            let counted = if count_exact {
                "counted from the server's continuous usage (exact)"
            } else {
                "counted from stream chunks (a server that sends several tokens per chunk makes the thought overshoot)"
            };
            out.budget_note = Some(format!(
                "chat endpoint ({dialect:?}): max_tokens bounds the thought and the answer together and {why}: the hard budget was enforced by the bridge's cut, {counted}"
            ));
        }
        let body = build_chat_body(
            dialect,
            &ChatBodySpec {
                messages: &messages,
                // Room for the whole thought and the answer in this stream.
                max_tokens: req
                    .hard_budget
                    .saturating_add(req.c_output)
                    .saturating_add(64),
                // The caller's answer stop sequences would stop the thought too: they
                // are applied by the bridge.
                stop: &[],
                model: self.cfg.model.as_deref(),
                sampling: &req.sampling,
                thinking_budget: server_budget.then_some(req.hard_budget),
                continue_final: false,
                thinking: true,
                // The thought is free: choices bind the answer only.
                choices: None,
            },
        );
        let stream = self.open(path, &body, Phase::Thinking);
        // Where the bridge cuts: at the budget, or (server budget) well past it, when the
        // server did not enforce its field.
        let cut_at = if server_budget {
            req.hard_budget.saturating_add(16)
        } else {
            req.hard_budget
        };
        let mut st = ChatState::default();
        let mut deadline_rx = match req.deadline {
            Some(dl) => crossbeam_channel::at(dl),
            None => crossbeam_channel::never(),
        };
        let mut last_msg = t0;
        let mut opened = false;
        let mut stop_mark: Option<Instant> = None;
        let end: ThinkEnding = loop {
            let wait = if opened && st.first_token.is_some() {
                self.cfg.stall_timeout
            } else {
                self.cfg.first_token_timeout
            };
            let phase = if st.first_token.is_some() {
                Phase::Thinking
            } else {
                Phase::FirstToken
            };
            let timeout = crossbeam_channel::at(last_msg + wait);
            let cut: Option<(Instant, StopReason)> = select! {
                recv(stream.rx) -> msg => {
                    let now = Instant::now();
                    last_msg = now;
                    match msg {
                        Ok(ReaderMsg::Opened) => opened = true,
                        Ok(ReaderMsg::Deltas(batch)) => {
                            let mut answered = false;
                            let mut over = false;
                            for delta in batch {
                                if st.apply(delta, now, req, on_event) {
                                    answered = true;
                                    break;
                                }
                                if !st.in_answer && st.thought_count() >= cut_at {
                                    over = true;
                                    break;
                                }
                            }
                            if answered {
                                break st.in_stream_ending(server_budget, req.hard_budget);
                            }
                            if over {
                                if server_budget {
                                    out.budget_enforced_by = Some(BudgetEnforcement::ClientCut);
                                    out.budget_note = Some(format!(
                                        "the server did not enforce {}: the bridge cut the thought at {} tokens",
                                        field.unwrap_or("its thinking budget"),
                                        st.thought_count()
                                    ));
                                }
                                stop_mark = Some(now);
                                break ThinkEnding::Portable { reason: StopReason::HardBudget, cut: true };
                            }
                        }
                        Ok(ReaderMsg::Done) => break st.stream_end(server_budget, req.hard_budget),
                        Ok(ReaderMsg::Eof) => {
                            if dialect.ends_with_done() {
                                return Err(ThinkError::NoDone { phase: Phase::Thinking });
                            }
                            break st.stream_end(server_budget, req.hard_budget);
                        }
                        Ok(ReaderMsg::Err(e)) => return Err(e),
                        Err(_) => return Err(ThinkError::ServerClosed { phase, detail: "reader thread ended".into() }),
                    }
                    None
                }
                recv(self.cut_rx) -> _ => {
                    let cut_at = self.cut.state.lock().cut_at.unwrap_or_else(Instant::now);
                    (!st.in_answer).then_some((cut_at, StopReason::Cut))
                }
                recv(deadline_rx) -> _ => {
                    deadline_rx = crossbeam_channel::never();
                    let dl = req.deadline.unwrap_or_else(Instant::now);
                    (!st.in_answer).then_some((dl, StopReason::DeadlineCut))
                }
                recv(timeout) -> _ => {
                    return Err(ThinkError::Timeout { phase, waited_ms: wait.as_millis() as u64 });
                }
            };
            let Some((mark, reason)) = cut else { continue };
            out.timings.cut_latency_us = Some(us(mark.elapsed()));
            stop_mark = Some(mark);
            break ThinkEnding::Portable { reason, cut: true };
        };
        drop(stream);
        let think_done = Instant::now();
        self.cut.state.lock().active = false;
        out.timings.ttft_ms = st.first_token.map(|t| ms(t - t0));
        out.timings.thinking_ms = ms(st.think_end_at.unwrap_or(think_done) - t0);
        out.thinking_chunks = st.chunks;
        (out.thinking_tokens, out.token_source) = if let Some(r) = st.reasoning_tokens {
            (r, TokenSource::UsageReasoning)
        } else if let Some(u) = st.usage_thought {
            (u, TokenSource::UsageCompletion)
        } else {
            (st.chunks, TokenSource::Chunks)
        };
        out.server_timings = st.timings.take();
        self.record_overhead(
            t0,
            st.first_token,
            st.think_end_at.unwrap_or(think_done),
            out.server_timings.as_ref(),
        );
        if let (Some(a), Some(b)) = (st.first_token, st.last_token)
            && out.thinking_tokens >= 2
            && b > a
        {
            out.tokens_per_s = Some(f64::from(out.thinking_tokens - 1) / (b - a).as_secs_f64());
            self.speed
                .record(out.thinking_tokens, b - a, st.first_token.map(|t| t - t0));
        }
        out.thinking = std::mem::take(&mut st.thinking);
        match end {
            ThinkEnding::InStream { reason, ended_by } => {
                Self::note_in_stream_answer(req, &mut out);
                out.stop_reason = reason;
                out.ended_by = ended_by;
                out.answer = std::mem::take(&mut st.answer);
                out.answer_tokens = st.answer_chunks;
                if let (Some(mark), Some(first)) = (st.think_end_at, st.first_answer) {
                    out.timings.cut_to_first_answer_token_ms =
                        Some(ms(first.saturating_duration_since(mark)));
                }
                if let Some(ta) = st.think_end_at {
                    out.timings.answer_ms = ms(st
                        .answer_last
                        .unwrap_or(think_done)
                        .saturating_duration_since(ta));
                }
            }
            ThinkEnding::Portable { reason, cut } => {
                out.stop_reason = reason;
                out.ended_by = if cut { EndedBy::Client } else { EndedBy::Model };
                if reason == StopReason::HardBudget && stop_mark.is_none() {
                    // The server's max_tokens ended the stream inside the thought.
                    out.ended_by = EndedBy::Server;
                }
                let mark = stop_mark.unwrap_or(think_done);
                let close = Template::close_thought(d, cut);
                let body = if continuation {
                    let mut content = String::with_capacity(out.thinking.len() + 200);
                    content.push_str(&d.think_start);
                    content.push('\n');
                    content.push_str(&out.thinking);
                    content.push_str(&close);
                    content.push_str(&req.answer_prefix);
                    messages.push(ChatMessage {
                        role: "assistant",
                        content,
                    });
                    out.answer.push_str(&req.answer_prefix);
                    out.chat_answer = Some(ChatAnswer::Continue);
                    let choices = self.answer_constraint(req, true, &mut out);
                    build_chat_body(
                        dialect,
                        &ChatBodySpec {
                            messages: &messages,
                            max_tokens: req.c_output,
                            stop: &req.answer_stop,
                            model: self.cfg.model.as_deref(),
                            sampling: &req.sampling,
                            thinking_budget: None,
                            continue_final: true,
                            thinking: true,
                            choices: choices.as_deref(),
                        },
                    )
                } else {
                    let user = messages.last_mut().expect("the user message");
                    user.content = fallback_user_message(&parts.user, &out.thinking, &close, req);
                    out.chat_answer = Some(ChatAnswer::Fallback);
                    // A fresh answer turn: the model writes the answer prefix itself.
                    let choices = self.answer_constraint(req, false, &mut out);
                    build_chat_body(
                        dialect,
                        &ChatBodySpec {
                            messages: &messages,
                            max_tokens: req.c_output,
                            stop: &req.answer_stop,
                            model: self.cfg.model.as_deref(),
                            sampling: &req.sampling,
                            thinking_budget: None,
                            continue_final: false,
                            thinking: false,
                            choices: choices.as_deref(),
                        },
                    )
                };
                self.answer_stream(&body, path, continuation, mark, &mut out, on_event)?;
            }
        }
        out.timings.total_ms = ms(t0.elapsed());
        finish(out)
    }

    /// The portable answer phase: one streamed request with `max_tokens = c_output`.
    fn answer_request(
        &self,
        req: &ThinkRequest,
        prompt: &str,
        mark: Instant,
        out: &mut ThinkOutcome,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Result<(), ThinkError> {
        let with_prefix;
        let prompt = if req.answer_prefix.is_empty() {
            prompt
        } else {
            with_prefix = format!("{prompt}{}", req.answer_prefix);
            out.answer.push_str(&req.answer_prefix);
            &with_prefix
        };
        let choices = self.answer_constraint(req, true, out);
        let spec = BodySpec {
            prompt,
            max_tokens: req.c_output,
            stop: &req.answer_stop,
            model: self.cfg.model.as_deref(),
            sampling: &req.sampling,
            server_budget: None,
            live_control: false,
            choices: choices.as_deref(),
        };
        let body = build_body(self.cfg.dialect, &spec);
        self.answer_stream(
            &body,
            self.cfg.dialect.completions_path(),
            false,
            mark,
            out,
            on_event,
        )
    }

    /// The exact answer texts an answer request is constrained to for `req`'s choices
    /// (`prefix_in_prompt`: the request's prompt already ends with the answer prefix), and
    /// the record of it in `out`; `None` without choices or without a dialect field.
    fn answer_constraint(
        &self,
        req: &ThinkRequest,
        prefix_in_prompt: bool,
        out: &mut ThinkOutcome,
    ) -> Option<Vec<String>> {
        if req.answer_choices.is_empty() {
            return None;
        }
        match self.cfg.dialect.constraint_field() {
            Some(field) => {
                out.answer_constraint = Some(field);
                out.answer_constraint_note = None;
                Some(answer_texts(
                    &req.answer_choices,
                    &req.answer_prefix,
                    prefix_in_prompt,
                ))
            }
            None => {
                out.answer_constraint_note = Some(format!(
                    "dialect {:?} has no field for answer choices: the answer was not constrained",
                    self.cfg.dialect
                ));
                None
            }
        }
    }

    /// The answer came in the thinking stream, which carries no constraint (it would bind
    /// the thought too).
    fn note_in_stream_answer(req: &ThinkRequest, out: &mut ThinkOutcome) {
        if !req.answer_choices.is_empty() {
            out.answer_constraint = None;
            out.answer_constraint_note = Some(
                "the answer came in the thinking stream (the thought ended in it, or the server ended it): not constrained"
                    .into(),
            );
        }
    }

    /// Streams an answer request's `body` to `path`: the answer text goes into
    /// `out.answer`. `reasoning_is_answer`: a chat server's reasoning field is answer text
    /// too (a continuation after the closed thought, which a reasoning parser that does
    /// not see the prompt's end delimiter may still label as reasoning); otherwise it is
    /// dropped.
    fn answer_stream(
        &self,
        body: &Value,
        path: &str,
        reasoning_is_answer: bool,
        mark: Instant,
        out: &mut ThinkOutcome,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Result<(), ThinkError> {
        let start = Instant::now();
        let stream = self.open(path, body, Phase::Answer);
        let mut first: Option<Instant> = None;
        let mut last = start;
        let mut chunks = 0u32;
        let mut usage: Option<u32> = None;
        loop {
            let wait = if first.is_some() {
                self.cfg.stall_timeout
            } else {
                self.cfg.first_token_timeout
            };
            let msg = match stream.rx.recv_deadline(last + wait) {
                Ok(m) => m,
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                    return Err(ThinkError::Timeout {
                        phase: Phase::Answer,
                        waited_ms: wait.as_millis() as u64,
                    });
                }
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => {
                    return Err(ThinkError::ServerClosed {
                        phase: Phase::Answer,
                        detail: "reader thread ended".into(),
                    });
                }
            };
            let now = Instant::now();
            last = now;
            match msg {
                ReaderMsg::Opened => {}
                ReaderMsg::Deltas(batch) => {
                    let mut fin = false;
                    for delta in batch {
                        let reasoning = if reasoning_is_answer {
                            delta.reasoning.as_str()
                        } else {
                            ""
                        };
                        for text in [reasoning, delta.text.as_str()] {
                            if text.is_empty() {
                                continue;
                            }
                            chunks += 1;
                            if first.is_none() {
                                first = Some(now);
                            }
                            out.answer.push_str(text);
                            on_event(&ThinkEvent {
                                kind: EventKind::Answer,
                                text,
                                tokens: chunks,
                                at: now,
                            });
                        }
                        if let Some(c) = delta.completion_tokens {
                            usage = Some(c);
                        }
                        if delta.timings.is_some() {
                            out.server_timings = delta.timings;
                        }
                        if delta.native_final {
                            fin = true;
                        }
                    }
                    if fin {
                        break;
                    }
                }
                ReaderMsg::Done => break,
                ReaderMsg::Eof => {
                    if self.cfg.dialect.ends_with_done() {
                        return Err(ThinkError::NoDone {
                            phase: Phase::Answer,
                        });
                    }
                    break;
                }
                ReaderMsg::Err(e) => return Err(e),
            }
        }
        drop(stream);
        out.answer_tokens = usage.unwrap_or(chunks);
        out.timings.answer_ms = ms(last - start);
        if let Some(f) = first {
            // The answer request's own wait for its first token is per-request overhead too.
            self.speed.record_first_token_wait(f - start);
            if out.stop_reason != StopReason::NoThinking {
                out.timings.cut_to_first_answer_token_ms =
                    Some(ms(f.saturating_duration_since(mark)));
            } else {
                out.timings.ttft_ms = Some(ms(f - start));
            }
        }
        Ok(())
    }

    /// llama.cpp live control: `POST /v1/chat/completions/control {id, action}`.
    fn control_reasoning_end(&self, id: &str) -> Result<(), ThinkError> {
        let url = format!("{}/v1/chat/completions/control", self.cfg.base_url);
        let body = serde_json::json!({"id": id, "action": "reasoning_end"}).to_string();
        let mut r = self
            .agent
            .post(&url)
            .header("Content-Type", "application/json");
        if let Some(k) = &self.key {
            r = r.header("Authorization", format!("Bearer {}", k.0));
        }
        let resp = r
            .send(body.as_bytes())
            .map_err(|e| map_ureq(e, &url, Phase::Control, 1))?;
        let status = resp.status().as_u16();
        let text = resp
            .into_body()
            .with_config()
            .limit(64 * 1024)
            .read_to_string()
            .unwrap_or_default();
        let ok = (200..300).contains(&status)
            && serde_json::from_str::<Value>(&text)
                .ok()
                .and_then(|v| v["success"].as_bool())
                == Some(true);
        if ok {
            Ok(())
        } else {
            Err(ThinkError::Http {
                status,
                phase: Phase::Control,
                body: excerpt(&text, 300),
            })
        }
    }

    fn open(&self, path: &str, body: &Value, phase: Phase) -> Stream {
        let url = format!("{}{path}", self.cfg.base_url);
        let bytes = serde_json::to_vec(body).unwrap_or_default();
        let (tx, rx) = bounded(self.cfg.channel_capacity.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let job = ReaderJob {
            agent: self.agent.clone(),
            url,
            body: bytes,
            auth: self.key.as_ref().map(|k| format!("Bearer {}", k.0)),
            dialect: self.cfg.dialect,
            phase,
            tx,
            stop: stop.clone(),
            retries: self.cfg.connect_retries,
            backoff: self.cfg.retry_backoff,
        };
        let spawned = std::thread::Builder::new()
            .name("pace-bridge-reader".into())
            .spawn(move || job.run());
        if let Err(e) = spawned {
            let (tx, rx) = bounded(1);
            let _ = tx.send(ReaderMsg::Err(ThinkError::ServerClosed {
                phase,
                detail: format!("cannot spawn reader thread: {e}"),
            }));
            return Stream { rx, stop };
        }
        Stream { rx, stop }
    }
}

fn finish(out: ThinkOutcome) -> Result<ThinkOutcome, ThinkError> {
    if out.answer.trim().is_empty() {
        return Err(ThinkError::EmptyAnswer);
    }
    Ok(out)
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

enum ThinkEnding {
    /// The thinking request ended (or was cut) without the answer: ask for it (portable).
    /// `cut`: whether the early-stopping sentence is needed.
    Portable { reason: StopReason, cut: bool },
    /// Single-stream: the thought and the answer came in one stream.
    InStream {
        reason: StopReason,
        ended_by: EndedBy,
    },
}

#[derive(Default)]
struct ThinkState {
    thinking: String,
    answer: String,
    chunks: u32,
    answer_chunks: u32,
    usage: Option<u32>,
    first_token: Option<Instant>,
    last_token: Option<Instant>,
    first_answer: Option<Instant>,
    answer_last: Option<Instant>,
    think_end_at: Option<Instant>,
    in_answer: bool,
    id: Option<String>,
    timings: Option<Value>,
    last_finish: Option<Finish>,
    cut_reason: Option<StopReason>,
    ending: Option<ThinkEnding>,
}

impl ThinkState {
    /// Applies one chunk of the thinking stream. Sets `self.ending` when the phase is
    /// over (single-stream answer complete). Returns `Some(())` to stop the batch.
    fn apply(
        &mut self,
        delta: Delta,
        now: Instant,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Option<()> {
        if self.id.is_none() {
            self.id = delta.id;
        }
        if delta.timings.is_some() {
            self.timings = delta.timings;
        }
        if delta.finish.is_some() {
            self.last_finish = delta.finish;
        }
        if !self.in_answer
            && let Some(c) = delta.completion_tokens
        {
            self.usage = Some(c);
        }
        if delta.text.is_empty() {
            return None;
        }
        if self.first_token.is_none() {
            self.first_token = Some(now);
        }
        if !self.in_answer {
            self.chunks += 1;
            self.last_token = Some(now);
            let start = self.thinking.len();
            self.thinking.push_str(&delta.text);
            // Search from a little before the new text: the delimiter may span chunks.
            let from = start.saturating_sub(req.delimiters.think_end.len());
            let from = (0..=from)
                .rev()
                .find(|&i| self.thinking.is_char_boundary(i))
                .unwrap_or(0);
            if let Some(pos) = self.thinking[from..].find(&req.delimiters.think_end) {
                let pos = from + pos;
                let after = self.thinking[pos + req.delimiters.think_end.len()..].to_string();
                self.thinking.truncate(pos);
                self.in_answer = true;
                self.think_end_at = Some(now);
                on_event(&ThinkEvent {
                    kind: EventKind::Thinking,
                    text: &delta.text,
                    tokens: self.chunks,
                    at: now,
                });
                let after = after.trim_start_matches(['\n', ' ']);
                if !after.is_empty() {
                    return self.answer_text(after, now, req, on_event);
                }
                return None;
            }
            on_event(&ThinkEvent {
                kind: EventKind::Thinking,
                text: &delta.text,
                tokens: self.chunks,
                at: now,
            });
            None
        } else {
            let text = if self.answer.is_empty() {
                delta.text.trim_start_matches(['\n', ' '])
            } else {
                &delta.text
            };
            if text.is_empty() {
                return None;
            }
            let text = text.to_string();
            self.answer_text(&text, now, req, on_event)
        }
    }

    fn answer_text(
        &mut self,
        text: &str,
        now: Instant,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> Option<()> {
        if self.first_answer.is_none() {
            self.first_answer = Some(now);
        }
        self.answer_last = Some(now);
        self.answer_chunks += 1;
        self.answer.push_str(text);
        on_event(&ThinkEvent {
            kind: EventKind::Answer,
            text,
            tokens: self.answer_chunks,
            at: now,
        });
        let mut done = self.answer_chunks >= req.c_output;
        for s in &req.answer_stop {
            if let Some(p) = self.answer.find(s.as_str()) {
                self.answer.truncate(p);
                done = true;
            }
        }
        if done {
            self.ending = Some(self.in_stream_ending(req));
            return Some(());
        }
        None
    }

    fn in_stream_ending(&self, req: &ThinkRequest) -> ThinkEnding {
        if self.chunks >= req.hard_budget || self.usage.is_some_and(|u| u >= req.hard_budget) {
            ThinkEnding::InStream {
                reason: StopReason::HardBudget,
                ended_by: EndedBy::Server,
            }
        } else {
            ThinkEnding::InStream {
                reason: StopReason::Natural,
                ended_by: EndedBy::Model,
            }
        }
    }

    /// The thinking stream ended (`[DONE]` / EOF).
    fn stream_end(
        &mut self,
        dialect: Dialect,
        single: bool,
        done: bool,
    ) -> Result<ThinkEnding, ThinkError> {
        if !done && dialect.ends_with_done() {
            return Err(ThinkError::NoDone {
                phase: Phase::Thinking,
            });
        }
        if self.think_end_at.is_none() {
            self.think_end_at = self.last_token;
        }
        if single {
            if self.in_answer {
                return Ok(ThinkEnding::InStream {
                    reason: StopReason::Natural,
                    ended_by: EndedBy::Model,
                });
            }
            // The stream ended inside the thought: fall back to the portable answer.
            return Ok(match self.last_finish {
                Some(Finish::Length) => ThinkEnding::Portable {
                    reason: StopReason::HardBudget,
                    cut: true,
                },
                Some(Finish::Stop) => ThinkEnding::Portable {
                    reason: StopReason::Natural,
                    cut: false,
                },
                _ => ThinkEnding::Portable {
                    reason: StopReason::ServerEnd,
                    cut: true,
                },
            });
        }
        Ok(match self.last_finish {
            Some(Finish::Length) => ThinkEnding::Portable {
                reason: StopReason::HardBudget,
                cut: true,
            },
            Some(Finish::Stop) => ThinkEnding::Portable {
                reason: StopReason::Natural,
                cut: false,
            },
            Some(Finish::Other) => ThinkEnding::Portable {
                reason: StopReason::ServerEnd,
                cut: true,
            },
            // No finish reason at all (e.g. a server that only sends [DONE]): judge by count.
            None => ThinkEnding::Portable {
                reason: StopReason::Natural,
                cut: false,
            },
        })
    }
}

/// The portable fallback's user message: the original one, the partial thought in the
/// thinking delimiters, and the request for the action only.
fn fallback_user_message(user: &str, thought: &str, close: &str, req: &ThinkRequest) -> String {
    let d = &req.delimiters;
    let mut s = String::with_capacity(user.len() + thought.len() + 300);
    s.push_str(user.trim_end());
    s.push_str("\n\n");
    s.push_str(&d.think_start);
    s.push('\n');
    s.push_str(thought);
    s.push_str(close);
    s.push_str("(Between the thinking delimiters above is your thinking so far.) Do not think any further: give only the final answer now");
    if req.answer_prefix.is_empty() {
        s.push('.');
    } else {
        s.push_str(&format!(
            ", one line starting with `{}`.",
            req.answer_prefix.trim()
        ));
    }
    s
}

/// The chat endpoint's thinking stream, as it arrives.
#[derive(Default)]
struct ChatState {
    thinking: String,
    answer: String,
    /// Chunks with reasoning text.
    chunks: u32,
    answer_chunks: u32,
    /// `usage.completion_tokens` of the last chunk still in the thought.
    usage_thought: Option<u32>,
    /// The usage's reasoning tokens.
    reasoning_tokens: Option<u32>,
    first_token: Option<Instant>,
    last_token: Option<Instant>,
    first_answer: Option<Instant>,
    answer_last: Option<Instant>,
    think_end_at: Option<Instant>,
    in_answer: bool,
    last_finish: Option<Finish>,
    timings: Option<Value>,
}

impl ChatState {
    /// Thinking tokens so far: the server's count where it reports one during the
    /// thought, else the chunks.
    fn thought_count(&self) -> u32 {
        self.usage_thought.unwrap_or(self.chunks)
    }

    /// Applies one chunk; `true` when the answer is complete (`c_output` chunks or a
    /// stop sequence).
    fn apply(
        &mut self,
        d: Delta,
        now: Instant,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> bool {
        if d.timings.is_some() {
            self.timings = d.timings;
        }
        if d.finish.is_some() {
            self.last_finish = d.finish;
        }
        if let Some(r) = d.reasoning_tokens {
            self.reasoning_tokens = Some(r);
        }
        if let Some(c) = d.completion_tokens
            && !self.in_answer
            && d.text.is_empty()
        {
            self.usage_thought = Some(c);
        }
        if !d.reasoning.is_empty() {
            self.first_token.get_or_insert(now);
            if self.in_answer {
                if self.answer_text(&d.reasoning, now, req, on_event) {
                    return true;
                }
            } else {
                self.chunks += 1;
                self.last_token = Some(now);
                self.thinking.push_str(&d.reasoning);
                on_event(&ThinkEvent {
                    kind: EventKind::Thinking,
                    text: &d.reasoning,
                    tokens: self.chunks,
                    at: now,
                });
            }
        }
        if d.text.is_empty() {
            return false;
        }
        self.first_token.get_or_insert(now);
        if !self.in_answer {
            // The first content: the thought is over.
            self.in_answer = true;
            self.think_end_at = Some(now);
        }
        let text = if self.answer.is_empty() {
            d.text.trim_start_matches(['\n', ' '])
        } else {
            &d.text
        };
        if text.is_empty() {
            return false;
        }
        let text = text.to_string();
        self.answer_text(&text, now, req, on_event)
    }

    fn answer_text(
        &mut self,
        text: &str,
        now: Instant,
        req: &ThinkRequest,
        on_event: &mut dyn FnMut(&ThinkEvent<'_>),
    ) -> bool {
        self.first_answer.get_or_insert(now);
        self.answer_last = Some(now);
        self.answer_chunks += 1;
        self.answer.push_str(text);
        on_event(&ThinkEvent {
            kind: EventKind::Answer,
            text,
            tokens: self.answer_chunks,
            at: now,
        });
        let mut done = self.answer_chunks >= req.c_output;
        for s in &req.answer_stop {
            if let Some(p) = self.answer.find(s.as_str()) {
                self.answer.truncate(p);
                done = true;
            }
        }
        done
    }

    /// The answer came in the thinking stream: who ended the thought.
    fn in_stream_ending(&self, server_budget: bool, hard: u32) -> ThinkEnding {
        if server_budget && self.thought_count().max(self.reasoning_tokens.unwrap_or(0)) >= hard {
            ThinkEnding::InStream {
                reason: StopReason::HardBudget,
                ended_by: EndedBy::Server,
            }
        } else {
            ThinkEnding::InStream {
                reason: StopReason::Natural,
                ended_by: EndedBy::Model,
            }
        }
    }

    /// The thinking stream ended (`[DONE]`).
    fn stream_end(&mut self, server_budget: bool, hard: u32) -> ThinkEnding {
        if self.think_end_at.is_none() {
            self.think_end_at = self.last_token;
        }
        if self.in_answer {
            return self.in_stream_ending(server_budget, hard);
        }
        // The stream ended inside the thought: ask for the answer.
        match self.last_finish {
            Some(Finish::Length) => ThinkEnding::Portable {
                reason: StopReason::HardBudget,
                cut: true,
            },
            Some(Finish::Stop) | None => ThinkEnding::Portable {
                reason: StopReason::Natural,
                cut: false,
            },
            Some(Finish::Other) => ThinkEnding::Portable {
                reason: StopReason::ServerEnd,
                cut: true,
            },
        }
    }
}

struct ReaderJob {
    agent: ureq::Agent,
    url: String,
    body: Vec<u8>,
    auth: Option<String>,
    dialect: Dialect,
    phase: Phase,
    tx: Sender<ReaderMsg>,
    stop: Arc<AtomicBool>,
    retries: u32,
    backoff: Duration,
}

impl ReaderJob {
    fn run(self) {
        let mut attempt = 0u32;
        let mut stale_retried = false;
        let resp = loop {
            attempt += 1;
            let mut r = self
                .agent
                .post(&self.url)
                .header("Content-Type", "application/json")
                .header("Accept", "text/event-stream");
            if let Some(a) = &self.auth {
                r = r.header("Authorization", a.as_str());
            }
            match r.send(&self.body[..]) {
                Ok(resp) => break resp,
                Err(e) => {
                    // A pooled keep-alive connection the server closed meanwhile fails
                    // before any response: a connect-class error, retried once at once on
                    // a fresh connection.
                    if attempt == 1 && is_stale_connection(&e) && !self.stop.load(Ordering::Acquire)
                    {
                        stale_retried = true;
                        continue;
                    }
                    let retry = is_connect_error(&e)
                        && attempt <= self.retries + u32::from(stale_retried)
                        && !self.stop.load(Ordering::Acquire);
                    if retry {
                        std::thread::sleep(self.backoff * 2u32.saturating_pow(attempt - 1));
                        continue;
                    }
                    let _ = self
                        .tx
                        .send(ReaderMsg::Err(map_ureq(e, &self.url, self.phase, attempt)));
                    return;
                }
            }
        };
        let status = resp.status().as_u16();
        if !(200..300).contains(&status) {
            let text = resp
                .into_body()
                .with_config()
                .limit(4096)
                .read_to_string()
                .unwrap_or_default();
            let err = if status == 400 {
                ThinkError::BadRequest {
                    phase: self.phase,
                    error: ApiError::from_text(&text),
                }
            } else {
                ThinkError::Http {
                    status,
                    phase: self.phase,
                    body: excerpt(&text, 300),
                }
            };
            let _ = self.tx.send(ReaderMsg::Err(err));
            return;
        }
        if self.tx.send(ReaderMsg::Opened).is_err() {
            return;
        }
        let mut reader = resp.into_body().into_reader();
        let mut parser = SseParser::new();
        let mut buf = vec![0u8; 16 * 1024];
        let mut done = false;
        loop {
            if self.stop.load(Ordering::Acquire) {
                return; // drops the body: the connection closes
            }
            if done {
                // Drain the rest (end of chunked encoding) so the connection can be reused.
                match reader.read(&mut buf) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => continue,
                }
            }
            let n = match reader.read(&mut buf) {
                Ok(n) => n,
                Err(e) => {
                    if self.stop.load(Ordering::Acquire) {
                        return;
                    }
                    let err = if e.kind() == std::io::ErrorKind::TimedOut {
                        ThinkError::Timeout {
                            phase: self.phase,
                            waited_ms: 0,
                        }
                    } else {
                        ThinkError::ServerClosed {
                            phase: self.phase,
                            detail: e.to_string(),
                        }
                    };
                    let _ = self.tx.send(ReaderMsg::Err(err));
                    return;
                }
            };
            let mut batch = Vec::new();
            let mut bad: Option<ThinkError> = None;
            let mut final_native = false;
            let dialect = self.dialect;
            let phase = self.phase;
            let mut sink = |item: SseItem<'_>| {
                if bad.is_some() || done {
                    return;
                }
                match item {
                    SseItem::Done => done = true,
                    SseItem::Data(data) => match decode_chunk(dialect, data) {
                        Ok(d) => {
                            final_native |= d.native_final;
                            batch.push(d);
                        }
                        Err(ChunkError::Server(error)) => {
                            bad = Some(ThinkError::ServerError {
                                phase,
                                form: StreamErrorForm::DataEvent,
                                error,
                            });
                        }
                        Err(ChunkError::Malformed(reason)) => {
                            bad = Some(ThinkError::MalformedSse {
                                phase,
                                line: 0, // the parser's line count, below
                                excerpt: excerpt(data, 120),
                                reason,
                            });
                        }
                    },
                    SseItem::Error(value) => {
                        bad = Some(ThinkError::ServerError {
                            phase,
                            form: StreamErrorForm::LegacyErrorLine,
                            error: ApiError::from_text(value),
                        });
                    }
                }
            };
            let r = if n == 0 {
                parser.finish(&mut sink).map(|_| ())
            } else {
                parser.feed(&buf[..n], &mut sink)
            };
            if let Err(e) = r {
                let _ = self.tx.send(ReaderMsg::Err(ThinkError::MalformedSse {
                    phase: self.phase,
                    line: e.line,
                    excerpt: e.excerpt,
                    reason: e.reason.into(),
                }));
                return;
            }
            if !batch.is_empty() && self.tx.send(ReaderMsg::Deltas(batch)).is_err() {
                return;
            }
            if let Some(mut err) = bad {
                if let ThinkError::MalformedSse { line, .. } = &mut err {
                    *line = parser.lines();
                }
                let _ = self.tx.send(ReaderMsg::Err(err));
                return;
            }
            if done || final_native {
                if self.tx.send(ReaderMsg::Done).is_err() {
                    return;
                }
                done = true;
                continue;
            }
            if n == 0 {
                // A response without a single event whose lines were all ignored is not
                // an event stream at all (an HTML error page, a JSON body).
                let msg = match parser.first_ignored() {
                    Some(first) if parser.items() == 0 => {
                        ReaderMsg::Err(ThinkError::MalformedSse {
                            phase: self.phase,
                            line: first.line,
                            excerpt: first.excerpt.clone(),
                            reason: format!(
                                "no SSE event in the response ({} line(s) with no SSE field)",
                                parser.ignored_lines()
                            ),
                        })
                    }
                    _ => ReaderMsg::Eof,
                };
                let _ = self.tx.send(msg);
                return;
            }
        }
    }
}

fn is_stale_connection(e: &ureq::Error) -> bool {
    matches!(e, ureq::Error::Io(io) if matches!(
        io.kind(),
        std::io::ErrorKind::UnexpectedEof | std::io::ErrorKind::BrokenPipe | std::io::ErrorKind::ConnectionReset
    ))
}

fn is_connect_error(e: &ureq::Error) -> bool {
    match e {
        ureq::Error::ConnectionFailed => true,
        ureq::Error::Io(io) => matches!(
            io.kind(),
            std::io::ErrorKind::ConnectionRefused
                | std::io::ErrorKind::ConnectionReset
                | std::io::ErrorKind::ConnectionAborted
        ),
        ureq::Error::Timeout(t) => matches!(t, ureq::Timeout::Connect),
        _ => false,
    }
}

fn map_ureq(e: ureq::Error, url: &str, phase: Phase, attempts: u32) -> ThinkError {
    match e {
        ureq::Error::HostNotFound => ThinkError::Dns {
            url: url.to_string(),
        },
        ureq::Error::Timeout(t) => ThinkError::Timeout {
            phase: match t {
                ureq::Timeout::Connect | ureq::Timeout::Resolve => Phase::Connect,
                _ => phase,
            },
            waited_ms: 0,
        },
        ref err if is_connect_error(err) => ThinkError::Connect {
            url: url.to_string(),
            phase,
            attempts,
            detail: err.to_string(),
        },
        ureq::Error::BadUri(u) => ThinkError::InvalidRequest(format!("bad URL {u}")),
        other => ThinkError::ServerClosed {
            phase,
            detail: other.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn send<T: Send>() {}
    fn send_sync_clone<T: Send + Sync + Clone>() {}

    #[test]
    fn thread_contracts() {
        send::<Session>();
        send_sync_clone::<Cutter>();
        send_sync_clone::<SpeedEstimator>();
    }

    #[test]
    fn config_errors_are_typed() {
        assert!(matches!(
            Session::new(ServerConfig::new("127.0.0.1:80", Dialect::Vllm)),
            Err(ThinkError::InvalidRequest(_))
        ));
        let mut cfg = ServerConfig::new("http://127.0.0.1:9", Dialect::OpenAi);
        cfg.think_end = ThinkEnd::ServerBudget;
        assert!(matches!(
            Session::new(cfg),
            Err(ThinkError::InvalidRequest(_))
        ));
        let mut s =
            Session::new(ServerConfig::new("http://127.0.0.1:9", Dialect::Vllm)).expect("session");
        let mut r = ThinkRequest::new("p", 0);
        assert!(matches!(s.think(&r), Err(ThinkError::InvalidRequest(_))));
        r.hard_budget = 5;
        r.c_output = 0;
        assert!(matches!(s.think(&r), Err(ThinkError::InvalidRequest(_))));
        assert!(!s.cutter().is_thinking());
    }
}
