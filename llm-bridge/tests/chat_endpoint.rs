//! The bridge on the chat-completions endpoint against the synthetic server: the shared
//! checks for every dialect, both reasoning-field spellings, where the counts come from,
//! batched chunks, the continuation and fallback request bodies, and typed errors.

mod common;

use common::{Target, server, user_message};
use pace_llm_bridge::synthetic::{Faults, ReasoningField, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{
    BudgetEnforcement, ChatAnswer, Delimiters, Dialect, EndedBy, Endpoint, Phase, ServerConfig,
    Session, StopReason, Template, ThinkEnd, ThinkError, ThinkRequest, TokenSource,
};
use serde_json::Value;
use std::time::Duration;

const DIALECTS: [Dialect; 4] = [
    Dialect::Vllm,
    Dialect::OpenAi,
    Dialect::LlamaCpp,
    Dialect::SgLang,
];

fn target(s: &SyntheticServer, dialect: Dialect) -> Target {
    Target {
        url: s.url(),
        endpoint: Endpoint::Chat,
        dialect,
        extra: Default::default(),
    }
}

fn session(s: &SyntheticServer, dialect: Dialect, f: impl FnOnce(&mut ServerConfig)) -> Session {
    let mut c = target(s, dialect).config();
    f(&mut c);
    Session::new(c).expect("session")
}

/// A server whose model ends its thought by itself after 20 words.
fn short_thinker(f: impl FnOnce(&mut SyntheticConfig)) -> SyntheticServer {
    server(|c| {
        c.tokens_per_s = 0.0;
        c.think_median_tokens = 20.0;
        c.think_sigma = 0.0;
        f(c);
    })
}

fn bodies(s: &SyntheticServer) -> Vec<Value> {
    s.stats().log.into_iter().map(|r| r.body).collect()
}

#[test]
fn chat_streaming_counts_for_every_dialect() {
    let s = server(|_| {});
    for d in DIALECTS {
        common::check_streaming_counts_match_usage(&target(&s, d));
    }
    assert!(s.stats().log.iter().all(|r| r.endpoint == "chat"));
}

#[test]
fn chat_hard_budget_is_exact_for_every_dialect() {
    let s = server(|c| c.tokens_per_s = 0.0);
    for d in DIALECTS {
        common::check_hard_budget_exact(&target(&s, d), &[1, 7, 64, 333]);
    }
}

#[test]
fn chat_deadline_cut_for_every_dialect() {
    let s = server(|_| {});
    for d in DIALECTS {
        common::check_deadline_cut(&target(&s, d), Duration::from_millis(120));
    }
}

#[test]
fn chat_cutter_for_every_dialect() {
    let s = server(|_| {});
    for d in DIALECTS {
        common::check_cutter(&target(&s, d), Duration::from_millis(60));
    }
}

#[test]
fn both_reasoning_spellings_carry_the_thought() {
    for field in [ReasoningField::Reasoning, ReasoningField::ReasoningContent] {
        let s = short_thinker(|c| c.reasoning_field = field);
        let mut sess = session(&s, Dialect::OpenAi, |_| {});
        let out = sess
            .think(&target(&s, Dialect::OpenAi).request(1000))
            .expect("think");
        assert_eq!(out.stop_reason, StopReason::Natural, "{field:?}: {out:?}");
        assert_eq!(out.ended_by, EndedBy::Model);
        // 20 words and the "\n" before the (hidden) end delimiter.
        assert_eq!(out.thinking_chunks, 21, "{field:?}: {out:?}");
        assert_eq!(out.thinking.split_whitespace().count(), 20, "{out:?}");
        assert!(out.answer.starts_with("Action: "), "{field:?}: {out:?}");
        assert!(!out.answer.contains(' ') || !out.thinking.contains("Action"));
        assert_eq!(s.stats().log.len(), 1, "the answer came in the same stream");
        assert_eq!(out.chat_answer, None);
    }
}

#[test]
fn usage_sources_are_named() {
    // A stream that runs to its end: the usage's reasoning tokens (20 words, "\n" and the
    // end delimiter), on every dialect.
    let s = short_thinker(|_| {});
    for d in DIALECTS {
        let out = session(&s, d, |_| {})
            .think(&target(&s, d).request(1000))
            .expect("think");
        assert_eq!(
            out.token_source,
            TokenSource::UsageReasoning,
            "{d:?}: {out:?}"
        );
        assert_eq!(out.thinking_tokens, 22, "{d:?}: {out:?}");
        assert!(out.token_source.is_exact());
    }
    // Cut by the bridge: vLLM's continuous usage, else the chunks (the usage chunk never
    // comes).
    let s = server(|c| c.tokens_per_s = 0.0);
    let out = session(&s, Dialect::Vllm, |_| {})
        .think(&target(&s, Dialect::Vllm).request(30))
        .expect("think");
    assert_eq!(out.token_source, TokenSource::UsageCompletion, "{out:?}");
    let out = session(&s, Dialect::LlamaCpp, |_| {})
        .think(&target(&s, Dialect::LlamaCpp).request(30))
        .expect("think");
    assert_eq!(out.token_source, TokenSource::Chunks, "{out:?}");
    assert!(!out.token_source.is_exact());
    assert_eq!(out.budget_enforced_by, Some(BudgetEnforcement::ClientCut));
    let note = out.budget_note.clone().expect("a note");
    assert!(
        note.contains("no per-request thinking budget") && note.contains("bridge's cut"),
        "{note}"
    );
    // The JSON names them.
    let v = serde_json::to_value(&out).expect("json");
    assert_eq!(v["token_source"], "chunks");
    assert_eq!(v["budget_enforced_by"], "client_cut");
    assert_eq!(v["endpoint"], "chat");
    assert_eq!(v["chat_answer"], "continue");
}

#[test]
fn batched_chunks_are_counted_from_usage() {
    let s = short_thinker(|c| c.chunk_tokens = 4);
    for d in [Dialect::OpenAi, Dialect::Vllm] {
        let out = session(&s, d, |_| {})
            .think(&target(&s, d).request(1000))
            .expect("think");
        assert_eq!(out.token_source, TokenSource::UsageReasoning, "{out:?}");
        assert_eq!(out.thinking_tokens, 22, "{out:?}");
        // 21 visible thinking tokens in chunks of 4.
        assert_eq!(out.thinking_chunks, 6, "{out:?}");
        assert_eq!(out.thinking.split_whitespace().count(), 20, "{out:?}");
        assert!(out.answer.starts_with("Action: "), "{out:?}");
    }
    // A bridge cut on a batched stream: vLLM's continuous usage still counts exactly; the
    // chunk count under-counts.
    let s = server(|c| {
        c.tokens_per_s = 0.0;
        c.chunk_tokens = 4;
    });
    let out = session(&s, Dialect::Vllm, |_| {})
        .think(&target(&s, Dialect::Vllm).request(40))
        .expect("think");
    assert_eq!(out.stop_reason, StopReason::HardBudget, "{out:?}");
    assert_eq!(
        (out.thinking_tokens, out.token_source),
        (40, TokenSource::UsageCompletion),
        "{out:?}"
    );
    assert_eq!(out.thinking_chunks, 10, "{out:?}");
}

#[test]
fn server_budget_field_single_stream() {
    for d in [Dialect::Vllm, Dialect::SgLang] {
        let s = server(|c| c.tokens_per_s = 0.0);
        let mut sess = session(&s, d, |c| c.think_end = ThinkEnd::ServerBudget);
        let out = sess.think(&target(&s, d).request(48)).expect("think");
        assert_eq!(out.stop_reason, StopReason::HardBudget, "{d:?}: {out:?}");
        assert_eq!(out.ended_by, EndedBy::Server, "{out:?}");
        assert_eq!(out.budget_enforced_by, Some(BudgetEnforcement::ServerField));
        // 48 thinking tokens, the forced "\n" and the end delimiter.
        assert_eq!(out.thinking_tokens, 50, "{out:?}");
        assert!(out.answer.starts_with("Action: "), "{out:?}");
        let b = bodies(&s);
        assert_eq!(b.len(), 1, "one request");
        match d {
            Dialect::Vllm => {
                assert_eq!(b[0]["thinking_token_budget"], 48);
                assert!(out.budget_note.is_none());
            }
            _ => {
                assert_eq!(b[0]["custom_params"]["thinking_budget"], 48);
                assert!(
                    out.budget_note
                        .as_deref()
                        .is_some_and(|n| n.contains("strict"))
                );
            }
        }
        assert_eq!(b[0]["stream_options"]["include_usage"], true);
        assert!(b[0].get("prompt").is_none());
        assert_eq!(b[0]["messages"][0]["role"], "user");
    }
    // No per-request field on llama-server or the generic API: refused, not ignored.
    let s = server(|_| {});
    for d in [Dialect::LlamaCpp, Dialect::OpenAi] {
        let mut c = target(&s, d).config();
        c.think_end = ThinkEnd::ServerBudget;
        assert!(matches!(
            Session::new(c),
            Err(ThinkError::InvalidRequest(_))
        ));
    }
    let mut c = target(&s, Dialect::LlamaCpp).config();
    c.think_end = ThinkEnd::LiveControl;
    assert!(matches!(
        Session::new(c),
        Err(ThinkError::InvalidRequest(_))
    ));
    let c = target(&s, Dialect::LlamaCppNative).config();
    assert!(matches!(
        Session::new(c),
        Err(ThinkError::InvalidRequest(_))
    ));
}

#[test]
fn an_ignored_server_budget_is_cut_by_the_bridge_with_a_note() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let mut sess = session(&s, Dialect::SgLang, |c| {
        c.think_end = ThinkEnd::ServerBudget
    });
    let mut req = target(&s, Dialect::SgLang).request(48);
    // A server that ignores the field: the thought runs on.
    req.sampling.extra.insert(
        "custom_params".into(),
        serde_json::json!({"thinking_budget": null}),
    );
    let out = sess.think(&req).expect("think");
    assert_eq!(out.stop_reason, StopReason::HardBudget, "{out:?}");
    assert_eq!(out.ended_by, EndedBy::Client, "{out:?}");
    assert_eq!(out.budget_enforced_by, Some(BudgetEnforcement::ClientCut));
    assert!(
        out.budget_note
            .as_deref()
            .is_some_and(|n| n.contains("did not enforce")),
        "{out:?}"
    );
}

#[test]
fn continuation_request_body() {
    let s = server(|c| c.tokens_per_s = 0.0);
    for d in [Dialect::Vllm, Dialect::SgLang, Dialect::LlamaCpp] {
        let mut sess = session(&s, d, |_| {});
        let mut req = target(&s, d).request(30);
        req.answer_prefix = "Action:".into();
        req.answer_stop = vec!["\n".into()];
        let out = sess.think(&req).expect("think");
        assert_eq!(out.stop_reason, StopReason::HardBudget, "{out:?}");
        assert_eq!(out.ended_by, EndedBy::Client);
        assert_eq!(out.chat_answer, Some(ChatAnswer::Continue));
        assert!(out.answer.starts_with("Action: "), "{out:?}");
        let log = s.stats().log;
        let (think, answer) = (&log[log.len() - 2], &log[log.len() - 1]);
        assert_eq!(think.mode, "think");
        assert!(think.aborted || think.generated >= 30, "{think:?}");
        assert!(think.body.get("stop").is_none(), "no stop in the thought");
        assert!(think.body.get("continue_final_message").is_none());
        let b = &answer.body;
        assert_eq!(b["continue_final_message"], true, "{d:?}: {b}");
        assert_eq!(b["add_generation_prompt"], false);
        assert_eq!(b["max_tokens"], 12);
        assert_eq!(b["stop"], serde_json::json!(["\n"]));
        let msgs = b["messages"].as_array().expect("messages");
        assert_eq!(msgs.len(), 2);
        assert_eq!(msgs[0]["role"], "user");
        assert_eq!(msgs[0]["content"], user_message(1));
        assert_eq!(msgs[1]["role"], "assistant");
        let c = msgs[1]["content"].as_str().expect("content");
        let expected = format!(
            "<think>\n{}{}Action:",
            out.thinking,
            Template::close_thought(&Delimiters::default(), true)
        );
        assert_eq!(c, expected);
        assert_eq!(answer.mode, "answer");
        assert_eq!(answer.thinking_received, Some(30), "{answer:?}");
    }
}

#[test]
fn portable_fallback_request_body() {
    let s = server(|c| c.tokens_per_s = 0.0);
    for (d, answer) in [
        (Dialect::OpenAi, ChatAnswer::Auto),
        (Dialect::Vllm, ChatAnswer::Fallback),
    ] {
        let mut sess = session(&s, d, |c| c.chat_answer = answer);
        let mut req = target(&s, d).request(25);
        req.answer_prefix = "Action:".into();
        let out = sess.think(&req).expect("think");
        assert_eq!(out.chat_answer, Some(ChatAnswer::Fallback), "{out:?}");
        assert!(out.answer.starts_with("Action: "), "{out:?}");
        let last = s.stats().log.pop().expect("log");
        let b = &last.body;
        assert!(b.get("continue_final_message").is_none(), "{b}");
        let msgs = b["messages"].as_array().expect("messages");
        assert_eq!(msgs.len(), 1);
        let u = msgs[0]["content"].as_str().expect("content");
        assert!(u.starts_with(&user_message(1)), "{u}");
        assert!(
            u.contains(&format!("<think>\n{}", out.thinking)),
            "the partial thought: {u}"
        );
        assert!(u.contains("</think>") && u.contains("only the final answer"));
        assert_eq!(last.mode, "answer");
        assert_eq!(last.thinking_received, Some(25), "{last:?}");
        match d {
            Dialect::OpenAi => {
                assert_eq!(b["max_completion_tokens"], 12);
                assert!(b.get("chat_template_kwargs").is_none());
            }
            _ => assert_eq!(b["chat_template_kwargs"]["enable_thinking"], false),
        }
    }
}

#[test]
fn chat_answer_is_the_same_after_continuation_and_fallback() {
    // Same step, same thought length: the model's answer depends on the thought only.
    let answer = |a: ChatAnswer| {
        let s = server(|c| c.tokens_per_s = 0.0);
        let mut sess = session(&s, Dialect::Vllm, |c| c.chat_answer = a);
        let out = sess
            .think(&target(&s, Dialect::Vllm).request(40))
            .expect("think");
        (out.thinking, out.answer)
    };
    assert_eq!(answer(ChatAnswer::Continue), answer(ChatAnswer::Fallback));
}

#[test]
fn non_thinking_chat_request() {
    let s = server(|_| {});
    // (The generic dialect cannot ask a reasoning model not to think.)
    for d in [Dialect::Vllm, Dialect::SgLang, Dialect::LlamaCpp] {
        let mut sess = session(&s, d, |_| {});
        let mut req = ThinkRequest::from_template(
            Template::Plain,
            Some("You are a robot."),
            &user_message(3),
            &Delimiters::default(),
            0,
        );
        req.answer_prefix = "Action:".into();
        assert!(!req.thinking);
        let out = sess.think(&req).expect("think");
        assert_eq!(out.stop_reason, StopReason::NoThinking);
        assert_eq!(out.budget_enforced_by, None);
        assert!(out.answer.starts_with("Action: "), "{out:?}");
        assert!(!out.answer.starts_with("Action: Action"), "{out:?}");
        let last = s.stats().log.pop().expect("log");
        assert_eq!(last.mode, "plain");
        assert_eq!(last.body["messages"][0]["role"], "system");
        assert_eq!(last.body["chat_template_kwargs"]["enable_thinking"], false);
        assert_eq!(last.body["continue_final_message"], true);
    }
}

#[test]
fn chat_errors_are_typed() {
    let s = server(|c| c.tokens_per_s = 0.0);
    // A prompt the oracle cannot read: 400, BadRequest with the reason.
    let mut sess = session(&s, Dialect::Vllm, |_| {});
    let req =
        ThinkRequest::from_template(Template::ChatMl, None, "hello", &Delimiters::default(), 10);
    match sess.think(&req) {
        Err(ThinkError::BadRequest { phase, error }) => {
            assert_eq!(phase, Phase::Thinking);
            assert!(
                error.message.contains("cannot read the prompt"),
                "{error:?}"
            );
        }
        other => panic!("expected BadRequest, got {other:?}"),
    }
    // A request without the chat parts cannot go to the chat endpoint.
    let bare = ThinkRequest::new("<|im_start|>user\nx", 10);
    assert!(matches!(
        sess.think(&bare),
        Err(ThinkError::InvalidRequest(_))
    ));
    // A malformed event mid-stream, a server error status, no [DONE].
    let t = target(&s, Dialect::Vllm);
    s.set_faults(Faults {
        malformed_after: Some(5),
        ..Faults::default()
    });
    assert!(matches!(
        t.session().think(&t.request(100)),
        Err(ThinkError::MalformedSse {
            phase: Phase::Thinking,
            ..
        })
    ));
    s.set_faults(Faults {
        http_status: Some(500),
        ..Faults::default()
    });
    assert!(matches!(
        t.session().think(&t.request(100)),
        Err(ThinkError::Http { status: 500, .. })
    ));
    s.set_faults(Faults {
        end_without_done_after: Some(5),
        ..Faults::default()
    });
    assert!(matches!(
        t.session().think(&t.request(100)),
        Err(ThinkError::NoDone {
            phase: Phase::Thinking
        })
    ));
}

#[test]
fn chat_thoughts_feed_the_per_request_overhead_estimate() {
    // Every request waits 300 ms for its first token (a slow prefill).
    let s = server(|c| c.faults.slow_first_token = Some(Duration::from_millis(300)));
    let t = target(&s, Dialect::Vllm);
    let mut sess = t.session();
    assert_eq!(sess.speed().snapshot().waits, 0);
    sess.think(&t.request(5)).expect("think");
    let snap = sess.speed().snapshot();
    // The thought's wait and the answer's (a continuation is a second request).
    assert_eq!(snap.waits, 2, "{snap:?}");
    assert!(snap.overhead_s >= 0.3, "{snap:?}");
}

/// An open-loop plan request over the chat endpoint: with p = 1 the answer is the
/// oracle's plan line for line, thinking or not, on every dialect's request shape.
#[test]
fn a_chat_plan_request_gets_the_whole_plan() {
    let s = short_thinker(|c| {
        c.p_floor = 1.0;
        c.p_ceil = 1.0;
    });
    let user = common::plan_message(2, 6);
    let oracle: Vec<&str> = user
        .lines()
        .filter_map(|l| l.strip_prefix("Planner: "))
        .collect();
    for d in DIALECTS {
        for thinking in [false, true] {
            let tpl = if thinking {
                Template::ChatMl
            } else {
                Template::Plain
            };
            let mut req =
                ThinkRequest::from_template(tpl, None, &user, &Delimiters::default(), 200);
            req.thinking = thinking;
            req.c_output = 200;
            req.answer_prefix = "Plan:".into();
            let out = session(&s, d, |_| {})
                .think(&req)
                .unwrap_or_else(|e| panic!("{d:?} thinking {thinking}: {e}"));
            // The plan follows the last `Plan:` (a dialect that cannot continue the
            // assistant's message gets the model's own `Plan:` line).
            let after = &out.answer[out.answer.rfind("Plan:").unwrap() + 5..];
            let lines: Vec<&str> = after
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            assert_eq!(lines, oracle, "{d:?} thinking {thinking}: {:?}", out.answer);
        }
    }
}

/// ReAct over the chat endpoint: a request without thinking whose answer opens with
/// `Thought:` gets the visible thought, then the action line, on every dialect that
/// continues the assistant's message; on the generic one (no continuation, so nothing is
/// opened) the synthetic model answers with the action line alone.
#[test]
fn a_chat_request_that_opens_a_thought_reasons_aloud_then_acts() {
    let s = short_thinker(|c| {
        c.p_direct = Some(1.0);
        c.thought_median_tokens = 25.0;
    });
    for d in DIALECTS {
        let mut req = ThinkRequest::from_template(
            Template::Plain,
            None,
            &common::user_message(1),
            &Delimiters::default(),
            1,
        );
        req.thinking = false;
        req.c_output = 60;
        req.answer_prefix = pace_llm_bridge::oracle::THOUGHT_PREFIX.into();
        let out = session(&s, d, |_| {})
            .think(&req)
            .unwrap_or_else(|e| panic!("{d:?}: {e}"));
        let at = out.answer.rfind("Action:").expect("an action line");
        let words = out.answer[..at].split_whitespace().count();
        if d.continues_final_message() {
            assert!(words >= 25, "{d:?}: {:?}", out.answer);
            assert_eq!(
                pace_llm_bridge::oracle::parse_action(&out.answer),
                Some("pick(robot1, lettuce1)"),
                "{d:?}: {:?}",
                out.answer
            );
        } else {
            // (The generic dialect cannot turn thinking off either: the model answers
            // after an empty thought, with p_floor, not p_direct.)
            assert_eq!(words, 0, "{d:?}: {:?}", out.answer);
        }
    }
}
