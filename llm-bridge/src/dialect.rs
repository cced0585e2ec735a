//! Server dialects: how a request body is built and a stream chunk is read for each kind
//! of OpenAI-compatible server.

use crate::constraint::{self, ConstraintField};
use crate::error::ApiError;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use std::borrow::Cow;

/// The kind of server on the other end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dialect {
    /// Any OpenAI-compatible `/v1/completions` server.
    OpenAi,
    /// vLLM: always sends `max_tokens` (its default is 16), `stream_options` with
    /// `include_usage` and `continuous_usage_stats` (exact token counts per chunk), and
    /// optionally `thinking_token_budget`.
    Vllm,
    /// llama.cpp `llama-server` on `/v1/completions`: `cache_prompt`, `timings`, server-side
    /// `reasoning_budget_tokens` and the live `reasoning_end` control.
    LlamaCpp,
    /// llama.cpp `llama-server` on its native `/completion` endpoint (`n_predict`,
    /// `content`/`stop` chunks, `timings`, no `[DONE]`).
    LlamaCppNative,
    /// SGLang `/v1/completions` (OpenAI-compatible stream with usage); optional server-side
    /// budget through strict thinking (`custom_params.thinking_budget`).
    SgLang,
}

impl Dialect {
    /// Parses `openai`, `vllm`, `llamacpp` (alias `llama.cpp`, `llama`), `llamacpp-native`,
    /// `sglang`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "openai" | "generic" => Some(Self::OpenAi),
            "vllm" => Some(Self::Vllm),
            "llamacpp" | "llama.cpp" | "llama" | "llama-server" => Some(Self::LlamaCpp),
            "llamacpp-native" | "llamacpp_native" | "llama-native" => Some(Self::LlamaCppNative),
            "sglang" => Some(Self::SgLang),
            _ => None,
        }
    }

    /// The path of the completions endpoint.
    pub fn completions_path(self) -> &'static str {
        match self {
            Self::LlamaCppNative => "/completion",
            _ => "/v1/completions",
        }
    }

    /// The path of the chat-completions endpoint.
    pub fn chat_path(self) -> &'static str {
        "/v1/chat/completions"
    }

    /// Whether the dialect has a chat-completions endpoint (native llama.cpp: no).
    pub fn has_chat(self) -> bool {
        !matches!(self, Self::LlamaCppNative)
    }

    /// The per-request thinking-budget field of the chat endpoint, if the server has one:
    /// vLLM `thinking_token_budget` (needs `--reasoning-parser`), SGLang
    /// `custom_params.thinking_budget` (honoured only with `--enable-strict-thinking` or
    /// its Qwen3 logit processor). llama-server has none per request (`--reasoning-budget`
    /// at start), nor has the generic OpenAI API.
    pub fn chat_budget_field(self) -> Option<&'static str> {
        match self {
            Self::Vllm => Some("thinking_token_budget"),
            Self::SgLang => Some("custom_params.thinking_budget"),
            _ => None,
        }
    }

    /// Whether the chat endpoint continues a final assistant message
    /// (`continue_final_message: true, add_generation_prompt: false`: vLLM, SGLang,
    /// llama-server).
    pub fn continues_final_message(self) -> bool {
        matches!(self, Self::Vllm | Self::SgLang | Self::LlamaCpp)
    }

    /// Whether the stream ends with `data: [DONE]` (the native llama.cpp endpoint ends
    /// with a chunk that has `"stop": true` instead).
    pub fn ends_with_done(self) -> bool {
        !matches!(self, Self::LlamaCppNative)
    }

    /// Which ways of ending a thought this dialect supports.
    pub fn supports(self, end: ThinkEnd) -> bool {
        match end {
            ThinkEnd::Portable => true,
            ThinkEnd::ServerBudget => matches!(self, Self::Vllm | Self::LlamaCpp | Self::SgLang),
            ThinkEnd::LiveControl => matches!(self, Self::LlamaCpp),
        }
    }
}

/// Which OpenAI-compatible endpoint the requests go to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Endpoint {
    /// `/v1/completions` (native llama.cpp: `/completion`) with the bridge's own chat
    /// template: the raw prompt opens the thinking block (the default).
    #[default]
    Completions,
    /// `/v1/chat/completions`: `messages`, the server applies its chat template and its
    /// reasoning parser splits the thought (`delta.reasoning` / `delta.reasoning_content`)
    /// from the answer (`delta.content`).
    Chat,
}

impl Endpoint {
    /// Parses `completions` / `chat` (also `chat-completions`, `chat_completions`).
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "completions" | "completion" => Some(Self::Completions),
            "chat" | "chat-completions" | "chat_completions" => Some(Self::Chat),
            _ => None,
        }
    }
}

/// How the answer follows a thought the bridge cut on the chat endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChatAnswer {
    /// The assistant-prefix continuation where the dialect supports it (vLLM, SGLang,
    /// llama.cpp), the portable fallback elsewhere.
    #[default]
    Auto,
    /// Assistant-prefix continuation: the partial thought, closed, is the final assistant
    /// message, sent with `continue_final_message: true, add_generation_prompt: false`.
    Continue,
    /// The portable fallback: a fresh request whose user message carries the partial
    /// thought and asks for the action only.
    Fallback,
}

/// How a thought is ended at the budget or the deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThinkEnd {
    /// The portable method (Qwen3's documented one): stop the thinking request (by
    /// `max_tokens` = hard budget, or by closing the stream on a cut), then send a second
    /// request with the thought, the early-stopping sentence and the end delimiter, and
    /// `max_tokens = c_output`.
    #[default]
    Portable,
    /// The server forces the end delimiter at the hard budget (vLLM
    /// `thinking_token_budget`, llama.cpp `reasoning_budget_tokens`, SGLang strict thinking
    /// `custom_params.thinking_budget`); the answer follows in
    /// the same stream. A deadline cut falls back to the portable method.
    ServerBudget,
    /// llama.cpp live control: the request is armed with `reasoning_control`, and a cut
    /// posts `{id, action: "reasoning_end"}` to `/v1/chat/completions/control`; the answer
    /// follows in the same stream. The hard budget is enforced by the server as with
    /// `ServerBudget`.
    LiveControl,
}

/// Sampling parameters. The values go into the request body as the decimals given
/// (`0.6` is sent as `0.6`: they are `f64`, which JSON numbers print exactly).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sampling {
    /// Temperature.
    pub temperature: f64,
    /// Nucleus sampling.
    pub top_p: f64,
    /// Sampling seed, where the server supports it.
    pub seed: Option<u64>,
    /// Extra top-level fields merged into every request body (e.g. `top_k`, `ignore_eos`).
    pub extra: Map<String, Value>,
}

impl Default for Sampling {
    fn default() -> Self {
        // Qwen3's recommended thinking-mode values.
        Self {
            temperature: 0.6,
            top_p: 0.95,
            seed: None,
            extra: Map::new(),
        }
    }
}

/// What one request asks for.
#[derive(Debug, Clone)]
pub(crate) struct BodySpec<'a> {
    pub prompt: &'a str,
    pub max_tokens: u32,
    pub stop: &'a [String],
    pub model: Option<&'a str>,
    pub sampling: &'a Sampling,
    /// Server-side thinking budget (ServerBudget / LiveControl), with the delimiters.
    pub server_budget: Option<ServerBudgetSpec<'a>>,
    pub live_control: bool,
    /// The exact texts the answer may be (answer requests only), in the dialect's field.
    pub choices: Option<&'a [String]>,
}

#[derive(Debug, Clone)]
pub(crate) struct ServerBudgetSpec<'a> {
    pub tokens: u32,
    pub think_start: &'a str,
    pub think_end: &'a str,
    pub message: &'a str,
}

/// What every streamed request carries on both endpoints: model, stream, sampling, stops.
fn stream_body(model: Option<&str>, sampling: &Sampling, stop: &[String]) -> Map<String, Value> {
    let mut m = Map::new();
    if let Some(model) = model {
        m.insert("model".into(), json!(model));
    }
    m.insert("stream".into(), json!(true));
    m.insert("temperature".into(), json!(sampling.temperature));
    m.insert("top_p".into(), json!(sampling.top_p));
    if let Some(seed) = sampling.seed {
        m.insert("seed".into(), json!(seed));
    }
    if !stop.is_empty() {
        m.insert("stop".into(), json!(stop));
    }
    m
}

pub(crate) fn build_body(dialect: Dialect, spec: &BodySpec<'_>) -> Value {
    let mut m = stream_body(spec.model, spec.sampling, spec.stop);
    m.insert("prompt".into(), json!(spec.prompt));
    match dialect {
        Dialect::LlamaCppNative => {
            m.insert("n_predict".into(), json!(spec.max_tokens));
            m.insert("cache_prompt".into(), json!(true));
        }
        Dialect::LlamaCpp => {
            m.insert("max_tokens".into(), json!(spec.max_tokens));
            m.insert("cache_prompt".into(), json!(true));
            m.insert("stream_options".into(), json!({"include_usage": true}));
        }
        Dialect::Vllm => {
            m.insert("max_tokens".into(), json!(spec.max_tokens));
            m.insert(
                "stream_options".into(),
                json!({"include_usage": true, "continuous_usage_stats": true}),
            );
        }
        Dialect::OpenAi | Dialect::SgLang => {
            m.insert("max_tokens".into(), json!(spec.max_tokens));
            m.insert("stream_options".into(), json!({"include_usage": true}));
        }
    }
    if let Some(sb) = &spec.server_budget {
        match dialect {
            Dialect::Vllm => {
                m.insert("thinking_token_budget".into(), json!(sb.tokens));
            }
            Dialect::LlamaCpp | Dialect::LlamaCppNative => {
                m.insert("reasoning_budget_tokens".into(), json!(sb.tokens));
                m.insert("reasoning_budget_start_tag".into(), json!(sb.think_start));
                m.insert("reasoning_budget_end_tags".into(), json!([sb.think_end]));
                m.insert("reasoning_budget_message".into(), json!(sb.message));
                // The prompt already opened the thinking block: tell the sampler so it
                // starts inside it.
                m.insert(
                    "generation_prompt".into(),
                    json!(format!("{}\n", sb.think_start)),
                );
                if spec.live_control {
                    m.insert("reasoning_control".into(), json!(true));
                }
            }
            Dialect::SgLang => {
                // SGLang strict thinking (`--enable-strict-thinking`, with a reasoning
                // parser) reads the per-request budget from `custom_params`. Not verified
                // against a live SGLang server here (no GPU).
                m.insert(
                    "custom_params".into(),
                    json!({"thinking_budget": sb.tokens}),
                );
            }
            Dialect::OpenAi => {}
        }
    }
    if let Some(texts) = spec.choices {
        insert_choices(dialect, &mut m, texts);
    }
    for (k, v) in &spec.sampling.extra {
        m.insert(k.clone(), v.clone());
    }
    Value::Object(m)
}

/// Puts answer choices into a body in the dialect's field (none for the generic API).
fn insert_choices(dialect: Dialect, m: &mut Map<String, Value>, texts: &[String]) {
    match dialect.constraint_field() {
        Some(ConstraintField::Grammar) => {
            m.insert("grammar".into(), json!(constraint::gbnf(texts)));
        }
        Some(ConstraintField::StructuredOutputsChoice) => {
            m.insert("structured_outputs".into(), json!({ "choice": texts }));
        }
        Some(ConstraintField::Regex) => {
            m.insert("regex".into(), json!(constraint::regex(texts)));
        }
        None => {}
    }
}

/// One chat message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub(crate) struct ChatMessage {
    pub role: &'static str,
    pub content: String,
}

/// What one chat request asks for.
#[derive(Debug, Clone)]
pub(crate) struct ChatBodySpec<'a> {
    pub messages: &'a [ChatMessage],
    pub max_tokens: u32,
    pub stop: &'a [String],
    pub model: Option<&'a str>,
    pub sampling: &'a Sampling,
    /// The server's per-request thinking budget (where the dialect has a field for it).
    pub thinking_budget: Option<u32>,
    /// Continue the final (assistant) message instead of opening a new turn.
    pub continue_final: bool,
    /// `false`: ask the chat template not to think (`chat_template_kwargs.enable_thinking`,
    /// sent to vLLM, SGLang and llama.cpp only).
    pub thinking: bool,
    /// The exact texts the answer may be (answer requests only), in the dialect's field.
    pub choices: Option<&'a [String]>,
}

pub(crate) fn build_chat_body(dialect: Dialect, spec: &ChatBodySpec<'_>) -> Value {
    let mut m = stream_body(spec.model, spec.sampling, spec.stop);
    m.insert("messages".into(), json!(spec.messages));
    match dialect {
        // OpenAI-style hosted APIs: `max_tokens` is deprecated (and refused by reasoning
        // models) on the chat endpoint.
        Dialect::OpenAi => {
            m.insert("max_completion_tokens".into(), json!(spec.max_tokens));
            m.insert("stream_options".into(), json!({"include_usage": true}));
        }
        Dialect::Vllm => {
            m.insert("max_tokens".into(), json!(spec.max_tokens));
            m.insert(
                "stream_options".into(),
                json!({"include_usage": true, "continuous_usage_stats": true}),
            );
        }
        Dialect::LlamaCpp | Dialect::LlamaCppNative => {
            m.insert("max_tokens".into(), json!(spec.max_tokens));
            m.insert("cache_prompt".into(), json!(true));
            m.insert("stream_options".into(), json!({"include_usage": true}));
        }
        Dialect::SgLang => {
            m.insert("max_tokens".into(), json!(spec.max_tokens));
            m.insert("stream_options".into(), json!({"include_usage": true}));
        }
    }
    if let Some(b) = spec.thinking_budget {
        match dialect {
            Dialect::Vllm => {
                m.insert("thinking_token_budget".into(), json!(b));
            }
            Dialect::SgLang => {
                m.insert("custom_params".into(), json!({"thinking_budget": b}));
            }
            _ => {}
        }
    }
    if spec.continue_final {
        m.insert("continue_final_message".into(), json!(true));
        m.insert("add_generation_prompt".into(), json!(false));
    }
    if !spec.thinking && dialect != Dialect::OpenAi {
        m.insert(
            "chat_template_kwargs".into(),
            json!({"enable_thinking": false}),
        );
    }
    if let Some(texts) = spec.choices {
        insert_choices(dialect, &mut m, texts);
    }
    for (k, v) in &spec.sampling.extra {
        m.insert(k.clone(), v.clone());
    }
    Value::Object(m)
}

/// Why the server ended a choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finish {
    /// A stop sequence or end-of-sequence token.
    Stop,
    /// `max_tokens` reached.
    Length,
    /// Something else (`abort`, ...).
    Other,
}

/// One decoded stream chunk.
#[derive(Debug, Clone, Default)]
pub struct Delta {
    /// The chunk's text (completions: `text`; chat: the answer, `delta.content`).
    pub text: String,
    /// Chat: the thought's text (`delta.reasoning` or `delta.reasoning_content`).
    pub reasoning: String,
    /// Reasoning tokens reported by the server's usage
    /// (`usage.completion_tokens_details.reasoning_tokens`, or SGLang's
    /// `usage.reasoning_tokens`).
    pub reasoning_tokens: Option<u32>,
    /// The finish reason, on the last chunk.
    pub finish: Option<Finish>,
    /// Cumulative completion tokens reported by the server (usage / tokens_predicted).
    pub completion_tokens: Option<u32>,
    /// The completion id (`cmpl-...` / `chatcmpl-...`).
    pub id: Option<String>,
    /// llama.cpp `timings` object, verbatim.
    pub timings: Option<Value>,
    /// Native llama.cpp: `"stop": true` final chunk.
    pub native_final: bool,
}

#[derive(Deserialize)]
struct RawChunk<'a> {
    #[serde(borrow, default)]
    id: Option<Cow<'a, str>>,
    #[serde(borrow, default)]
    choices: Vec<RawChoice<'a>>,
    #[serde(default)]
    usage: Option<RawUsage>,
    #[serde(default)]
    timings: Option<Value>,
    // native llama.cpp
    #[serde(borrow, default)]
    content: Option<Cow<'a, str>>,
    #[serde(default)]
    stop: Option<bool>,
    #[serde(default)]
    tokens_predicted: Option<u32>,
    #[serde(borrow, default)]
    stop_type: Option<Cow<'a, str>>,
    // an error object inside the stream (vLLM, SGLang, llama.cpp send these); `null`
    // reads as `None`
    #[serde(default)]
    error: Option<Value>,
}

#[derive(Deserialize)]
struct RawChoice<'a> {
    #[serde(borrow, default)]
    text: Option<Cow<'a, str>>,
    #[serde(borrow, default)]
    delta: Option<RawDelta<'a>>,
    #[serde(borrow, default)]
    finish_reason: Option<Cow<'a, str>>,
}

#[derive(Deserialize)]
struct RawDelta<'a> {
    #[serde(borrow, default)]
    content: Option<Cow<'a, str>>,
    #[serde(borrow, default)]
    reasoning: Option<Cow<'a, str>>,
    #[serde(borrow, default)]
    reasoning_content: Option<Cow<'a, str>>,
}

#[derive(Deserialize)]
struct RawUsage {
    #[serde(default)]
    completion_tokens: Option<u32>,
    #[serde(default)]
    completion_tokens_details: Option<RawDetails>,
    #[serde(default)]
    reasoning_tokens: Option<u32>,
}

#[derive(Deserialize)]
struct RawDetails {
    #[serde(default)]
    reasoning_tokens: Option<u32>,
}

/// Why an event's data is not a chunk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChunkError {
    /// Not the JSON a chunk is (the reason, for a malformed-stream error).
    Malformed(String),
    /// The event is an error object (`{"error": ...}`): the server's code, type and
    /// message.
    Server(ApiError),
}

/// Decodes one event's data.
pub fn decode_chunk(dialect: Dialect, data: &str) -> Result<Delta, ChunkError> {
    let raw: RawChunk<'_> =
        serde_json::from_str(data).map_err(|e| ChunkError::Malformed(format!("bad JSON: {e}")))?;
    if let Some(err) = raw.error {
        return Err(ChunkError::Server(
            ApiError::from_value(&err).unwrap_or_else(|| ApiError {
                code: None,
                kind: None,
                message: crate::error::excerpt(&err.to_string(), 500),
            }),
        ));
    }
    let mut d = Delta {
        id: raw.id.map(Cow::into_owned),
        timings: raw.timings,
        ..Delta::default()
    };
    if dialect == Dialect::LlamaCppNative {
        if let Some(c) = raw.content {
            d.text = c.into_owned();
        }
        if raw.stop == Some(true) {
            d.native_final = true;
            d.finish = Some(match raw.stop_type.as_deref() {
                Some("limit") => Finish::Length,
                Some("eos") | Some("word") => Finish::Stop,
                _ => Finish::Other,
            });
            d.completion_tokens = raw.tokens_predicted;
        }
        return Ok(d);
    }
    if let Some(c) = raw.choices.into_iter().next() {
        if let Some(t) = c.text {
            d.text = t.into_owned();
        }
        if let Some(delta) = c.delta {
            if let Some(t) = delta.content {
                d.text = t.into_owned();
            }
            // Both spellings (vLLM: `reasoning`; SGLang, llama.cpp, older vLLM:
            // `reasoning_content`); a server that sent both would send the same text.
            if let Some(r) = delta.reasoning.or(delta.reasoning_content) {
                d.reasoning = r.into_owned();
            }
        }
        d.finish = c.finish_reason.map(|f| match f.as_ref() {
            "stop" => Finish::Stop,
            "length" => Finish::Length,
            _ => Finish::Other,
        });
    }
    if let Some(u) = raw.usage {
        d.completion_tokens = u.completion_tokens;
        d.reasoning_tokens = u
            .completion_tokens_details
            .and_then(|x| x.reasoning_tokens)
            .or(u.reasoning_tokens);
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ErrorCode;

    /// The JSON text of `key`'s number in `body`.
    fn number_text<'a>(body: &'a str, key: &str) -> &'a str {
        let at = body.find(&format!("\"{key}\":")).expect("key") + key.len() + 3;
        let rest = &body[at..];
        &rest[..rest.find([',', '}']).expect("end")]
    }

    #[test]
    fn vllm_body_always_has_max_tokens_and_usage_stats() {
        let s = Sampling::default();
        let stop = vec!["</think>".to_string()];
        let b = build_body(
            Dialect::Vllm,
            &BodySpec {
                prompt: "p",
                max_tokens: 77,
                stop: &stop,
                model: Some("m"),
                sampling: &s,
                server_budget: Some(ServerBudgetSpec {
                    tokens: 64,
                    think_start: "<think>",
                    think_end: "</think>",
                    message: "x",
                }),
                live_control: false,
                choices: None,
            },
        );
        assert_eq!(b["max_tokens"], 77);
        assert_eq!(b["stream_options"]["continuous_usage_stats"], true);
        assert_eq!(b["thinking_token_budget"], 64);
        assert_eq!(b["model"], "m");
        let n = build_body(
            Dialect::LlamaCppNative,
            &BodySpec {
                prompt: "p",
                max_tokens: 5,
                stop: &[],
                model: None,
                sampling: &s,
                server_budget: None,
                live_control: false,
                choices: None,
            },
        );
        assert_eq!(n["n_predict"], 5);
        let sg = build_body(
            Dialect::SgLang,
            &BodySpec {
                prompt: "p",
                max_tokens: 100,
                stop: &[],
                model: None,
                sampling: &s,
                server_budget: Some(ServerBudgetSpec {
                    tokens: 64,
                    think_start: "<think>",
                    think_end: "</think>",
                    message: "x",
                }),
                live_control: false,
                choices: None,
            },
        );
        assert_eq!(sg["custom_params"]["thinking_budget"], 64);
        assert!(Dialect::SgLang.supports(ThinkEnd::ServerBudget));
        assert!(!Dialect::SgLang.supports(ThinkEnd::LiveControl));
        assert!(n.get("max_tokens").is_none());
        assert!(n.get("stop").is_none());
    }

    #[test]
    fn decodes_openai_vllm_and_native_chunks() {
        let d = decode_chunk(
            Dialect::Vllm,
            r#"{"id":"cmpl-1","choices":[{"index":0,"text":"a\nb","finish_reason":null}],"usage":{"prompt_tokens":3,"completion_tokens":2,"total_tokens":5}}"#,
        )
        .unwrap();
        assert_eq!(d.text, "a\nb");
        assert_eq!(d.completion_tokens, Some(2));
        assert_eq!(d.id.as_deref(), Some("cmpl-1"));
        let d = decode_chunk(
            Dialect::OpenAi,
            r#"{"choices":[{"text":"","finish_reason":"length"}]}"#,
        )
        .unwrap();
        assert_eq!(d.finish, Some(Finish::Length));
        let d = decode_chunk(
            Dialect::LlamaCppNative,
            r#"{"content":"","stop":true,"stop_type":"limit","tokens_predicted":9,"timings":{"predicted_n":9}}"#,
        )
        .unwrap();
        assert!(d.native_final);
        assert_eq!(d.finish, Some(Finish::Length));
        assert_eq!(d.completion_tokens, Some(9));
        assert!(matches!(
            decode_chunk(Dialect::OpenAi, "{nope"),
            Err(ChunkError::Malformed(r)) if r.starts_with("bad JSON")
        ));
    }

    #[test]
    fn an_error_event_is_the_servers_code_type_and_message() {
        // vLLM / SGLang / newer llama.cpp: a numeric code.
        let e = decode_chunk(
            Dialect::Vllm,
            r#"{"error":{"object":"error","message":"out of KV cache","type":"InternalServerError","param":null,"code":500}}"#,
        )
        .unwrap_err();
        assert_eq!(
            e,
            ChunkError::Server(ApiError {
                code: Some(ErrorCode::Number(500)),
                kind: Some("InternalServerError".into()),
                message: "out of KV cache".into(),
            })
        );
        // OpenAI: a string code, kept as given.
        let e = decode_chunk(
            Dialect::OpenAi,
            r#"{"error":{"message":"too long","type":"invalid_request_error","code":"context_length_exceeded"}}"#,
        )
        .unwrap_err();
        assert!(matches!(
            e,
            ChunkError::Server(ApiError { code: Some(ErrorCode::Text(ref c)), .. }) if c == "context_length_exceeded"
        ));
        // A bare string, and an object without the usual members.
        assert_eq!(
            decode_chunk(Dialect::LlamaCpp, r#"{"error":"slot unavailable"}"#).unwrap_err(),
            ChunkError::Server(ApiError {
                code: None,
                kind: None,
                message: "slot unavailable".into(),
            })
        );
        assert!(matches!(
            decode_chunk(Dialect::LlamaCpp, r#"{"error":{"detail":"x"}}"#).unwrap_err(),
            ChunkError::Server(ApiError { ref message, .. }) if message.contains("detail")
        ));
        // `"error": null` is no error.
        assert!(
            decode_chunk(
                Dialect::OpenAi,
                r#"{"choices":[{"text":"a"}],"error":null}"#
            )
            .is_ok()
        );
    }

    #[test]
    fn decodes_chat_chunks_in_both_reasoning_spellings_and_usage_details() {
        let d = decode_chunk(
            Dialect::Vllm,
            r#"{"id":"chatcmpl-1","choices":[{"index":0,"delta":{"reasoning":" so"},"finish_reason":null}]}"#,
        )
        .unwrap();
        assert_eq!((d.reasoning.as_str(), d.text.as_str()), (" so", ""));
        let d = decode_chunk(
            Dialect::SgLang,
            r#"{"choices":[{"index":0,"delta":{"role":"assistant","reasoning_content":" we","content":null}}]}"#,
        )
        .unwrap();
        assert_eq!((d.reasoning.as_str(), d.text.as_str()), (" we", ""));
        let d = decode_chunk(
            Dialect::LlamaCpp,
            r#"{"choices":[{"index":0,"delta":{"content":"Action:"}}]}"#,
        )
        .unwrap();
        assert_eq!((d.reasoning.as_str(), d.text.as_str()), ("", "Action:"));
        // OpenAI / newer llama.cpp usage details, and SGLang's own field.
        let d = decode_chunk(
            Dialect::OpenAi,
            r#"{"choices":[],"usage":{"prompt_tokens":5,"completion_tokens":30,"total_tokens":35,"completion_tokens_details":{"reasoning_tokens":22}}}"#,
        )
        .unwrap();
        assert_eq!(
            (d.completion_tokens, d.reasoning_tokens),
            (Some(30), Some(22))
        );
        let d = decode_chunk(
            Dialect::SgLang,
            r#"{"choices":[],"usage":{"completion_tokens":30,"reasoning_tokens":21}}"#,
        )
        .unwrap();
        assert_eq!(d.reasoning_tokens, Some(21));
        let d = decode_chunk(
            Dialect::Vllm,
            r#"{"choices":[],"usage":{"completion_tokens":30,"completion_tokens_details":null}}"#,
        )
        .unwrap();
        assert_eq!(d.reasoning_tokens, None);
    }

    #[test]
    fn chat_bodies_per_dialect() {
        let s = Sampling::default();
        let msgs = [
            ChatMessage {
                role: "user",
                content: "u".into(),
            },
            ChatMessage {
                role: "assistant",
                content: "<think>\nx\n</think>\n\nAction:".into(),
            },
        ];
        let body = |d: Dialect, budget: Option<u32>, cont: bool, thinking: bool| {
            build_chat_body(
                d,
                &ChatBodySpec {
                    messages: &msgs,
                    max_tokens: 9,
                    stop: &[],
                    model: None,
                    sampling: &s,
                    thinking_budget: budget,
                    continue_final: cont,
                    thinking,
                    choices: None,
                },
            )
        };
        let v = body(Dialect::Vllm, Some(64), true, true);
        assert_eq!(v["thinking_token_budget"], 64);
        assert_eq!(v["continue_final_message"], true);
        assert_eq!(v["add_generation_prompt"], false);
        assert_eq!(v["stream_options"]["include_usage"], true);
        assert_eq!(v["messages"][1]["role"], "assistant");
        assert!(v.get("prompt").is_none() && v.get("chat_template_kwargs").is_none());
        let v = body(Dialect::SgLang, Some(64), false, false);
        assert_eq!(v["custom_params"]["thinking_budget"], 64);
        assert_eq!(v["chat_template_kwargs"]["enable_thinking"], false);
        assert!(v.get("continue_final_message").is_none());
        let v = body(Dialect::OpenAi, Some(64), false, false);
        assert_eq!(v["max_completion_tokens"], 9);
        assert!(v.get("max_tokens").is_none() && v.get("chat_template_kwargs").is_none());
        assert!(v.get("thinking_token_budget").is_none());
        let v = body(Dialect::LlamaCpp, Some(64), true, true);
        assert!(v.get("thinking_token_budget").is_none() && v.get("custom_params").is_none());
        assert_eq!(v["max_tokens"], 9);
        assert_eq!(Dialect::LlamaCpp.chat_budget_field(), None);
        assert_eq!(Endpoint::parse("chat"), Some(Endpoint::Chat));
        assert_eq!(Endpoint::default(), Endpoint::Completions);
    }

    #[test]
    fn answer_choices_go_into_each_dialects_field() {
        let s = Sampling::default();
        let texts = vec![" a(\"x\")".to_string(), " b".to_string()];
        let body = |d: Dialect, choices: Option<&[String]>| {
            build_body(
                d,
                &BodySpec {
                    prompt: "p",
                    max_tokens: 30,
                    stop: &[],
                    model: None,
                    sampling: &s,
                    server_budget: None,
                    live_control: false,
                    choices,
                },
            )
        };
        for d in [Dialect::LlamaCpp, Dialect::LlamaCppNative] {
            assert_eq!(
                body(d, Some(&texts))["grammar"],
                r#"root ::= " a(\"x\")" | " b""#
            );
        }
        assert_eq!(
            body(Dialect::Vllm, Some(&texts))["structured_outputs"],
            json!({"choice": [" a(\"x\")", " b"]})
        );
        assert_eq!(
            body(Dialect::SgLang, Some(&texts))["regex"],
            r#" a\("x"\)| b"#
        );
        let generic = body(Dialect::OpenAi, Some(&texts));
        let none = body(Dialect::Vllm, None);
        for b in [&generic, &none] {
            for k in ["grammar", "structured_outputs", "regex"] {
                assert!(b.get(k).is_none(), "{k} in {b}");
            }
        }
        let chat = build_chat_body(
            Dialect::LlamaCpp,
            &ChatBodySpec {
                messages: &[],
                max_tokens: 30,
                stop: &[],
                model: None,
                sampling: &s,
                thinking_budget: None,
                continue_final: true,
                thinking: true,
                choices: Some(&texts),
            },
        );
        assert_eq!(
            chat["grammar"],
            body(Dialect::LlamaCpp, Some(&texts))["grammar"]
        );
    }

    #[test]
    fn sampling_goes_out_as_the_decimals_given() {
        let mut s = Sampling::default();
        let body = |s: &Sampling| {
            serde_json::to_string(&build_body(
                Dialect::Vllm,
                &BodySpec {
                    prompt: "p",
                    max_tokens: 1,
                    stop: &[],
                    model: None,
                    sampling: s,
                    server_budget: None,
                    live_control: false,
                    choices: None,
                },
            ))
            .unwrap()
        };
        let b = body(&s);
        assert_eq!(number_text(&b, "temperature"), "0.6", "{b}");
        assert_eq!(number_text(&b, "top_p"), "0.95", "{b}");
        s.temperature = 0.7;
        s.top_p = 0.8;
        let b = body(&s);
        assert_eq!(number_text(&b, "temperature"), "0.7", "{b}");
        assert_eq!(number_text(&b, "top_p"), "0.8", "{b}");
    }
}
