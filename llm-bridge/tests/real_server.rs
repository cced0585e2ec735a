//! The bridge against a real `llama-server` (llama.cpp, built by
//! `tests/real-server/provision.sh`) running SmolLM2-135M on the CPU. These tests FAIL,
//! never skip, when the server has not been provisioned.
//!
//! The model is tiny and not a reasoning model: it exercises streaming, budgets, cuts and
//! timing for real, not planning. `ignore_eos` keeps it from ending a thought on its own
//! during the timing checks. Tests run one at a time (they share 2 cores).

mod common;

use common::Target;
use pace_llm_bridge::real_server::LlamaServer;
use pace_llm_bridge::{
    BudgetEnforcement, ChatAnswer, Dialect, EndedBy, Endpoint, EventKind, ServerConfig, Session,
    StopReason, ThinkEnd, TokenSource,
};
use parking_lot::Mutex;
use std::time::{Duration, Instant};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn start() -> LlamaServer {
    match LlamaServer::start(2, 4096, &[]) {
        Ok(s) => s,
        Err(e) => panic!("real llama-server unavailable: {e}"),
    }
}

fn target(s: &LlamaServer, dialect: Dialect) -> Target {
    let mut extra = serde_json::Map::new();
    extra.insert("ignore_eos".into(), serde_json::Value::Bool(true));
    Target {
        url: s.url(),
        endpoint: pace_llm_bridge::Endpoint::Completions,
        dialect,
        extra,
    }
}

#[test]
fn real_streaming_counts_match_usage() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    common::check_streaming_counts_match_usage(&target(&s, Dialect::LlamaCpp));
}

#[test]
fn real_hard_budget_is_exact() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    common::check_hard_budget_exact(&target(&s, Dialect::LlamaCpp), &[1, 9, 40]);
    // The native /completion endpoint reports tokens_predicted.
    common::check_hard_budget_exact(&target(&s, Dialect::LlamaCppNative), &[12]);
}

#[test]
fn real_deadline_cut_ends_the_thought() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    // Prefill of the prompt takes a few hundred ms on this CPU: the deadline is after it.
    common::check_deadline_cut(&target(&s, Dialect::LlamaCpp), Duration::from_millis(1500));
}

#[test]
fn real_cutter_from_another_thread() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    common::check_cutter(&target(&s, Dialect::LlamaCpp), Duration::from_millis(1200));
}

#[test]
fn real_stopped_server_fails_fast() {
    let _g = ONE_AT_A_TIME.lock();
    let mut s = start();
    let url = s.url();
    s.kill();
    let mut cfg = ServerConfig::new(url, Dialect::LlamaCpp);
    cfg.connect_retries = 2;
    cfg.retry_backoff = Duration::from_millis(20);
    let err = Session::new(cfg)
        .expect("session")
        .think(&target(&s, Dialect::LlamaCpp).request(5))
        .expect_err("down");
    assert!(
        matches!(
            err,
            pace_llm_bridge::ThinkError::Connect { attempts: 3, .. }
        ),
        "{err:?}"
    );
    common::check_stopped_server_fails_fast(Dialect::LlamaCpp);
}

#[test]
fn real_killing_the_server_mid_stream_is_a_typed_error() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    let t = target(&s, Dialect::LlamaCpp);
    common::check_kill_mid_stream(&t, Duration::from_millis(1500), move || {
        let mut s = s;
        s.kill();
    });
}

#[test]
fn real_live_reasoning_end_control() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    let t = target(&s, Dialect::LlamaCpp);
    let mut cfg = ServerConfig::new(s.url(), Dialect::LlamaCpp);
    cfg.think_end = ThinkEnd::LiveControl;
    let mut sess = Session::new(cfg).expect("session");
    common::warm_up(&mut sess, &t);
    // Cut from another thread once 8 thinking tokens have streamed (so the completion id is
    // known and the server is decoding, however slow prefill is on a loaded CPU).
    let cutter = sess.cutter();
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let h = std::thread::spawn(move || {
        if rx.recv().is_ok() {
            assert!(cutter.cut());
        }
    });
    let mut tx = Some(tx);
    let out = sess
        .think_with(&t.request(3000), &mut |ev| {
            if ev.kind == EventKind::Thinking
                && ev.tokens >= 8
                && let Some(tx) = tx.take()
            {
                let _ = tx.send(());
            }
        })
        .expect("think");
    drop(tx);
    h.join().expect("cutter");
    assert_eq!(out.stop_reason, StopReason::Cut, "{out:?}");
    assert_eq!(
        out.ended_by,
        EndedBy::Server,
        "the server ended the thought: {out:?}"
    );
    assert!(
        out.thinking.contains("Considering the limited time"),
        "forced message: {out:?}"
    );
    assert!(!out.answer.trim().is_empty(), "{out:?}");
    let ms = out
        .timings
        .cut_to_first_answer_token_ms
        .expect("cut to answer");
    // Measured, not bounded: the forced message is decoded token by token after the
    // control, which takes seconds on a busy CPU (timing bounds belong in bench/).
    assert!(ms > 0.0, "{out:?}");
}

#[test]
fn real_server_side_reasoning_budget() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    let t = target(&s, Dialect::LlamaCpp);
    let mut cfg = ServerConfig::new(s.url(), Dialect::LlamaCpp);
    cfg.think_end = ThinkEnd::ServerBudget;
    let mut sess = Session::new(cfg).expect("session");
    let out = sess.think(&t.request(16)).expect("think");
    assert_eq!(out.stop_reason, StopReason::HardBudget, "{out:?}");
    assert_eq!(out.ended_by, EndedBy::Server, "{out:?}");
    assert!(out.thinking_chunks >= 16, "{out:?}");
    assert!(
        out.thinking.contains("Considering the limited time"),
        "{out:?}"
    );
    assert!(!out.answer.trim().is_empty(), "{out:?}");
    assert_eq!(out.token_source, TokenSource::Chunks);
}

/// The number of llama-server slots that are generating (`GET /slots`).
fn busy_slots(s: &LlamaServer) -> usize {
    use std::io::{Read, Write};
    let mut c = std::net::TcpStream::connect(s.addr()).expect("connect");
    c.write_all(b"GET /slots HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        .expect("write");
    let mut resp = String::new();
    c.read_to_string(&mut resp).expect("read");
    let body = resp.split_once("\r\n\r\n").map(|(_, b)| b).unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(body).expect("slots JSON");
    v.as_array()
        .expect("slots array")
        .iter()
        .filter(|s| s["is_processing"].as_bool() == Some(true))
        .count()
}

#[test]
fn real_cut_stops_the_servers_generation() {
    // DESIGN.md asks to verify that a client disconnect aborts generation: after a cut the
    // abandoned 3000-token thought must not keep a slot busy.
    let _g = ONE_AT_A_TIME.lock();
    let s = start();
    let t = target(&s, Dialect::LlamaCpp);
    let mut sess = t.session();
    common::warm_up(&mut sess, &t);
    let mut req = t.request(3000);
    req.deadline = Some(Instant::now() + Duration::from_millis(1500));
    let out = sess.think(&req).expect("think");
    assert_eq!(out.stop_reason, StopReason::DeadlineCut);
    let t0 = Instant::now();
    while busy_slots(&s) > 0 {
        // A hang guard: the slot is free within tens of ms when the abort works.
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "llama-server still generating 30 s after the cut and the answer"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// llama-server on the chat endpoint: `--jinja` with a template that opens a thinking
/// block (`real-server/think.jinja`), so its reasoning parser streams SmolLM2's output as
/// `delta.reasoning_content`, as it would a reasoning model's.
fn start_chat() -> LlamaServer {
    let template = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/real-server/think.jinja");
    match LlamaServer::start(2, 4096, &["--jinja", "--chat-template-file", template]) {
        Ok(s) => s,
        Err(e) => panic!("real llama-server unavailable: {e}"),
    }
}

fn chat_target(s: &LlamaServer) -> Target {
    let mut t = target(s, Dialect::LlamaCpp);
    t.endpoint = Endpoint::Chat;
    t
}

#[test]
fn real_chat_streaming_budget_and_cuts() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start_chat();
    let t = chat_target(&s);
    // The thought streams in the reasoning field, one token per chunk; the bridge cuts it
    // at the budget (llama-server has no per-request thinking budget) and the answer
    // follows by continuing the assistant message.
    common::check_streaming_counts_match_usage(&t);
    common::check_hard_budget_exact(&t, &[1, 9, 40]);
    common::check_deadline_cut(&t, Duration::from_millis(1500));
    common::check_cutter(&t, Duration::from_millis(1200));
}

#[test]
fn real_chat_usage_continuation_and_fallback() {
    let _g = ONE_AT_A_TIME.lock();
    let s = start_chat();
    let t = chat_target(&s);
    for answer in [ChatAnswer::Continue, ChatAnswer::Fallback] {
        let mut cfg = t.config();
        cfg.chat_answer = answer;
        let mut sess = Session::new(cfg).expect("session");
        // The server's max_tokens ends the stream inside the thought: its usage chunk
        // comes, and counts the thought. (Extra fields go into every request: the answer
        // request's max_tokens is 20 too.)
        let mut req = t.request(100);
        req.sampling
            .extra
            .insert("max_tokens".into(), serde_json::json!(20));
        req.answer_prefix = "Action:".into();
        let mut thinking_events = 0;
        let out = sess
            .think_with(&req, &mut |ev| {
                if ev.kind == EventKind::Thinking {
                    thinking_events += 1;
                }
            })
            .expect("think");
        assert_eq!(out.endpoint, Endpoint::Chat);
        assert_eq!(out.stop_reason, StopReason::HardBudget, "{out:?}");
        assert_eq!(out.ended_by, EndedBy::Server, "{out:?}");
        assert_eq!(
            (out.thinking_tokens, out.token_source),
            (20, TokenSource::UsageCompletion),
            "{out:?}"
        );
        assert_eq!(out.thinking_chunks, thinking_events);
        assert!(!out.thinking.trim().is_empty(), "{out:?}");
        assert_eq!(out.chat_answer, Some(answer), "{out:?}");
        assert_eq!(out.budget_enforced_by, Some(BudgetEnforcement::ClientCut));
        assert!(out.budget_note.is_some());
        assert!(out.answer_tokens >= 1 && out.answer_tokens <= 20, "{out:?}");
        assert!(!out.answer.trim().is_empty(), "{out:?}");
        if answer == ChatAnswer::Continue {
            assert!(out.answer.starts_with("Action:"), "{out:?}");
        }
        assert!(
            out.timings.cut_to_first_answer_token_ms.is_some(),
            "{out:?}"
        );
    }
    // No per-request thinking budget on llama-server's chat endpoint: refused.
    let mut cfg = t.config();
    cfg.think_end = ThinkEnd::ServerBudget;
    assert!(Session::new(cfg).is_err());
}
