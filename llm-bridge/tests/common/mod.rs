//! Checks shared by the synthetic-server and the real-server (llama-server) suites: the
//! same assertions run against both.
#![allow(dead_code)]

use pace_llm_bridge::oracle::valid_actions_block;
use pace_llm_bridge::synthetic::{SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{
    Delimiters, Dialect, Endpoint, EventKind, Oracle, OracleError, OracleReply, Phase, PlanStep,
    ServerConfig, Session, StopReason, Template, ThinkError, ThinkRequest, TokenSource,
};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A test oracle for a small observation format of our own: the prompt lists the valid
/// actions after `Valid Actions:` and names the planner's choice on a line
/// `Planner: <action>` (what the executive's simulator oracle would compute).
#[derive(Debug, Default)]
pub struct TestOracle;

impl Oracle for TestOracle {
    fn consult(&self, prompt: &str) -> Result<OracleReply, OracleError> {
        let valid = valid_actions_block(prompt);
        let best = prompt
            .lines()
            .find_map(|l| {
                l.trim()
                    .strip_prefix("Planner:")
                    .map(|s| s.trim().to_string())
            })
            .ok_or_else(|| OracleError("no Planner: line".into()))?;
        if !valid.contains(&best) {
            return Err(OracleError(format!("planner action {best} is not valid")));
        }
        Ok(OracleReply {
            best_action: best,
            valid_actions: valid,
        })
    }

    /// The plan: every `Planner:` line in order; the valid actions at each step are the
    /// prompt's list, with that step's action added when it is not in it.
    fn plan(&self, prompt: &str) -> Result<Vec<PlanStep>, OracleError> {
        let valid = valid_actions_block(prompt);
        let steps: Vec<PlanStep> = prompt
            .lines()
            .filter_map(|l| l.trim().strip_prefix("Planner:"))
            .map(|a| {
                let action = a.trim().to_string();
                let mut valid_actions = valid.clone();
                if !valid_actions.contains(&action) {
                    valid_actions.push(action.clone());
                }
                PlanStep {
                    action,
                    valid_actions,
                }
            })
            .collect();
        if steps.is_empty() {
            return Err(OracleError("no Planner: line".into()));
        }
        Ok(steps)
    }
}

/// An in-process synthetic server for the suites: 400 tokens/s, 5 ms base time to first
/// token, the [`TestOracle`]; `f` adjusts the config.
pub fn server(f: impl FnOnce(&mut SyntheticConfig)) -> SyntheticServer {
    let mut cfg = SyntheticConfig {
        tokens_per_s: 400.0,
        ttft_base: Duration::from_millis(5),
        ..SyntheticConfig::default()
    };
    f(&mut cfg);
    SyntheticServer::start(cfg, Arc::new(TestOracle)).expect("start")
}

/// A plan request in that format: `steps` planner lines and the plan instruction.
pub fn plan_message(step: u32, steps: u32) -> String {
    let mut s = format!("Step {step}. You are a robot in a kitchen.\n");
    let actions = [
        "move(robot1, table1, stove1)",
        "pick(robot1, lettuce1)",
        "cut(robot1, lettuce1, board1)",
        "place(robot1, lettuce1, table2)",
    ];
    for i in 0..steps {
        s.push_str(&format!(
            "Planner: {}\n",
            actions[(i as usize + step as usize) % 4]
        ));
    }
    s.push_str("Valid Actions:\nmove(robot1, table1, stove1)\npick(robot1, lettuce1)\ncut(robot1, lettuce1, board1)\n\nReply with the complete plan: a line `Plan:`, then one action per line.");
    s
}

/// A user message in that format.
pub fn user_message(step: u32) -> String {
    format!(
        "Step {step}. You are a robot in a kitchen.\nPlanner: pick(robot1, lettuce1)\nValid Actions:\nmove(robot1, table1, stove1)\npick(robot1, lettuce1)\ncut(robot1, lettuce1, board1)\n\nThink, then answer with one line `Action: <one valid action>`."
    )
}

/// What a suite runs against.
#[derive(Debug, Clone)]
pub struct Target {
    pub url: String,
    pub dialect: Dialect,
    /// Extra sampling fields (e.g. `ignore_eos` for the tiny real model so it does not end
    /// a thought on its own during timing checks).
    pub extra: serde_json::Map<String, serde_json::Value>,
    /// Completions (the bridge's template) or chat (the server's).
    pub endpoint: Endpoint,
}

impl Target {
    pub fn config(&self) -> ServerConfig {
        let mut c = ServerConfig::new(self.url.clone(), self.dialect);
        c.endpoint = self.endpoint;
        c
    }

    pub fn session(&self) -> Session {
        Session::new(self.config()).expect("session")
    }

    /// How a thought the bridge cut at its budget is counted: the thinking request's
    /// usage (completions), vLLM's continuous usage (chat), else the chunks (chat: the
    /// stream is closed before its usage chunk).
    pub fn cut_source(&self) -> TokenSource {
        match (self.endpoint, self.dialect) {
            (Endpoint::Completions, _) => TokenSource::Usage,
            (Endpoint::Chat, Dialect::Vllm) => TokenSource::UsageCompletion,
            (Endpoint::Chat, _) => TokenSource::Chunks,
        }
    }

    pub fn request(&self, hard: u32) -> ThinkRequest {
        let mut r = ThinkRequest::from_template(
            Template::ChatMl,
            None,
            &user_message(1),
            &Delimiters::default(),
            hard,
        );
        r.c_output = 12;
        r.sampling.temperature = 0.0;
        r.sampling.seed = Some(7);
        r.sampling.extra = self.extra.clone();
        r
    }
}

/// One short thought on the request's prompt, so the server's prefix cache holds it and
/// the timed thought starts decoding soon (prefill is slow on a shared CPU).
pub fn warm_up(s: &mut Session, t: &Target) {
    s.think(&t.request(1)).expect("warm-up think");
}

/// Streaming works: every chunk reaches the callback as it arrives, and the token count
/// equals the server's `usage`.
pub fn check_streaming_counts_match_usage(t: &Target) {
    let mut s = t.session();
    let req = t.request(24);
    let mut think_events = 0u32;
    let mut answer_events = 0u32;
    let mut last_at: Option<Instant> = None;
    let mut monotonic = true;
    let mut running_ok = true;
    let out = s
        .think_with(&req, &mut |ev| {
            if let Some(p) = last_at {
                monotonic &= ev.at >= p;
            }
            last_at = Some(ev.at);
            match ev.kind {
                EventKind::Thinking => {
                    think_events += 1;
                    running_ok &= ev.tokens == think_events;
                }
                EventKind::Answer => answer_events += 1,
            }
        })
        .expect("think");
    assert!(monotonic && running_ok);
    assert_eq!(out.token_source, t.cut_source(), "{out:?}");
    assert_eq!(out.endpoint, t.endpoint);
    assert_eq!(out.thinking_tokens, 24, "{out:?}");
    assert_eq!(out.thinking_chunks, think_events);
    assert_eq!(
        out.thinking_chunks, out.thinking_tokens,
        "one token per chunk: {out:?}"
    );
    assert!(answer_events >= 1);
    assert!(!out.answer.trim().is_empty());
    assert!(out.timings.ttft_ms.is_some());
    assert!(out.tokens_per_s.is_some_and(|v| v > 0.0));
    assert_eq!(s.speed().snapshot().samples, 1);
}

/// A hard budget of N tokens yields exactly N thinking tokens.
pub fn check_hard_budget_exact(t: &Target, budgets: &[u32]) {
    let mut s = t.session();
    for &n in budgets {
        let out = s.think(&t.request(n)).expect("think");
        assert_eq!(
            out.stop_reason,
            StopReason::HardBudget,
            "budget {n}: {out:?}"
        );
        assert_eq!(out.thinking_tokens, n, "budget {n}: {out:?}");
        assert_eq!(out.thinking_chunks, n, "budget {n}: {out:?}");
        assert_eq!(out.token_source, t.cut_source(), "budget {n}: {out:?}");
        assert!(out.answer_tokens >= 1 && out.answer_tokens <= 12, "{out:?}");
    }
}

/// A deadline cut ends the thought, not before the deadline, and the answer phase returns
/// text. (How soon after the deadline is measured in `bench/`, not asserted here.) A CPU
/// server on a loaded machine may not stream a token before a short deadline; such a cut,
/// before the first token, is legitimate, so the deadline doubles (up to 8x) until one
/// attempt cuts a thought that had started.
pub fn check_deadline_cut(t: &Target, after: Duration) {
    let mut s = t.session();
    warm_up(&mut s, t);
    let mut cut_mid_thought = None;
    for attempt in 0..4u32 {
        let after = after * 2u32.pow(attempt);
        let mut req = t.request(3000);
        let t0 = Instant::now();
        req.deadline = Some(t0 + after);
        let out = s.think(&req).expect("think");
        assert_eq!(out.stop_reason, StopReason::DeadlineCut, "{out:?}");
        let thinking = Duration::from_secs_f64(out.timings.thinking_ms / 1e3);
        assert!(
            thinking + Duration::from_millis(2) >= after,
            "ended before the deadline: {out:?}"
        );
        assert!(out.timings.cut_latency_us.is_some(), "{out:?}");
        assert!(out.thinking_tokens < 3000, "{out:?}");
        assert!(!out.answer.trim().is_empty(), "{out:?}");
        assert!(out.timings.cut_to_first_answer_token_ms.is_some());
        if out.thinking_tokens > 0 {
            cut_mid_thought = Some(out);
            break;
        }
    }
    assert!(
        cut_mid_thought.is_some(),
        "no thinking token within 8x the deadline {after:?}"
    );
}

/// Another thread's `Cutter::cut` ends the thought; the answer follows.
pub fn check_cutter(t: &Target, after: Duration) {
    let mut s = t.session();
    warm_up(&mut s, t);
    let cutter = s.cutter();
    assert!(!cutter.cut(), "nothing to cut yet");
    let req = t.request(3000);
    let h = std::thread::spawn(move || {
        while !cutter.is_thinking() {
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(after);
        assert!(cutter.cut());
        assert!(!cutter.cut(), "second cut is a no-op");
    });
    let out = s.think(&req).expect("think");
    h.join().expect("cutter thread");
    assert_eq!(out.stop_reason, StopReason::Cut, "{out:?}");
    assert!(out.timings.cut_latency_us.is_some(), "{out:?}");
    assert!(out.thinking_tokens < 3000, "{out:?}");
    assert!(!out.answer.trim().is_empty(), "{out:?}");
    // A cut after the thought is over does not carry over to the next thought.
    let out2 = s.think(&t.request(5)).expect("think 2");
    assert_eq!(out2.stop_reason, StopReason::HardBudget);
}

/// A request to a port nobody listens on fails fast with the typed connect error after the
/// bounded retries.
pub fn check_stopped_server_fails_fast(dialect: Dialect) {
    let closed = pace_llm_bridge::real_server::ClosedPort::bind().expect("port");
    let mut cfg = ServerConfig::new(closed.url(), dialect);
    cfg.connect_retries = 2;
    cfg.retry_backoff = Duration::from_millis(20);
    let mut s = Session::new(cfg).expect("session");
    let t0 = Instant::now();
    let err = s
        .think(&ThinkRequest::new(
            Template::ChatMl.apply(None, "x", &Delimiters::default()),
            10,
        ))
        .expect_err("must fail");
    let took = t0.elapsed();
    match err {
        ThinkError::Connect {
            attempts, phase, ..
        } => {
            assert_eq!(attempts, 3);
            assert_eq!(phase, Phase::Thinking);
        }
        other => panic!("expected a connect error, got {other:?}"),
    }
    // A hang guard only (the bounded retries take tens of ms).
    assert!(took < Duration::from_secs(30), "took {took:?}");
}

/// Killing the server mid-stream gives a typed error, not a hang.
pub fn check_kill_mid_stream(
    t: &Target,
    kill_after: Duration,
    kill: impl FnOnce() + Send + 'static,
) {
    let mut s = t.session();
    let req = t.request(3000);
    let h = std::thread::spawn(move || {
        std::thread::sleep(kill_after);
        kill();
    });
    let t0 = Instant::now();
    let err = s.think(&req).expect_err("the server died");
    h.join().expect("killer");
    // A hang guard only: the error comes as soon as the connection drops.
    assert!(
        t0.elapsed() < kill_after + Duration::from_secs(30),
        "took {:?}",
        t0.elapsed()
    );
    assert!(
        matches!(
            err,
            ThinkError::ServerClosed {
                phase: Phase::Thinking,
                ..
            } | ThinkError::NoDone {
                phase: Phase::Thinking
            }
        ),
        "got {err:?}"
    );
}
