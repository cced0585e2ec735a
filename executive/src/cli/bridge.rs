//! `pace think` (one budgeted thought against any server, by hand) and
//! `pace serve-synthetic` (the synthetic reasoning server on a port).

use clap::Args;
use pace_llm_bridge::synthetic::{PromptListOracle, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{
    ChatAnswer, Delimiters, Dialect, Endpoint, EventKind, Oracle, ServerConfig, Session, Template,
    ThinkEnd, ThinkOutcome, ThinkRequest,
};
use std::io::Write;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One budgeted thought against an OpenAI-compatible server.
#[derive(Debug, Args)]
pub struct ThinkArgs {
    /// Base URL of the server, e.g. http://127.0.0.1:8000 (without /v1).
    #[arg(long)]
    pub server: String,
    /// Server dialect: vllm, llamacpp, llamacpp-native, sglang or openai.
    #[arg(long, default_value = "openai")]
    pub dialect: String,
    /// Endpoint: completions (the --template is applied by the bridge) or chat
    /// (/v1/chat/completions: the server's template and reasoning parser; --template only
    /// says whether to think, plain = no).
    #[arg(long, default_value = "completions")]
    pub endpoint: String,
    /// Chat endpoint: how the answer follows a cut thought: auto (assistant-prefix
    /// continuation where the dialect has it, else the fallback), continue or fallback.
    #[arg(long, default_value = "auto")]
    pub chat_answer: String,
    /// Chat template applied to the prompt file: chatml (Qwen3, thinking opened),
    /// deepseek (R1 style, thinking opened) or plain (no thinking).
    #[arg(long, default_value = "chatml")]
    pub template: String,
    /// File holding the user message.
    #[arg(long)]
    pub prompt_file: std::path::PathBuf,
    /// Optional file holding a system message.
    #[arg(long)]
    pub system_file: Option<std::path::PathBuf>,
    /// Hard budget in thinking tokens.
    #[arg(long)]
    pub hard_budget: u32,
    /// Cut the thought this many milliseconds after the start.
    #[arg(long)]
    pub deadline_ms: Option<u64>,
    /// Answer reserve (max_tokens of the answer).
    #[arg(long, default_value_t = 30)]
    pub c_output: u32,
    /// How the thought is ended: portable, server-budget (vLLM thinking_token_budget,
    /// llama.cpp reasoning_budget_tokens) or live-control (llama.cpp reasoning_end).
    #[arg(long, default_value = "portable")]
    pub think_end: String,
    /// Stop sequence of the answer (repeatable), e.g. --answer-stop '\n'.
    #[arg(long)]
    pub answer_stop: Vec<String>,
    /// `model` field of the requests.
    #[arg(long)]
    pub model: Option<String>,
    /// Environment variable holding an API key (sent as a Bearer token, never printed).
    #[arg(long)]
    pub api_key_env: Option<String>,
    /// Sampling temperature.
    #[arg(long, default_value_t = 0.6)]
    pub temperature: f64,
    /// Sampling seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the outcome as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Echo the streamed text to stderr as it arrives.
    #[arg(long)]
    pub stream: bool,
}

/// Runs `pace think`.
pub fn think(a: ThinkArgs) -> ExitCode {
    match think_inner(a) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pace think: {e}");
            ExitCode::FAILURE
        }
    }
}

fn think_inner(a: ThinkArgs) -> Result<ExitCode, String> {
    let dialect =
        Dialect::parse(&a.dialect).ok_or_else(|| format!("unknown dialect {}", a.dialect))?;
    let template =
        Template::parse(&a.template).ok_or_else(|| format!("unknown template {}", a.template))?;
    let think_end = match a.think_end.as_str() {
        "portable" => ThinkEnd::Portable,
        "server-budget" | "server_budget" => ThinkEnd::ServerBudget,
        "live-control" | "live_control" => ThinkEnd::LiveControl,
        other => return Err(format!("unknown --think-end {other}")),
    };
    let user = std::fs::read_to_string(&a.prompt_file)
        .map_err(|e| format!("cannot read {}: {e}", a.prompt_file.display()))?;
    let system = match &a.system_file {
        Some(p) => Some(
            std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?,
        ),
        None => None,
    };
    let mut cfg = ServerConfig::new(a.server.clone(), dialect);
    cfg.think_end = think_end;
    endpoint_options(&a, &mut cfg)?;
    cfg.model = a.model.clone();
    cfg.api_key_env = a.api_key_env.clone();
    let mut session = Session::new(cfg).map_err(|e| e.to_string())?;
    let delims = Delimiters::default();
    let mut req = ThinkRequest::from_template(
        template,
        system.as_deref(),
        user.trim_end(),
        &delims,
        a.hard_budget,
    );
    req.c_output = a.c_output;
    req.answer_stop = a.answer_stop.iter().map(|s| unescape(s)).collect();
    req.sampling.temperature = a.temperature;
    req.sampling.seed = a.seed;
    req.deadline = a
        .deadline_ms
        .map(|d| Instant::now() + Duration::from_millis(d));
    let stream = a.stream;
    let mut last_kind = None;
    let result = session.think_with(&req, &mut |ev| {
        if stream {
            let mut e = std::io::stderr().lock();
            if last_kind != Some(ev.kind) {
                let _ = write!(
                    e,
                    "{}",
                    if ev.kind == EventKind::Thinking {
                        "\n[thinking] "
                    } else {
                        "\n[answer] "
                    }
                );
                last_kind = Some(ev.kind);
            }
            let _ = write!(e, "{}", ev.text);
            let _ = e.flush();
        }
    });
    if stream {
        eprintln!();
    }
    match result {
        Ok(out) => {
            if a.json {
                println!("{}", outcome_json(&out, dialect, template));
            } else {
                println!(
                    "stop reason:     {:?} (ended by {:?})",
                    out.stop_reason, out.ended_by
                );
                println!(
                    "thinking tokens: {} ({:?})",
                    out.thinking_tokens, out.token_source
                );
                println!("answer:          {}", out.answer.trim());
                let t = &out.timings;
                println!(
                    "timings:         ttft {:?} ms, thinking {:.1} ms, cut latency {:?} us, cut->answer {:?} ms, answer {:.1} ms, total {:.1} ms",
                    t.ttft_ms,
                    t.thinking_ms,
                    t.cut_latency_us,
                    t.cut_to_first_answer_token_ms,
                    t.answer_ms,
                    t.total_ms
                );
                if let Some(tps) = out.tokens_per_s {
                    println!("decode rate:     {tps:.1} tokens/s");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            if a.json {
                println!(
                    "{}",
                    serde_json::json!({"ok": false, "error": e.to_string(), "error_debug": format!("{e:?}")})
                );
                Ok(ExitCode::FAILURE)
            } else {
                Err(e.to_string())
            }
        }
    }
}

/// `--endpoint` and `--chat-answer` into `cfg`.
fn endpoint_options(a: &ThinkArgs, cfg: &mut ServerConfig) -> Result<(), String> {
    cfg.endpoint = Endpoint::parse(&a.endpoint)
        .ok_or_else(|| format!("unknown --endpoint {} (completions or chat)", a.endpoint))?;
    cfg.chat_answer = match a.chat_answer.as_str() {
        "auto" => ChatAnswer::Auto,
        "continue" => ChatAnswer::Continue,
        "fallback" => ChatAnswer::Fallback,
        other => {
            return Err(format!(
                "unknown --chat-answer {other} (auto, continue or fallback)"
            ));
        }
    };
    Ok(())
}

/// The `--json` object: the outcome plus `ok`, `dialect` and `template`.
fn outcome_json(out: &ThinkOutcome, dialect: Dialect, template: Template) -> serde_json::Value {
    let mut v = serde_json::to_value(out).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("ok".into(), true.into());
        o.insert(
            "dialect".into(),
            serde_json::to_value(dialect).unwrap_or_default(),
        );
        o.insert(
            "template".into(),
            serde_json::to_value(template).unwrap_or_default(),
        );
    }
    v
}

fn unescape(s: &str) -> String {
    s.replace("\\n", "\n").replace("\\t", "\t")
}

/// The synthetic reasoning server. Its oracle is by default the Robotouille planner on the
/// instance `--task`/`--seed` ([`crate::oracle::RobotouilleOracle`]: the observation in the
/// prompt is parsed and planned on); `--oracle prompt-list` selects the prompt-list oracle
/// (no planner: the first action of the prompt's `Valid Actions:` block is "right").
#[derive(Debug, Args)]
pub struct ServeSyntheticArgs {
    /// Port to listen on (0: any free port, printed at start).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Address to bind (loopback by default).
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Robotouille task the oracle plans on.
    #[arg(long, default_value = "synchronous/0_cheese_sandwich")]
    pub task: String,
    /// Instance seed of the task; also the seed of every draw unless `--draw-seed` is given.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Seed of the model's random draws (default: `--seed`).
    #[arg(long)]
    pub draw_seed: Option<u64>,
    /// Oracle: `robotouille` (the simulator's planner) or `prompt-list` (no planner).
    #[arg(long, default_value = "robotouille")]
    pub oracle: String,
    /// Model profile: `demo` (a stronger simulated reasoner), `paper` (fitted to the
    /// paper's tables) or a TOML file of parameters on top of one (`base`, `name` and
    /// any model parameter: llm-bridge/SYNTHETIC.md); the options below override its
    /// values.
    #[arg(long, default_value = "demo")]
    pub profile: String,
    /// Decode rate in tokens/s (0: as fast as possible).
    #[arg(long, default_value_t = 150.0)]
    pub tokens_per_s: f64,
    /// Fixed time to first token in ms (default: the profile's; 60 ms for `demo`).
    #[arg(long)]
    pub ttft_ms: Option<u64>,
    /// Median wanted thinking length in tokens.
    #[arg(long)]
    pub think_median: Option<f64>,
    /// Serve `POST /admin/faults` (JSON: `http_status`, `malformed_after`,
    /// `slow_first_token_ms`, `stall_after_tokens` + `stall_ms`, `drop_after`,
    /// `end_without_done_after`; `{}` clears): a fault campaign switches this server's
    /// faults from another process (`pace soak --faults`).
    #[arg(long)]
    pub admin: bool,
    /// Wall seconds per nominal second, as `pace run --time-scale`: the decode rate
    /// (--tokens-per-s, nominal), the prefill rate and the profile's time to first token
    /// are scaled with it, so a client at the same scale sees the timing `pace run`'s
    /// in-process server gives. `--ttft-ms` stays wall time.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
}

/// Runs `pace serve-synthetic` until killed.
pub fn serve_synthetic(a: ServeSyntheticArgs) -> ExitCode {
    if !(a.tokens_per_s.is_finite() && a.tokens_per_s >= 0.0) {
        eprintln!(
            "pace serve-synthetic: --tokens-per-s must be >= 0 (got {})",
            a.tokens_per_s
        );
        return ExitCode::FAILURE;
    }
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        eprintln!(
            "pace serve-synthetic: --time-scale must be > 0 (got {})",
            a.time_scale
        );
        return ExitCode::FAILURE;
    }
    // 0 (as fast as possible) is the server's own setting, not a model parameter.
    let params = match crate::episode::model_params(&a.profile, 150.0) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("pace serve-synthetic: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut cfg = SyntheticConfig {
        addr: format!("{}:{}", a.host, a.port),
        tokens_per_s: a.tokens_per_s / a.time_scale,
        admin: a.admin,
        ..params.config(a.draw_seed.unwrap_or(a.seed), a.time_scale)
    };
    if let Some(ms) = a.ttft_ms {
        cfg.ttft_base = Duration::from_millis(ms);
    }
    if let Some(m) = a.think_median {
        cfg.think_median_tokens = m;
    }
    let (oracle, oracle_name): (Arc<dyn Oracle>, String) = match a.oracle.as_str() {
        "robotouille" => match crate::oracle::RobotouilleOracle::load(&a.task, a.seed) {
            Ok(o) => (
                Arc::new(o),
                format!("Robotouille planner on {} seed {}", a.task, a.seed),
            ),
            Err(e) => {
                eprintln!("pace serve-synthetic: {e}");
                return ExitCode::FAILURE;
            }
        },
        "prompt-list" => (
            Arc::new(PromptListOracle),
            "prompt-list oracle (no planner)".to_string(),
        ),
        other => {
            eprintln!("pace serve-synthetic: unknown --oracle {other} (robotouille, prompt-list)");
            return ExitCode::FAILURE;
        }
    };
    match SyntheticServer::start(cfg.clone(), oracle) {
        Ok(server) => {
            eprintln!(
                "pace serve-synthetic: listening on {} (model {}, profile {}, {} tok/s, seed {}; oracle: {oracle_name}{})",
                server.url(),
                cfg.model_name,
                params.profile,
                cfg.tokens_per_s,
                cfg.seed,
                if cfg.admin {
                    "; POST /admin/faults on"
                } else {
                    ""
                }
            );
            server.wait();
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("pace serve-synthetic: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_outcome_has_the_documented_fields() {
        let cfg = SyntheticConfig {
            tokens_per_s: 0.0,
            ..SyntheticConfig::default()
        };
        let server = SyntheticServer::start(cfg, Arc::new(PromptListOracle)).expect("server");
        let mut session =
            Session::new(ServerConfig::new(server.url(), Dialect::Vllm)).expect("session");
        let user = "Valid Actions:\nmove(robot1, table1)\npick(robot1, lettuce1)\n\nAnswer.";
        let prompt = Template::ChatMl.apply(None, user, &Delimiters::default());
        let out = session
            .think(&ThinkRequest::new(prompt, 12))
            .expect("think");
        let v = outcome_json(&out, Dialect::Vllm, Template::ChatMl);
        assert_eq!(v["ok"], true);
        assert_eq!(v["stop_reason"], "hard_budget");
        assert_eq!(v["thinking_tokens"], 12);
        assert_eq!(v["token_source"], "usage");
        assert_eq!(v["dialect"], "vllm");
        assert_eq!(v["template"], "chatml");
        assert!(
            v["answer"]
                .as_str()
                .is_some_and(|a| a.starts_with("Action: "))
        );
        for t in ["ttft_ms", "thinking_ms", "answer_ms", "total_ms"] {
            assert!(v["timings"][t].is_number(), "{t}: {v}");
        }
        assert_eq!(unescape("a\\nb"), "a\nb");
    }

    #[test]
    fn think_over_the_chat_endpoint() {
        use clap::{Args as _, FromArgMatches as _};
        let server = SyntheticServer::start(
            SyntheticConfig {
                tokens_per_s: 0.0,
                ..SyntheticConfig::default()
            },
            Arc::new(PromptListOracle),
        )
        .expect("server");
        let parse = |extra: &[&str]| {
            let url = server.url();
            let mut argv = vec!["think", "--server", &url, "--dialect", "vllm"];
            argv.extend(["--prompt-file", "p.txt", "--hard-budget", "12"]);
            argv.extend(extra);
            let m = ThinkArgs::augment_args(clap::Command::new("think"))
                .try_get_matches_from(argv)
                .expect("parses");
            ThinkArgs::from_arg_matches(&m).expect("args")
        };
        let mut cfg = ServerConfig::new(server.url(), Dialect::Vllm);
        endpoint_options(&parse(&[]), &mut cfg).expect("defaults");
        assert_eq!(
            (cfg.endpoint, cfg.chat_answer),
            (Endpoint::Completions, ChatAnswer::Auto)
        );
        endpoint_options(
            &parse(&["--endpoint", "chat", "--chat-answer", "fallback"]),
            &mut cfg,
        )
        .expect("chat");
        assert_eq!(
            (cfg.endpoint, cfg.chat_answer),
            (Endpoint::Chat, ChatAnswer::Fallback)
        );
        assert!(endpoint_options(&parse(&["--endpoint", "x"]), &mut cfg).is_err());
        let mut session = Session::new(cfg).expect("session");
        let user = "Valid Actions:\nmove(robot1, table1)\npick(robot1, lettuce1)\n\nAnswer.";
        let req =
            ThinkRequest::from_template(Template::ChatMl, None, user, &Delimiters::default(), 12);
        let v = outcome_json(
            &session.think(&req).expect("think"),
            Dialect::Vllm,
            Template::ChatMl,
        );
        assert_eq!(v["endpoint"], "chat");
        assert_eq!(v["thinking_tokens"], 12);
        assert_eq!(v["token_source"], "usage_completion");
        assert_eq!(v["chat_answer"], "fallback");
        assert_eq!(server.stats().log[0].endpoint, "chat");
    }

    #[test]
    fn serve_synthetic_with_the_robotouille_oracle_answers_the_planned_action() {
        let oracle = crate::oracle::RobotouilleOracle::load("synchronous/0_cheese_sandwich", 42)
            .expect("oracle");
        let p = oracle.problem().clone();
        let s = p.initial_state();
        let best = p.action_text(
            &pace_sim::plan::FastPlanner::new(&p)
                .next_action(&s)
                .unwrap()
                .unwrap(),
        );
        let cfg = SyntheticConfig {
            tokens_per_s: 0.0,
            p_floor: 1.0,
            p_ceil: 1.0,
            invalid_share: 0.0,
            ..SyntheticConfig::default()
        };
        let server = SyntheticServer::start(cfg, Arc::new(oracle)).expect("server");
        let mut session =
            Session::new(ServerConfig::new(server.url(), Dialect::Vllm)).expect("session");
        let user = format!("Observation:\n{}\n\nAnswer.", p.observation_text(&s));
        let prompt = Template::ChatMl.apply(None, &user, &Delimiters::default());
        let out = session
            .think(&ThinkRequest::new(prompt, 20))
            .expect("think");
        assert_eq!(
            pace_llm_bridge::oracle::parse_action(&out.answer),
            Some(best.as_str())
        );
    }
}
