//! The synthetic reasoning server: a loopback HTTP server that speaks the OpenAI
//! completions SSE protocol (vLLM flavour: `max_tokens` default 16, `stream_options` with
//! `include_usage` / `continuous_usage_stats`, `thinking_token_budget`) and simulates a
//! reasoning model. See `llm-bridge/SYNTHETIC.md` for the model and its calibration.
//!
//! Endpoints: `POST /v1/completions` and `POST /v1/chat/completions` (streamed or not;
//! chat: the thought in a reasoning field, usage with reasoning tokens,
//! `continue_final_message`, batched chunks), `GET /v1/models`, `GET /health`.
//!
//! How a prompt is read: the text before the last thinking-start delimiter (`<think>`) is
//! the *user part* (handed to the [`Oracle`]); the text after it is what the model already
//! thought. If that contains the end delimiter, the request is an *answer request* (the
//! portable method's second request) and the thinking tokens it carries decide the
//! answer's correctness; otherwise the request continues the thought. A prompt without
//! `<think>` is answered at once, as by a model that did not think. A user part with the
//! plan marker ([`crate::oracle::PLAN_MARKER`]) is an open-loop plan request: the answer
//! is the oracle's whole plan, one action per line after `Plan:`, each action corrupted
//! by the same error model as a single answer.

mod http;
pub(crate) mod model;
pub mod profile;
mod virtual_model;

pub use model::{RuledThinking, SuccessCurve, ThinkingRule};
pub use profile::{ModelParams, Profile};
pub use virtual_model::{VirtualModel, VirtualThought, VirtualTimeline};

use crate::error::{ApiError, ErrorCode, ServeError};
use crate::oracle::{
    Oracle, OracleReply, PLAN_PREFIX, THOUGHT_PREFIX, is_plan_request, valid_actions_block,
};
use crate::template::Delimiters;
use http::Out;
use model::{Choice, count_think_tokens, fnv, plan_step, think_token};
use parking_lot::Mutex;
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::VecDeque;
use std::io::Write;
use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use crate::oracle::{parse_action, valid_actions_block as prompt_valid_actions};

/// Faults to inject into every completions request (tests).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// After this many tokens, stall for the given time (then continue).
    pub stall: Option<(u32, Duration)>,
    /// After this many tokens, send a malformed event (`data: {oops`).
    pub malformed_after: Option<u32>,
    /// Answer every request with this HTTP status (e.g. 500, 429).
    pub http_status: Option<u16>,
    /// After this many tokens, end the stream cleanly but without `[DONE]`.
    pub end_without_done_after: Option<u32>,
    /// After this many tokens, drop the connection abruptly (mid chunked encoding).
    pub drop_after: Option<u32>,
    /// Extra delay before the first token.
    pub slow_first_token: Option<Duration>,
}

/// The field a chat stream carries the thought in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReasoningField {
    /// `delta.reasoning` (vLLM since late 2025).
    #[default]
    Reasoning,
    /// `delta.reasoning_content` (SGLang, llama.cpp, older vLLM).
    ReasoningContent,
}

impl ReasoningField {
    fn name(self) -> &'static str {
        match self {
            Self::Reasoning => "reasoning",
            Self::ReasoningContent => "reasoning_content",
        }
    }
}

/// Parameters of the synthetic model and server.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticConfig {
    /// Listen address; port 0 picks a free port.
    pub addr: String,
    /// Seed of every draw.
    pub seed: u64,
    /// Decode rate (tokens/s); 0 or infinite: as fast as possible.
    pub tokens_per_s: f64,
    /// Fixed part of the time to first token.
    pub ttft_base: Duration,
    /// Prefill rate for prompt tokens not in the prefix cache (tokens/s).
    pub prefill_tokens_per_s: f64,
    /// Median of the wanted thinking length (lognormal), tokens.
    pub think_median_tokens: f64,
    /// Log-standard deviation of the wanted thinking length.
    pub think_sigma: f64,
    /// Upper clamp of any thinking length.
    pub think_max_tokens: f64,
    /// Soft-budget compliance c in [0, 1]: length = B^c * wanted^(1-c) * noise.
    pub soft_compliance: f64,
    /// Log-standard deviation of the compliance noise.
    pub soft_noise_sigma: f64,
    /// Probability of the right answer with no thinking.
    pub p_floor: f64,
    /// Probability of the right answer with unlimited thinking.
    pub p_ceil: f64,
    /// Thinking tokens for (1 - 1/e) of the way from `p_floor` to `p_ceil` (in a state
    /// of median hardness).
    pub tau_tokens: f64,
    /// Log-standard deviation of a state's own tau around `tau_tokens` (0: every state
    /// is as hard as any other). See [`SuccessCurve`].
    pub difficulty_sigma: f64,
    /// Scale of the decline of p(t) with long thoughts, tokens (`None`: no decline).
    pub overthink_tokens: Option<f64>,
    /// Probability of the right answer of a request that does not think at all (a
    /// non-thinking mode, as Qwen3's; `None`: `p_floor`, as after 0 thinking tokens).
    pub p_direct: Option<f64>,
    /// Median length of a visible thought (lognormal with `think_sigma`), tokens: what a
    /// request whose answer opens with `Thought:` (ReAct, no thinking block) writes
    /// before its `Action:` line.
    pub thought_median_tokens: f64,
    /// Probability that one line of an open-loop plan is the oracle's (`None`: the
    /// answer's own probability, p(t) or `p_direct`). A plan written in one go is not a
    /// closed-loop answer repeated: its lines are fitted on their own, to IO's steps.
    pub plan_line_p: Option<f64>,
    /// Share of wrong answers that are invalid strings (the rest: another valid action),
    /// in a state of median hardness.
    pub invalid_share: f64,
    /// How much more often a wrong answer is invalid in a hard state: the log-odds of the
    /// invalid share rise by this per unit of the state's hardness z (0: the same share
    /// in every state).
    pub invalid_hardness: f64,
    /// How long every thought is when not the model's own wish (`None`: its wish after
    /// the soft budget). An analysis tool: a thinker that knows each state's hardness
    /// (`pace eval calibrate --only bound`).
    pub thinking_rule: Option<RuledThinking>,
    /// Model id reported by `/v1/models`.
    pub model_name: String,
    /// Delimiters the model uses.
    pub delimiters: Delimiters,
    /// Faults injected from the start.
    pub faults: Faults,
    /// If set, every request must carry `Authorization: Bearer <key>` (else 401).
    pub api_key: Option<String>,
    /// Chat endpoint: the delta field of the thought.
    pub reasoning_field: ReasoningField,
    /// Chat endpoint: tokens per stream chunk (vLLM `--stream-interval`); 1 = one token
    /// per chunk. A chunk never mixes thought and answer.
    pub chunk_tokens: u32,
    /// Serve `POST /admin/faults` (a fault campaign switches the faults of a server in
    /// another process: the body is [`FaultsSpec`] JSON; `{}` clears them). Off: 404.
    pub admin: bool,
}

/// The JSON body of `POST /admin/faults`: the [`Faults`] with durations in
/// milliseconds. Unknown fields are refused (HTTP 400).
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsSpec {
    /// [`Faults::stall`]: after this many tokens ...
    pub stall_after_tokens: Option<u32>,
    /// ... stall this long (ms).
    pub stall_ms: Option<u64>,
    /// [`Faults::malformed_after`].
    pub malformed_after: Option<u32>,
    /// [`Faults::http_status`].
    pub http_status: Option<u16>,
    /// [`Faults::end_without_done_after`].
    pub end_without_done_after: Option<u32>,
    /// [`Faults::drop_after`].
    pub drop_after: Option<u32>,
    /// [`Faults::slow_first_token`], ms.
    pub slow_first_token_ms: Option<u64>,
}

impl FaultsSpec {
    /// The faults, or why the spec is inconsistent.
    pub fn faults(&self) -> Result<Faults, String> {
        let stall = match (self.stall_after_tokens, self.stall_ms) {
            (Some(n), Some(ms)) => Some((n, Duration::from_millis(ms))),
            (None, None) => None,
            _ => return Err("stall_after_tokens and stall_ms go together".into()),
        };
        if let Some(s) = self.http_status
            && !(400..=599).contains(&s)
        {
            return Err(format!(
                "http_status {s} is not an error status (400..=599)"
            ));
        }
        Ok(Faults {
            stall,
            malformed_after: self.malformed_after,
            http_status: self.http_status,
            end_without_done_after: self.end_without_done_after,
            drop_after: self.drop_after,
            slow_first_token: self.slow_first_token_ms.map(Duration::from_millis),
        })
    }
}

impl Default for SyntheticConfig {
    /// Calibrated defaults (see SYNTHETIC.md).
    fn default() -> Self {
        Self {
            addr: "127.0.0.1:0".into(),
            seed: 42,
            tokens_per_s: 150.0,
            ttft_base: Duration::from_millis(60),
            prefill_tokens_per_s: 20_000.0,
            think_median_tokens: 4009.0,
            think_sigma: 0.6,
            think_max_tokens: 32_768.0,
            soft_compliance: 0.35,
            soft_noise_sigma: 0.25,
            p_floor: 0.35,
            p_ceil: 0.97,
            tau_tokens: 600.0,
            difficulty_sigma: 0.0,
            overthink_tokens: None,
            p_direct: None,
            plan_line_p: None,
            thought_median_tokens: 40.0,
            invalid_share: 0.25,
            invalid_hardness: 0.0,
            thinking_rule: None,
            model_name: "pace-synthetic".into(),
            delimiters: Delimiters::default(),
            faults: Faults::default(),
            api_key: None,
            reasoning_field: ReasoningField::default(),
            chunk_tokens: 1,
            admin: false,
        }
    }
}

impl SyntheticConfig {
    /// The answer's probability of being right as a function of thinking and hardness.
    pub fn success_curve(&self) -> SuccessCurve {
        SuccessCurve {
            p_floor: self.p_floor,
            p_ceil: self.p_ceil,
            tau_tokens: self.tau_tokens,
            difficulty_sigma: self.difficulty_sigma,
            overthink_tokens: self.overthink_tokens,
        }
    }

    fn validate(&self) -> Result<(), ServeError> {
        let bad = |m: &str| Err(ServeError::InvalidConfig(m.to_string()));
        if self.tokens_per_s < 0.0 || self.tokens_per_s.is_nan() {
            return bad("tokens_per_s must be >= 0");
        }
        if self.think_median_tokens.is_nan()
            || self.think_median_tokens < 1.0
            || self.think_sigma < 0.0
        {
            return bad("think_median_tokens must be >= 1 and think_sigma >= 0");
        }
        if !(0.0..=1.0).contains(&self.p_floor)
            || !(0.0..=1.0).contains(&self.p_ceil)
            || self.p_floor > self.p_ceil
        {
            return bad("need 0 <= p_floor <= p_ceil <= 1");
        }
        if !(0.0..=1.0).contains(&self.soft_compliance)
            || !(0.0..=1.0).contains(&self.invalid_share)
        {
            return bad("soft_compliance and invalid_share must be in [0, 1]");
        }
        for (name, p) in [
            ("p_direct", self.p_direct),
            ("plan_line_p", self.plan_line_p),
        ] {
            if p.is_some_and(|p| !(0.0..=1.0).contains(&p)) {
                return Err(ServeError::InvalidConfig(format!(
                    "{name} must be in [0, 1]"
                )));
            }
        }
        if self.delimiters.think_start.is_empty() || self.delimiters.think_end.is_empty() {
            return bad("delimiters must not be empty");
        }
        if !(self.thought_median_tokens.is_finite() && self.thought_median_tokens >= 1.0) {
            return bad("thought_median_tokens must be >= 1");
        }
        if self.chunk_tokens == 0 {
            return bad("chunk_tokens must be >= 1");
        }
        if !(self.difficulty_sigma.is_finite() && self.difficulty_sigma >= 0.0) {
            return bad("difficulty_sigma must be >= 0");
        }
        if self
            .overthink_tokens
            .is_some_and(|o| !(o.is_finite() && o > 0.0))
        {
            return bad("overthink_tokens must be > 0");
        }
        Ok(())
    }
}

/// An oracle for hand use without a planner: the **prompt-list oracle (no planner)**. It
/// reads the `Valid Actions:` block of the prompt and treats the *first listed* action as
/// the best one. It knows nothing about the task; use it to exercise the protocol only.
#[derive(Debug, Clone, Copy, Default)]
pub struct PromptListOracle;

impl Oracle for PromptListOracle {
    fn consult(&self, prompt: &str) -> Result<OracleReply, crate::OracleError> {
        let valid = valid_actions_block(prompt);
        let best = valid
            .first()
            .cloned()
            .ok_or_else(|| crate::OracleError("no `Valid Actions:` block in the prompt".into()))?;
        Ok(OracleReply {
            best_action: best,
            valid_actions: valid,
        })
    }
}

/// What happened to one completions request (the server's view).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RequestRecord {
    /// `completions` or `chat`.
    pub endpoint: &'static str,
    /// The request body as received.
    pub body: Value,
    /// `think`, `answer` or `plain`.
    pub mode: &'static str,
    /// Tokens generated (sent).
    pub generated: u32,
    /// Thinking tokens the model wanted for this step (after soft-budget compliance).
    pub planned_thinking: u32,
    /// Thinking tokens the answer was based on (answer / finished think requests).
    pub thinking_received: Option<u32>,
    /// `Some(true)` if the answer was the oracle's best action (a plan: every line was
    /// the oracle's).
    pub right: Option<bool>,
    /// The client went away before the end.
    pub aborted: bool,
    /// `stop`, `length`, or a fault name.
    pub finish: String,
}

/// Counters of the server.
#[derive(Debug, Default)]
struct Stats {
    requests: AtomicU64,
    tokens: AtomicU64,
    aborted: AtomicU64,
    log: Mutex<Vec<RequestRecord>>,
}

/// A snapshot of the server's counters.
#[derive(Debug, Clone, Serialize)]
pub struct StatsSnapshot {
    /// HTTP requests handled.
    pub requests: u64,
    /// Tokens sent.
    pub tokens: u64,
    /// Streams abandoned by the client (generation stopped on disconnect).
    pub aborted: u64,
    /// The last (up to 1000) completions requests.
    pub log: Vec<RequestRecord>,
}

struct Shared {
    cfg: SyntheticConfig,
    oracle: Arc<dyn Oracle>,
    faults: Mutex<Faults>,
    stats: Stats,
    shutdown: AtomicBool,
    cache: Mutex<VecDeque<String>>,
    next_id: AtomicU64,
}

/// A running synthetic server. Stops when dropped.
pub struct SyntheticServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    /// Wakes the accept loop to end it.
    stop: Arc<tokio::sync::Notify>,
    /// The thread of the server's runtime (accepting and serving connections).
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for SyntheticServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SyntheticServer")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl SyntheticServer {
    /// Binds `cfg.addr` and serves on background threads: hyper on a current-thread
    /// tokio runtime for the connections, a thread per completions request for the model.
    pub fn start(cfg: SyntheticConfig, oracle: Arc<dyn Oracle>) -> Result<Self, ServeError> {
        cfg.validate()?;
        let bind_err = |source| ServeError::Bind {
            addr: cfg.addr.clone(),
            source,
        };
        let listener = TcpListener::bind(&cfg.addr).map_err(bind_err)?;
        let addr = listener.local_addr().map_err(bind_err)?;
        listener.set_nonblocking(true).map_err(bind_err)?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(ServeError::Spawn)?;
        let listener = {
            let _in_runtime = runtime.enter();
            tokio::net::TcpListener::from_std(listener).map_err(bind_err)?
        };
        let shared = Arc::new(Shared {
            faults: Mutex::new(cfg.faults.clone()),
            cfg,
            oracle,
            stats: Stats::default(),
            shutdown: AtomicBool::new(false),
            cache: Mutex::new(VecDeque::new()),
            next_id: AtomicU64::new(1),
        });
        let sh = shared.clone();
        let stop = Arc::new(tokio::sync::Notify::new());
        let stop2 = stop.clone();
        let thread = std::thread::Builder::new()
            .name("pace-synth-http".into())
            // Dropping the runtime when `serve` returns closes every open connection.
            .spawn(move || runtime.block_on(http::serve(listener, sh, stop2)))
            .map_err(ServeError::Spawn)?;
        Ok(Self {
            addr,
            shared,
            stop,
            thread: Some(thread),
        })
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Replaces the injected faults (applies to requests that start afterwards).
    pub fn set_faults(&self, faults: Faults) {
        *self.shared.faults.lock() = faults;
    }

    /// The counters and the request log.
    pub fn stats(&self) -> StatsSnapshot {
        let s = &self.shared.stats;
        StatsSnapshot {
            requests: s.requests.load(Ordering::Relaxed),
            tokens: s.tokens.load(Ordering::Relaxed),
            aborted: s.aborted.load(Ordering::Acquire),
            log: s.log.lock().clone(),
        }
    }

    /// Blocks until the server stops (for `pace serve-synthetic`).
    pub fn wait(mut self) {
        if let Some(h) = self.thread.take() {
            let _ = h.join();
        }
    }

    /// Stops accepting, closes every connection and ends running streams (abruptly, mid
    /// chunked body).
    pub fn stop(&mut self) {
        self.shared.shutdown.store(true, Ordering::Release);
        self.stop.notify_one();
        if let Some(h) = self.thread.take() {
            let _ = h.join();
        }
    }
}

impl Drop for SyntheticServer {
    fn drop(&mut self) {
        self.stop();
    }
}

fn error_json(out: &Out, status: u16, msg: &str) {
    let body = json!({"error": {"message": msg, "type": "invalid_request_error", "code": status}})
        .to_string();
    out.json(status, body, None);
}

/// The error a prompt the oracle cannot read gets (HTTP 400, `invalid_request_error`),
/// from the server and from the [`VirtualModel`] alike.
pub(crate) fn unreadable_prompt(e: &crate::OracleError) -> ApiError {
    ApiError {
        code: Some(ErrorCode::Number(400)),
        kind: Some("invalid_request_error".into()),
        message: crate::error::excerpt(&format!("the oracle cannot read the prompt: {}", e.0), 500),
    }
}

/// What a request's prompt (or continued assistant message) already opened
/// (`ThinkRequest::answer_prefix`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Opening {
    /// Nothing: the model writes the whole answer.
    Nothing,
    /// The answer line (`Action:`, or `Plan:` for a plan request): the model writes the
    /// rest of it.
    Answer,
    /// A visible thought (`Thought:`): the model reasons aloud, then writes its
    /// `Action:` line.
    Thought,
}

impl Opening {
    fn of(text: &str) -> Self {
        let t = text.trim_end();
        if t.ends_with("Action:") || t.ends_with(PLAN_PREFIX) {
            Opening::Answer
        } else if t.ends_with(THOUGHT_PREFIX) {
            Opening::Thought
        } else {
            Opening::Nothing
        }
    }
}

/// The token plan of one request.
struct Gen {
    mode: &'static str,
    base: u64,
    /// Thinking tokens already in the prompt (think mode).
    already: u32,
    /// Thinking tokens still to emit (think mode).
    think_left: u32,
    planned: u32,
    /// Tokens after the thinking: closing delimiter and answer.
    tail: Vec<String>,
    thinking_for_answer: u32,
    right: bool,
}

impl Gen {
    fn token(&self, i: u32) -> Option<std::borrow::Cow<'static, str>> {
        if i < self.think_left {
            return Some(std::borrow::Cow::Owned(format!(
                " {}",
                think_token(self.base, self.already + i)
            )));
        }
        let j = (i - self.think_left) as usize;
        self.tail.get(j).map(|s| std::borrow::Cow::Owned(s.clone()))
    }
}

fn answer_tokens(action: &str) -> Vec<String> {
    let mut v = vec!["Action:".to_string()];
    for w in action.split(' ') {
        if !w.is_empty() {
            v.push(format!(" {w}"));
        }
    }
    v.push("\n".into());
    v
}

/// The action an allowed answer text names: the text after its `Action:`, or all of it.
fn text_action(text: &str) -> String {
    crate::oracle::parse_action(text)
        .unwrap_or(text.trim())
        .to_string()
}

/// `text` as tokens of one word each, a word's leading space in its token (the tokens
/// concatenate to `text`).
fn word_tokens(text: &str) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    let mut cur = String::new();
    for c in text.chars() {
        if c == ' ' && !cur.trim().is_empty() {
            v.push(std::mem::take(&mut cur));
        }
        cur.push(c);
    }
    if !cur.is_empty() {
        v.push(cur);
    }
    v
}

/// A plan answer: `Plan:`, a newline, then one line per action (its first word without,
/// every further word with a leading space, one token each), each ended by a newline.
fn plan_answer_tokens<'a>(actions: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut v = vec![PLAN_PREFIX.to_string(), "\n".to_string()];
    for a in actions {
        for (i, w) in a.split(' ').filter(|w| !w.is_empty()).enumerate() {
            v.push(if i == 0 {
                w.to_string()
            } else {
                format!(" {w}")
            });
        }
        v.push("\n".into());
    }
    v
}

fn sleep_until(t: Instant, sh: &Shared) -> bool {
    loop {
        if sh.shutdown.load(Ordering::Acquire) {
            return false;
        }
        let now = Instant::now();
        if now >= t {
            return true;
        }
        std::thread::sleep((t - now).min(Duration::from_millis(50)));
    }
}

/// What a chat token is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// In the thought (the reasoning field).
    Reasoning,
    /// The end delimiter: generated, counted as reasoning, not sent (as a reasoning parser
    /// swallows it).
    Hidden,
    /// The answer (`content`).
    Content,
}

impl Gen {
    fn chat_kind(&self, i: u32) -> Kind {
        if self.mode != "think" || i > self.think_left + 1 {
            Kind::Content
        } else if i == self.think_left + 1 {
            Kind::Hidden
        } else {
            Kind::Reasoning
        }
    }

    /// Reasoning tokens among the first `n` (chat usage).
    fn reasoning_tokens(&self, n: u32) -> u32 {
        if self.mode == "think" {
            n.min(self.think_left + 2)
        } else {
            0
        }
    }
}

/// The text of a message's `content` (a string, or an array of text parts).
fn content_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Array(a) => a
            .iter()
            .filter_map(|p| p["text"].as_str())
            .collect::<Vec<_>>()
            .join(""),
        _ => String::new(),
    }
}

/// Reads a chat request's messages as the model sees them: the user part (system and
/// last user message, trimmed), what the model already said after the thinking start
/// (`None`: not thinking), what the request already opened, and the prefix-cache key.
fn read_chat(
    cfg: &SyntheticConfig,
    v: &Value,
) -> Result<(String, Option<String>, Opening, String), String> {
    let msgs = v["messages"]
        .as_array()
        .ok_or("messages must be an array")?;
    let d = &cfg.delimiters;
    let mut system = String::new();
    let mut user: Option<String> = None;
    for m in msgs {
        match m["role"].as_str() {
            Some("system" | "developer") => system.push_str(&content_text(&m["content"])),
            Some("user") => user = Some(content_text(&m["content"])),
            _ => {}
        }
    }
    let user = user.ok_or("no user message")?;
    let cont = v["continue_final_message"].as_bool().unwrap_or(false);
    let gen_prompt = v["add_generation_prompt"].as_bool().unwrap_or(!cont);
    if cont && gen_prompt {
        return Err(
            "cannot set both add_generation_prompt and continue_final_message to true".into(),
        );
    }
    let last_assistant = msgs
        .last()
        .filter(|m| m["role"] == "assistant")
        .map(|m| content_text(&m["content"]));
    let thinking = v["chat_template_kwargs"]["enable_thinking"]
        .as_bool()
        .unwrap_or(true);
    // The portable fallback carries the thought in the user message.
    let (body, fallback) = match user.rfind(&d.think_start) {
        Some(i) => (&user[..i], Some(&user[i + d.think_start.len()..])),
        None => (user.as_str(), None),
    };
    let user_part = if system.is_empty() {
        body.trim_end().to_string()
    } else {
        format!("{system}\n{}", body.trim_end())
    };
    let (after, opens) = match (cont, last_assistant) {
        (true, Some(a)) => {
            let opens = Opening::of(&a);
            match a.find(&d.think_start) {
                Some(i) => (Some(a[i + d.think_start.len()..].to_string()), opens),
                None => (None, opens),
            }
        }
        _ => match fallback {
            Some(f) => (Some(f.to_string()), Opening::Nothing),
            None if thinking => (Some(String::new()), Opening::Nothing),
            None => (None, Opening::Nothing),
        },
    };
    let key = format!("{user_part}{}", after.as_deref().unwrap_or(""));
    Ok((user_part, after, opens, key))
}

/// Generates the response to one completions request (on the request's own thread) and
/// writes it to `out`; returns when the response is complete or the client has gone.
fn completions(sh: &Shared, out: &Out, body: &[u8], chat: bool) {
    let t_req = Instant::now();
    let faults = sh.faults.lock().clone();
    let v: Value = match serde_json::from_slice(body) {
        Ok(v) => v,
        Err(e) => return error_json(out, 400, &format!("body is not JSON: {e}")),
    };
    if let Some(status) = faults.http_status {
        let body =
            json!({"error": {"message": format!("injected fault: HTTP {status}"), "code": status}})
                .to_string();
        out.json(status, body, (status == 429).then_some(1));
        return;
    }
    let chat_read = if chat {
        match read_chat(&sh.cfg, &v) {
            Ok(r) => Some(r),
            Err(e) => return error_json(out, 400, &e),
        }
    } else {
        None
    };
    let prompt = match (&chat_read, &v["prompt"]) {
        (Some((.., key)), _) => key.clone(),
        (None, Value::String(s)) => s.clone(),
        (None, Value::Array(a)) if a.len() == 1 && a[0].is_string() => {
            a[0].as_str().unwrap_or("").to_string()
        }
        _ => return error_json(out, 400, "prompt must be a string"),
    };
    // vLLM: max_tokens defaults to 16 on /v1/completions; the chat endpoint's default is
    // the rest of the context.
    let max_tokens = v["max_tokens"]
        .as_u64()
        .or(v["max_completion_tokens"].as_u64())
        .unwrap_or(if chat { u64::from(u32::MAX) } else { 16 })
        .min(u64::from(u32::MAX)) as u32;
    let stream = v["stream"].as_bool().unwrap_or(false);
    let stops: Vec<String> = match &v["stop"] {
        Value::String(s) => vec![s.clone()],
        Value::Array(a) => a
            .iter()
            .filter_map(|x| x.as_str().map(str::to_string))
            .filter(|s| !s.is_empty())
            .collect(),
        _ => Vec::new(),
    };
    let include_usage = v["stream_options"]["include_usage"]
        .as_bool()
        .unwrap_or(false);
    let continuous = v["stream_options"]["continuous_usage_stats"]
        .as_bool()
        .unwrap_or(false);
    let thinking_budget = v["thinking_token_budget"]
        .as_u64()
        .or(v["custom_params"]["thinking_budget"].as_u64())
        .map(|b| b.min(u64::from(u32::MAX)) as u32);
    let req_seed = v["seed"].as_u64().unwrap_or(0);
    let allowed = match answer_constraint(&v) {
        Ok(a) => a,
        Err(e) => return error_json(out, 400, &e),
    };

    let planned = match &chat_read {
        Some((user, after, opens, _)) => plan_parts(
            &sh.cfg,
            &*sh.oracle,
            user,
            after.as_deref(),
            *opens,
            thinking_budget,
            req_seed,
            allowed.as_deref(),
        ),
        None => plan_request(
            &sh.cfg,
            &*sh.oracle,
            &prompt,
            thinking_budget,
            req_seed,
            allowed.as_deref(),
        ),
    };
    let g = match planned {
        Ok(g) => g,
        // The oracle reads the prompt: what it cannot read is the request's fault.
        Err(e) => return error_json(out, 400, &unreadable_prompt(&e).message),
    };

    let prompt_tokens = (prompt.len() / 4).max(1) as u32;
    let mut ttft = time_to_first_token(&sh.cfg, &mut sh.cache.lock(), &prompt);
    if let Some(extra) = faults.slow_first_token {
        ttft += extra;
    }
    let interval = if sh.cfg.tokens_per_s > 0.0 && sh.cfg.tokens_per_s.is_finite() {
        Some(Duration::from_secs_f64(1.0 / sh.cfg.tokens_per_s))
    } else {
        None
    };
    let id = format!(
        "{}-synth-{}",
        if chat { "chatcmpl" } else { "cmpl" },
        sh.next_id.fetch_add(1, Ordering::Relaxed)
    );
    let created = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let model_json = serde_json::to_string(&sh.cfg.model_name).unwrap_or_else(|_| "\"\"".into());

    let mut record = RequestRecord {
        endpoint: if chat { "chat" } else { "completions" },
        body: v.clone(),
        mode: g.mode,
        generated: 0,
        planned_thinking: g.planned,
        thinking_received: Some(g.thinking_for_answer),
        right: Some(g.right),
        aborted: false,
        finish: String::new(),
    };

    if stream && !out.start_sse() {
        return;
    }
    let first_at = t_req + ttft;
    let mut out_text = String::new();
    let mut emitted_bytes = 0usize;
    let mut n: u32 = 0;
    let mut ev = Vec::with_capacity(512);
    let mut finish = "stop";
    let mut alive = true;
    let max_stop = stops.iter().map(String::len).max().unwrap_or(0);
    let usage = |n: u32| {
        if chat {
            format!(
                r#"{{"prompt_tokens":{prompt_tokens},"completion_tokens":{n},"total_tokens":{},"completion_tokens_details":{{"reasoning_tokens":{}}}}}"#,
                prompt_tokens + n,
                g.reasoning_tokens(n)
            )
        } else {
            format!(
                r#"{{"prompt_tokens":{prompt_tokens},"completion_tokens":{n},"total_tokens":{}}}"#,
                prompt_tokens + n
            )
        }
    };
    let field = sh.cfg.reasoning_field.name();
    // Chat: text not yet sent (batched chunks), its kind and token count.
    let mut pend = String::new();
    let mut pend_kind = Kind::Content;
    let mut pend_n = 0u32;
    let mut role_sent = false;
    let mut chat_event = |ev: &mut Vec<u8>, text: &str, kind: Kind, n: u32| {
        if !role_sent {
            role_sent = true;
            let _ = write!(
                ev,
                r#"data: {{"id":"{id}","object":"chat.completion.chunk","created":{created},"model":{model_json},"choices":[{{"index":0,"delta":{{"role":"assistant","content":""}},"logprobs":null,"finish_reason":null}}]}}"#
            );
            ev.extend_from_slice(b"\n\n");
        }
        let text = serde_json::to_string(text).unwrap_or_else(|_| "\"\"".into());
        let name = if kind == Kind::Reasoning {
            field
        } else {
            "content"
        };
        let _ = write!(
            ev,
            r#"data: {{"id":"{id}","object":"chat.completion.chunk","created":{created},"model":{model_json},"choices":[{{"index":0,"delta":{{"{name}":{text}}},"logprobs":null,"finish_reason":null}}]"#
        );
        if continuous {
            // Running counts: vLLM's continuous usage has no reasoning details.
            let _ = write!(
                ev,
                r#","usage":{{"prompt_tokens":{prompt_tokens},"completion_tokens":{n},"total_tokens":{}}}"#,
                prompt_tokens + n
            );
        }
        ev.extend_from_slice(b"}\n\n");
    };
    loop {
        if n >= max_tokens {
            finish = "length";
            break;
        }
        let Some(tok) = g.token(n) else {
            finish = "stop"; // end of sequence
            break;
        };
        // Pace.
        let due = match interval {
            Some(iv) => first_at + iv * n,
            None => first_at,
        };
        if !sleep_until(due, sh) {
            alive = false;
            break;
        }
        if stream {
            if faults.stall.is_some_and(|(k, _)| k == n) {
                let (_, dur) = faults.stall.unwrap_or_default();
                if !sleep_until(Instant::now() + dur, sh) {
                    alive = false;
                    break;
                }
            }
            if faults.malformed_after == Some(n) {
                if out.chunk(b"data: {oops\n\n") {
                    out.end();
                }
                record.finish = "fault:malformed".into();
                log(sh, record);
                return;
            }
            if faults.end_without_done_after == Some(n) {
                record.finish = "fault:no_done".into();
                out.end();
                log(sh, record);
                return;
            }
            if faults.drop_after == Some(n) {
                record.finish = "fault:drop".into();
                out.drop_mid_chunk(); // an incomplete chunk, then the socket is shut
                log(sh, record);
                return;
            }
        }
        n += 1;
        out_text.push_str(&tok);
        // Stop sequences (the stop text itself is not sent).
        let stop_at = find_stop(&out_text, tok.len(), &stops, max_stop);
        let piece_end = stop_at.unwrap_or(out_text.len());
        let piece = if piece_end > emitted_bytes {
            &out_text[emitted_bytes..piece_end]
        } else {
            ""
        };
        if stream && chat {
            let kind = g.chat_kind(n - 1);
            ev.clear();
            if (kind != pend_kind || kind == Kind::Hidden) && pend_n > 0 {
                chat_event(&mut ev, &pend, pend_kind, n - 1);
                pend.clear();
                pend_n = 0;
            }
            if kind != Kind::Hidden && !piece.is_empty() {
                pend.push_str(piece);
                pend_n += 1;
                pend_kind = kind;
                sh.stats.tokens.fetch_add(1, Ordering::Relaxed);
            }
            if pend_n >= sh.cfg.chunk_tokens {
                chat_event(&mut ev, &pend, pend_kind, n);
                pend.clear();
                pend_n = 0;
            }
            if !out.chunk(&ev) {
                alive = false;
                break;
            }
        } else if stream && (!piece.is_empty() || stop_at.is_none()) {
            ev.clear();
            let text = serde_json::to_string(piece).unwrap_or_else(|_| "\"\"".into());
            let _ = write!(
                ev,
                r#"data: {{"id":"{id}","object":"text_completion","created":{created},"model":{model_json},"choices":[{{"index":0,"text":{text},"logprobs":null,"finish_reason":null}}]"#
            );
            if continuous {
                let _ = write!(ev, r#","usage":{}"#, usage(n));
            }
            ev.extend_from_slice(b"}\n\n");
            if !out.chunk(&ev) {
                alive = false;
                break;
            }
            sh.stats.tokens.fetch_add(1, Ordering::Relaxed);
        }
        emitted_bytes = piece_end;
        if let Some(p) = stop_at {
            out_text.truncate(p);
            finish = "stop";
            break;
        }
    }
    record.generated = n;
    if !alive {
        record.aborted = true;
        record.finish = "client_disconnected".into();
        // Logged before counted: a reader that sees the count finds the record.
        log(sh, record);
        sh.stats.aborted.fetch_add(1, Ordering::Release);
        return;
    }
    record.finish = finish.into();
    // Think mode: the answer starts after the thought, "\n", the end delimiter and "\n\n".
    if g.mode == "think" && n <= g.think_left.saturating_add(3) {
        // The stream stopped before the answer: no answer was given in this request.
        record.right = None;
        record.thinking_received = None;
    }
    log(sh, record);
    if stream && chat {
        ev.clear();
        if pend_n > 0 {
            chat_event(&mut ev, &pend, pend_kind, n);
        }
        let _ = write!(
            ev,
            r#"data: {{"id":"{id}","object":"chat.completion.chunk","created":{created},"model":{model_json},"choices":[{{"index":0,"delta":{{}},"logprobs":null,"finish_reason":"{finish}"}}]"#
        );
        if continuous {
            let _ = write!(ev, r#","usage":{}"#, usage(n));
        }
        ev.extend_from_slice(b"}\n\n");
        if include_usage {
            let _ = write!(
                ev,
                r#"data: {{"id":"{id}","object":"chat.completion.chunk","created":{created},"model":{model_json},"choices":[],"usage":{}}}"#,
                usage(n)
            );
            ev.extend_from_slice(b"\n\n");
        }
        ev.extend_from_slice(b"data: [DONE]\n\n");
        if out.chunk(&ev) {
            out.end();
        }
    } else if chat {
        let text_of = |k: Kind| -> String {
            (0..n)
                .filter(|&i| g.chat_kind(i) == k)
                .filter_map(|i| g.token(i))
                .collect()
        };
        let reasoning = text_of(Kind::Reasoning);
        let mut content = text_of(Kind::Content);
        if let Some(p) = stops.iter().filter_map(|s| content.find(s.as_str())).min() {
            content.truncate(p);
        }
        let body = json!({
            "id": id, "object": "chat.completion", "created": created, "model": sh.cfg.model_name,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": content, field: reasoning}, "finish_reason": finish}],
            "usage": serde_json::from_str::<Value>(&usage(n)).unwrap_or(Value::Null),
        })
        .to_string();
        out.json(200, body, None);
    } else if stream {
        ev.clear();
        let _ = write!(
            ev,
            r#"data: {{"id":"{id}","object":"text_completion","created":{created},"model":{model_json},"choices":[{{"index":0,"text":"","logprobs":null,"finish_reason":"{finish}"}}]"#
        );
        if continuous {
            let _ = write!(ev, r#","usage":{}"#, usage(n));
        }
        ev.extend_from_slice(b"}\n\n");
        if include_usage {
            let _ = write!(
                ev,
                r#"data: {{"id":"{id}","object":"text_completion","created":{created},"model":{model_json},"choices":[],"usage":{}}}"#,
                usage(n)
            );
            ev.extend_from_slice(b"\n\n");
        }
        ev.extend_from_slice(b"data: [DONE]\n\n");
        if out.chunk(&ev) {
            out.end();
        }
    } else {
        let body = format!(
            r#"{{"id":"{id}","object":"text_completion","created":{created},"model":{model_json},"choices":[{{"index":0,"text":{},"logprobs":null,"finish_reason":"{finish}"}}],"usage":{}}}"#,
            serde_json::to_string(&out_text).unwrap_or_else(|_| "\"\"".into()),
            usage(n)
        );
        out.json(200, body, None);
    }
}

/// The answer texts a request constrains its answer to, from whichever field it uses:
/// llama.cpp `grammar`, SGLang `regex` or `ebnf` (both in the forms the bridge writes),
/// vLLM `structured_outputs.choice` or the older `guided_choice`. `Ok(None)`: none; an
/// error (the 400's message) for two fields, an empty list or a form this server cannot
/// read.
fn answer_constraint(v: &Value) -> Result<Option<Vec<String>>, String> {
    let given: Vec<(&str, &Value)> = [
        ("grammar", &v["grammar"]),
        ("ebnf", &v["ebnf"]),
        ("regex", &v["regex"]),
        (
            "structured_outputs.choice",
            &v["structured_outputs"]["choice"],
        ),
        ("guided_choice", &v["guided_choice"]),
    ]
    .into_iter()
    .filter(|(_, x)| !x.is_null())
    .collect();
    let (name, x) = match given.as_slice() {
        [] => return Ok(None),
        [one] => *one,
        more => {
            let names: Vec<&str> = more.iter().map(|(n, _)| *n).collect();
            return Err(format!(
                "only one answer constraint per request, got {}",
                names.join(", ")
            ));
        }
    };
    let texts = match (name, x) {
        ("grammar" | "ebnf", Value::String(g)) => crate::constraint::parse_gbnf(g)?,
        ("regex", Value::String(r)) => crate::constraint::parse_regex(r)?,
        (_, Value::Array(a)) if name.ends_with("choice") => a
            .iter()
            .map(|c| c.as_str().map(str::to_string))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| format!("{name} must be an array of strings"))?,
        _ => return Err(format!("{name} has the wrong type")),
    };
    if texts.is_empty() {
        return Err(format!("{name} allows no answer"));
    }
    Ok(Some(texts))
}

/// Reads a completions prompt and draws everything the model will emit for it (the
/// server's and the in-process [`VirtualModel`]'s shared logic). `allowed`: the exact
/// answer texts a constraint permits.
fn plan_request(
    cfg: &SyntheticConfig,
    oracle: &dyn Oracle,
    prompt: &str,
    thinking_budget: Option<u32>,
    req_seed: u64,
    allowed: Option<&[String]>,
) -> Result<Gen, crate::OracleError> {
    let d = &cfg.delimiters;
    let (user, after) = match prompt.rfind(&d.think_start) {
        Some(i) => (&prompt[..i], Some(&prompt[i + d.think_start.len()..])),
        None => (prompt, None),
    };
    // A request that already opens the answer (`ThinkRequest::answer_prefix`): an answer
    // request ending in `Action:`, or a plan request (not thinking) ending in `Plan:`.
    // A request without a thinking block (or after one) that ends in `Thought:` asks the
    // model to reason aloud before its `Action:` line.
    let answering = after.is_some_and(|t| t.contains(&d.think_end));
    let thinking = after.is_some() && !answering;
    let tail = prompt.trim_end();
    let opening = if is_plan_request(user) && !thinking && tail.ends_with(PLAN_PREFIX)
        || !is_plan_request(user) && answering && tail.ends_with("Action:")
    {
        Opening::Answer
    } else if !thinking && tail.ends_with(THOUGHT_PREFIX) {
        Opening::Thought
    } else {
        Opening::Nothing
    };
    plan_parts(
        cfg,
        oracle,
        user,
        after,
        opening,
        thinking_budget,
        req_seed,
        allowed,
    )
}

/// Draws everything the model will emit for a user part and what follows the thinking
/// start (`None`: no thinking block; with the end delimiter: an answer request).
/// `opening`: what the request already opened (the answer line, `Action:` or `Plan:` for
/// a plan request, or a visible thought, `Thought:`). A user part with [`crate::oracle::PLAN_MARKER`] asks for the whole plan: the oracle's
/// plan, each action kept with the probability of a right answer (see SYNTHETIC.md).
/// `allowed`: the answer is exactly one of these texts (a constraint; the thought stays
/// free, as on servers whose grammar waits for the reasoning end).
#[allow(clippy::too_many_arguments)] // one request's readings
fn plan_parts(
    cfg: &SyntheticConfig,
    oracle: &dyn Oracle,
    user: &str,
    after: Option<&str>,
    opening: Opening,
    thinking_budget: Option<u32>,
    req_seed: u64,
    allowed: Option<&[String]>,
) -> Result<Gen, crate::OracleError> {
    let d = &cfg.delimiters;
    let base = fnv(user.as_bytes()) ^ cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ req_seed;
    // A plan request asks the oracle for the whole plan, any other for the next action.
    let (reply, oracle_plan) = if is_plan_request(user) {
        (None, Some(oracle.plan(user)?))
    } else {
        (Some(oracle.consult(user)?), None)
    };
    // A state's hardness is the state's, not the prompt's: the same in every retry.
    let hardness = match (&reply, &oracle_plan) {
        (Some(r), _) => model::state_hardness(cfg.seed, &r.best_action, &r.valid_actions),
        (None, Some(steps)) => steps
            .first()
            .map(|s| model::state_hardness(cfg.seed, &s.action, &s.valid_actions))
            .unwrap_or(0.0),
        (None, None) => 0.0,
    };
    let mut plan = plan_step(cfg, base, user);
    if let Some(rule) = &cfg.thinking_rule {
        let t = rule.tokens(&cfg.success_curve(), hardness).round().max(1.0) as u32;
        (plan.wanted, plan.length) = (t, t);
    }
    let mut g = Gen {
        mode: "plain",
        base,
        already: 0,
        think_left: 0,
        planned: plan.length,
        tail: Vec::new(),
        thinking_for_answer: 0,
        right: false,
    };
    match after {
        Some(thought) if thought.contains(&d.think_end) => {
            g.mode = "answer";
            let inside = &thought[..thought.find(&d.think_end).unwrap_or(thought.len())];
            g.thinking_for_answer = count_think_tokens(inside);
        }
        Some(thought) => {
            g.mode = "think";
            g.already = count_think_tokens(thought);
            let mut total = plan.length.max(g.already);
            if let Some(b) = thinking_budget {
                total = total.min(b.max(g.already));
            }
            g.think_left = total - g.already;
            g.thinking_for_answer = total;
            g.tail.push("\n".into());
            g.tail.push(d.think_end.clone());
            g.tail.push("\n\n".into());
        }
        None => {}
    }
    let p = model::p_answer(cfg, g.mode != "plain", g.thinking_for_answer, hardness);
    let invalid_share = model::invalid_share_at(cfg, hardness);
    if let Some(texts) = allowed {
        // The answer is one allowed text, then the end of the sequence.
        let best = match (&reply, &oracle_plan) {
            (Some(r), _) => r.best_action.clone(),
            (None, Some(steps)) => steps.first().map(|s| s.action.clone()).unwrap_or_default(),
            (None, None) => String::new(),
        };
        let actions: Vec<String> = texts.iter().map(|t| text_action(t)).collect();
        let i = model::choose_allowed(
            invalid_share,
            p,
            base,
            g.thinking_for_answer,
            &best,
            &actions,
        );
        g.right = actions[i] == best;
        g.tail.extend(word_tokens(&texts[i]));
        return Ok(g);
    }
    let mut answer = match (reply, oracle_plan) {
        (Some(reply), _) => {
            let choice = model::choose_with(
                invalid_share,
                p,
                base,
                g.thinking_for_answer,
                &reply.best_action,
                &reply.valid_actions,
            );
            g.right = matches!(choice, Choice::Right(_));
            answer_tokens(choice.action())
        }
        (None, steps) => {
            let choices = model::choose_plan(
                cfg,
                cfg.plan_line_p.unwrap_or(p),
                base,
                g.thinking_for_answer,
                steps.as_deref().unwrap_or_default(),
            );
            g.right = choices.iter().all(|c| matches!(c, Choice::Right(_)));
            plan_answer_tokens(choices.iter().map(Choice::action))
        }
    };
    // A prompt that already opens the answer line (`ThinkRequest::answer_prefix`) gets
    // only the rest of it; one that opens a thought gets the thought first.
    if opening == Opening::Answer && g.mode != "think" {
        answer.remove(0);
    }
    if opening == Opening::Thought && g.mode != "think" {
        let n = model::thought_length(cfg, base);
        g.tail
            .extend((0..n).map(|i| format!(" {}", think_token(base ^ 0x7407, i))));
        g.tail.push("\n".into());
    }
    g.tail.extend(answer);
    Ok(g)
}

/// Time to first token: the fixed part plus the prefill of the prompt's suffix that is
/// not in the prefix cache (the last 8 prompts), which then holds `prompt` too.
fn time_to_first_token(
    cfg: &SyntheticConfig,
    cache: &mut VecDeque<String>,
    prompt: &str,
) -> Duration {
    let cached_bytes = cache
        .iter()
        .map(|p| common_prefix(p, prompt))
        .max()
        .unwrap_or(0);
    push_cache(cache, prompt);
    let uncached = (prompt.len() - cached_bytes) as f64 / 4.0;
    cfg.ttft_base
        + if cfg.prefill_tokens_per_s > 0.0 {
            Duration::from_secs_f64(uncached / cfg.prefill_tokens_per_s)
        } else {
            Duration::ZERO
        }
}

/// Where the first stop sequence starts in `out_text`, looking only at what the last
/// token (`tok_len` bytes) can have completed.
fn find_stop(out_text: &str, tok_len: usize, stops: &[String], max_stop: usize) -> Option<usize> {
    if max_stop == 0 {
        return None;
    }
    let from = out_text.len().saturating_sub(tok_len + max_stop);
    let from = (0..=from)
        .rev()
        .find(|&i| out_text.is_char_boundary(i))
        .unwrap_or(0);
    stops
        .iter()
        .filter_map(|s| out_text[from..].find(s.as_str()).map(|p| from + p))
        .min()
}

/// Remembers `prompt` in the prefix cache (the last 8 prompts).
fn push_cache(cache: &mut VecDeque<String>, prompt: &str) {
    cache.push_front(prompt.to_owned());
    cache.truncate(8);
}

fn common_prefix(a: &str, b: &str) -> usize {
    a.bytes().zip(b.bytes()).take_while(|(x, y)| x == y).count()
}

fn log(sh: &Shared, r: RequestRecord) {
    let mut l = sh.stats.log.lock();
    if l.len() >= 1000 {
        l.remove(0);
    }
    l.push(r);
}
