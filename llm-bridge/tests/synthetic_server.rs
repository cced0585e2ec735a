//! The bridge against the in-process synthetic reasoning server: the shared checks (the
//! same ones the real llama-server suite runs), the synthetic model's behaviour, and its
//! fault injections.

mod common;

use common::{Target, TestOracle, server, user_message};
use pace_llm_bridge::synthetic::{SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{
    Delimiters, Dialect, Phase, ServerConfig, Session, StopReason, Template, ThinkEnd, ThinkError,
    ThinkRequest, TokenSource,
};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn target(s: &SyntheticServer) -> Target {
    Target {
        url: s.url(),
        endpoint: pace_llm_bridge::Endpoint::Completions,
        dialect: Dialect::Vllm,
        extra: Default::default(),
    }
}

#[test]
fn streaming_counts_match_usage() {
    let s = server(|_| {});
    common::check_streaming_counts_match_usage(&target(&s));
}

#[test]
fn hard_budget_is_exact() {
    let s = server(|c| c.tokens_per_s = 0.0);
    common::check_hard_budget_exact(&target(&s), &[1, 7, 64, 333]);
}

#[test]
fn hard_budget_is_exact_on_the_generic_dialect_too() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let mut t = target(&s);
    t.dialect = Dialect::OpenAi; // usage only at the end (include_usage)
    common::check_hard_budget_exact(&t, &[5, 50]);
}

#[test]
fn deadline_cut_ends_the_thought_and_the_server_stops() {
    let s = server(|_| {});
    common::check_deadline_cut(&target(&s), Duration::from_millis(150));
    // The server sees the disconnect and stops generating (poll: it notices on its next
    // write). The first requests are the check's one-token warm-up.
    let until = Instant::now() + Duration::from_secs(30);
    let st = loop {
        let st = s.stats();
        if st.aborted >= 1 {
            break st;
        }
        assert!(
            Instant::now() < until,
            "the server never saw the cut: {st:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let think = st
        .log
        .iter()
        .rfind(|r| r.mode == "think")
        .expect("think request");
    assert!(think.aborted && think.generated < 3000, "{think:?}");
    let answer = st
        .log
        .iter()
        .rfind(|r| r.mode == "answer")
        .expect("answer request");
    assert!(
        answer.thinking_received.is_some_and(|t| t > 20),
        "{answer:?}"
    );
}

#[test]
fn cutter_from_another_thread() {
    let s = server(|_| {});
    common::check_cutter(&target(&s), Duration::from_millis(80));
}

#[test]
fn stopped_server_fails_fast() {
    common::check_stopped_server_fails_fast(Dialect::Vllm);
}

#[test]
fn killing_the_server_mid_stream_is_a_typed_error() {
    let s = server(|_| {});
    let t = target(&s);
    common::check_kill_mid_stream(&t, Duration::from_millis(150), move || drop(s));
}

#[test]
fn natural_end_when_the_model_wants_few_tokens() {
    let s = server(|c| {
        c.think_median_tokens = 20.0;
        c.think_sigma = 0.0;
    });
    let mut sess = target(&s).session();
    let out = sess.think(&target(&s).request(1000)).expect("think");
    assert_eq!(out.stop_reason, StopReason::Natural, "{out:?}");
    // 20 thinking words + the "\n" before the delimiter are streamed; usage also counts the
    // `</think>` token that matched the stop sequence (it was generated, not sent).
    assert_eq!(out.thinking_chunks, 21, "{out:?}");
    assert_eq!(out.thinking_tokens, 22, "{out:?}");
    assert_eq!(out.token_source, TokenSource::Usage);
    assert!(out.answer.starts_with("Action: "), "{out:?}");
    let log = s.stats().log;
    assert_eq!(log[0].planned_thinking, 20);
    // The natural end is not followed by the early-stopping sentence.
    assert_eq!(log[1].mode, "answer");
    assert_eq!(log[1].thinking_received, Some(20));
}

#[test]
fn server_side_thinking_budget_single_stream() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let mut cfg = ServerConfig::new(s.url(), Dialect::Vllm);
    cfg.think_end = ThinkEnd::ServerBudget;
    let mut sess = Session::new(cfg).expect("session");
    let mut req = target(&s).request(48);
    req.answer_stop = vec!["\n".into()];
    let out = sess.think(&req).expect("think");
    assert_eq!(out.stop_reason, StopReason::HardBudget, "{out:?}");
    // 48 thinking tokens, then the server's forced "\n" and `</think>` (counted: the chunk
    // that carries the delimiter belongs to the thinking phase).
    assert_eq!(out.thinking_chunks, 50, "{out:?}");
    assert!(out.answer.starts_with("Action: "), "{out:?}");
    assert!(!out.answer.contains('\n'));
    assert_eq!(s.stats().log.len(), 1, "one request only");
    // Live control is a llama.cpp feature: refused for vLLM.
    let mut cfg = ServerConfig::new(s.url(), Dialect::Vllm);
    cfg.think_end = ThinkEnd::LiveControl;
    assert!(matches!(
        Session::new(cfg),
        Err(ThinkError::InvalidRequest(_))
    ));
}

#[test]
fn non_thinking_baseline() {
    let s = server(|_| {});
    let mut sess = target(&s).session();
    let mut req = ThinkRequest::new(
        Template::Plain.apply(None, &user_message(3), &Delimiters::default()),
        0,
    );
    req.thinking = false;
    let out = sess.think(&req).expect("think");
    assert_eq!(out.stop_reason, StopReason::NoThinking);
    assert_eq!(out.thinking_tokens, 0);
    assert!(out.answer.starts_with("Action: "), "{out:?}");
    assert_eq!(s.stats().log[0].mode, "plain");
}

#[test]
fn deterministic_for_a_seed() {
    let run = |seed: u64| {
        let s = server(|c| {
            c.seed = seed;
            c.tokens_per_s = 0.0;
            c.think_median_tokens = 30.0;
        });
        let mut sess = target(&s).session();
        let mut outs = Vec::new();
        for step in 0..6 {
            let prompt = Template::ChatMl.apply(None, &user_message(step), &Delimiters::default());
            let mut r = ThinkRequest::new(prompt, 200);
            r.c_output = 12;
            let o = sess.think(&r).expect("think");
            outs.push((o.thinking, o.answer, o.thinking_tokens));
        }
        outs
    };
    let a = run(1);
    assert_eq!(a, run(1));
    assert_ne!(a, run(2));
}

#[test]
fn more_thinking_gives_more_right_answers() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let mut sess = target(&s).session();
    let mut right = |budget: u32| {
        let mut n = 0;
        for step in 0..60 {
            let prompt = Template::ChatMl.apply(None, &user_message(step), &Delimiters::default());
            let mut r = ThinkRequest::new(prompt, budget);
            r.c_output = 12;
            let o = sess.think(&r).expect("think");
            if o.answer.trim() == "Action: pick(robot1, lettuce1)" {
                n += 1;
            }
        }
        n
    };
    let (low, high) = (right(1), right(3000));
    assert!(
        high > low + 10,
        "right answers: budget 1 -> {low}, budget 3000 -> {high}"
    );
}

#[test]
fn soft_budget_in_the_prompt_shortens_thoughts_weakly() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let mut sess = target(&s).session();
    let mut mean = |soft: Option<u32>| {
        let mut sum = 0u64;
        for step in 0..30 {
            let mut user = user_message(step);
            if let Some(b) = soft {
                user.push_str(&format!("\nThinking budget: {b} tokens."));
            }
            let prompt = Template::ChatMl.apply(None, &user, &Delimiters::default());
            let o = sess
                .think(&ThinkRequest::new(prompt, 30_000))
                .expect("think");
            assert_eq!(o.stop_reason, StopReason::Natural);
            sum += u64::from(o.thinking_tokens);
        }
        sum as f64 / 30.0
    };
    let (free, soft) = (mean(None), mean(Some(300)));
    assert!(soft < free * 0.6, "soft {soft} free {free}");
    assert!(
        soft > 300.0 * 1.2,
        "weak compliance: mean {soft} with a 300-token soft budget"
    );
}

#[test]
fn speed_estimator_tracks_the_measured_rate() {
    // The estimate is a moving average of what the session measured (how close that is to
    // the server's configured rate depends on the machine; bench/ measures it).
    let s = server(|c| c.tokens_per_s = 300.0);
    let mut sess = target(&s).session();
    let (mut rates, mut ttfts) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        let out = sess.think(&target(&s).request(60)).expect("think");
        rates.push(out.tokens_per_s.expect("rate"));
        ttfts.push(out.timings.ttft_ms.expect("ttft") / 1e3);
    }
    let snap = sess.speed().snapshot();
    assert_eq!(snap.samples, 3);
    let within = |v: f64, xs: &[f64]| {
        let (lo, hi) = xs
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9)
    };
    assert!(within(snap.tokens_per_s, &rates), "{snap:?} {rates:?}");
    assert!(within(snap.ttft_s, &ttfts), "{snap:?} {ttfts:?}");
    assert!(rates.iter().all(|r| *r > 0.0), "{rates:?}");
}

#[test]
fn api_key_missing_is_401_or_config_error() {
    let s = server(|c| c.api_key = Some("sekrit-123".into()));
    // Without the key: 401 as a typed HTTP error.
    let mut sess = target(&s).session();
    match sess.think(&target(&s).request(5)) {
        Err(ThinkError::Http {
            status: 401,
            phase: Phase::Thinking,
            ..
        }) => {}
        other => panic!("expected 401, got {other:?}"),
    }
    let var = "PACE_TEST_SYNTH_KEY_NEVER_SET_ELSEWHERE";
    let mut cfg = ServerConfig::new(s.url(), Dialect::Vllm);
    cfg.api_key_env = Some(var.into());
    assert!(
        matches!(Session::new(cfg), Err(ThinkError::InvalidRequest(_))),
        "missing variable is an error"
    );
}

#[test]
fn fault_http_500_and_429() {
    for status in [500u16, 429] {
        let s = server(|c| c.faults.http_status = Some(status));
        let mut sess = target(&s).session();
        match sess.think(&target(&s).request(10)) {
            Err(e @ ThinkError::Http { .. }) => {
                assert!(
                    matches!(e, ThinkError::Http { status: st, phase: Phase::Thinking, ref body } if st == status && body.contains("injected"))
                );
                assert_eq!(e.is_transient(), status == 429);
            }
            other => panic!("expected HTTP {status}, got {other:?}"),
        }
    }
}

#[test]
fn fault_malformed_line() {
    let s = server(|c| c.faults.malformed_after = Some(3));
    let err = target(&s)
        .session()
        .think(&target(&s).request(50))
        .expect_err("malformed");
    match err {
        ThinkError::MalformedSse {
            phase: Phase::Thinking,
            line,
            ref excerpt,
            ..
        } => {
            assert!(line > 3, "{err:?}");
            assert!(excerpt.contains("oops"), "{err:?}");
        }
        other => panic!("expected MalformedSse, got {other:?}"),
    }
}

#[test]
fn fault_stream_without_done() {
    let s = server(|c| c.faults.end_without_done_after = Some(4));
    let err = target(&s)
        .session()
        .think(&target(&s).request(50))
        .expect_err("no done");
    assert_eq!(
        err,
        ThinkError::NoDone {
            phase: Phase::Thinking
        }
    );
}

#[test]
fn fault_connection_dropped_mid_chunk() {
    let s = server(|c| c.faults.drop_after = Some(4));
    let err = target(&s)
        .session()
        .think(&target(&s).request(50))
        .expect_err("dropped");
    assert!(
        matches!(
            err,
            ThinkError::ServerClosed {
                phase: Phase::Thinking,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn fault_stall_mid_stream_times_out() {
    let s = server(|c| c.faults.stall = Some((5, Duration::from_secs(3))));
    let mut cfg = ServerConfig::new(s.url(), Dialect::Vllm);
    cfg.stall_timeout = Duration::from_millis(200);
    let mut sess = Session::new(cfg).expect("session");
    let err = sess.think(&target(&s).request(50)).expect_err("stall");
    assert!(
        matches!(
            err,
            ThinkError::Timeout {
                phase: Phase::Thinking,
                waited_ms: 200
            }
        ),
        "{err:?}"
    );
}

#[test]
fn fault_stall_is_cut_at_the_deadline() {
    // A stalled server does not delay a deadline cut.
    let s = server(|c| c.faults.stall = Some((5, Duration::from_secs(3))));
    let mut sess = target(&s).session();
    let mut req = target(&s).request(50);
    req.deadline = Some(Instant::now() + Duration::from_millis(200));
    let out = sess.think(&req).expect("think");
    assert_eq!(out.stop_reason, StopReason::DeadlineCut);
    assert_eq!(out.thinking_tokens, 5);
    assert!(out.timings.cut_latency_us.is_some(), "{out:?}");
    // Not a speed bound: the stall lasts 3 s and the deadline is at 0.2 s; a cut that
    // waited for the next token would end after the stall.
    assert!(out.timings.thinking_ms < 3000.0, "{out:?}");
}

#[test]
fn fault_slow_first_token() {
    let s = server(|c| c.faults.slow_first_token = Some(Duration::from_millis(300)));
    let mut cfg = ServerConfig::new(s.url(), Dialect::Vllm);
    cfg.first_token_timeout = Duration::from_millis(100);
    let err = Session::new(cfg)
        .expect("s")
        .think(&target(&s).request(5))
        .expect_err("slow");
    assert!(
        matches!(
            err,
            ThinkError::Timeout {
                phase: Phase::FirstToken,
                ..
            }
        ),
        "{err:?}"
    );
    // With a patient client the slow first token is measured.
    let out = target(&s)
        .session()
        .think(&target(&s).request(5))
        .expect("think");
    assert!(out.timings.ttft_ms.is_some_and(|t| t >= 300.0), "{out:?}");
    assert_eq!(out.token_source, TokenSource::Usage);
}

#[test]
fn probes_health_and_models() {
    let s = server(|_| {});
    let sess = target(&s).session();
    sess.health().expect("health");
    assert_eq!(
        sess.models().expect("models"),
        vec!["pace-synthetic".to_string()]
    );
}

#[test]
fn a_prompt_the_oracle_cannot_read_is_a_400_with_the_reason() {
    let s = server(|_| {});
    let mut sess = target(&s).session();
    let req = ThinkRequest::new(
        Template::ChatMl.apply(None, "no observation", &Delimiters::default()),
        5,
    );
    match sess.think(&req) {
        Err(ThinkError::BadRequest {
            phase: Phase::Thinking,
            error,
        }) => assert!(error.message.contains("Planner"), "{error}"),
        other => panic!("expected 400, got {other:?}"),
    }
}

#[test]
fn empty_answer_is_a_typed_error() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let mut req = target(&s).request(5);
    // The answer starts with "Action:": stopping there leaves nothing.
    req.answer_stop = vec!["Action".into()];
    let err = target(&s).session().think(&req).expect_err("empty");
    assert_eq!(err, ThinkError::EmptyAnswer);
}

#[test]
fn deepseek_template_thinks_too() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let prompt = Template::DeepSeek.apply(None, &user_message(2), &Delimiters::default());
    let out = target(&s)
        .session()
        .think(&ThinkRequest::new(prompt, 17))
        .expect("think");
    assert_eq!(out.stop_reason, StopReason::HardBudget);
    assert_eq!(out.thinking_tokens, 17);
    assert_eq!(s.stats().log[1].thinking_received, Some(17));
}

#[test]
fn a_tagged_cut_lands_only_on_the_thought_with_that_tag() {
    let s = server(|_| {});
    let t = target(&s);
    let mut session = t.session();
    let cutter = session.cutter();
    let mut req = t.request(3000);
    req.tag = 7;
    let h = std::thread::spawn(move || {
        while !cutter.is_thinking() {
            std::thread::sleep(Duration::from_millis(1));
        }
        // A cut aimed at another thought (an older job) does nothing ...
        let wrong = cutter.cut_tagged(6);
        // ... the thought's own tag cuts it, once.
        let right = cutter.cut_tagged(7);
        let again = cutter.cut_tagged(7);
        (wrong, right, again)
    });
    let out = session.think(&req).expect("think");
    assert_eq!(h.join().expect("cutter thread"), (false, true, false));
    assert_eq!(out.stop_reason, StopReason::Cut, "{out:?}");
    assert!(out.thinking_tokens < 3000, "{out:?}");
}

/// The in-process virtual model gives what a session gets from the server for the same
/// requests: thinking text, counts, answer and stop reason, over natural ends, hard
/// budgets, budget texts and non-thinking requests, with the prefix cache in play.
#[test]
fn virtual_model_matches_the_server() {
    use pace_llm_bridge::synthetic::VirtualModel;
    let cfg = |c: &mut SyntheticConfig| {
        c.tokens_per_s = 0.0;
        c.think_median_tokens = 60.0;
        c.think_sigma = 0.8;
    };
    let s = server(cfg);
    let mut vcfg = SyntheticConfig::default();
    cfg(&mut vcfg);
    let mut model = VirtualModel::new(vcfg, Arc::new(TestOracle)).expect("virtual model");
    let t = target(&s);
    let mut session = t.session();
    let mut compared = 0;
    let (mut natural, mut budget) = (0, 0);
    for step in 0..24u32 {
        for hard in [8u32, 40, 200] {
            let mut user = user_message(step);
            if step % 3 == 0 {
                user.push_str(&format!("\nThinking budget: about {hard} tokens."));
            }
            let thinking = step % 7 != 5;
            let tpl = if thinking {
                Template::ChatMl
            } else {
                Template::Plain
            };
            let mut req = ThinkRequest::new(tpl.apply(None, &user, &Delimiters::default()), hard);
            req.thinking = thinking;
            req.c_output = 12;
            req.answer_prefix = "Action:".into();
            req.sampling.seed = Some(u64::from(step));
            let real = session.think(&req);
            let virt = model.think(&req, None).map(|v| v.outcome);
            match (real, virt) {
                (Ok(r), Ok(v)) => {
                    let key = |o: &pace_llm_bridge::ThinkOutcome| {
                        (
                            o.stop_reason,
                            o.ended_by,
                            o.thinking.clone(),
                            o.thinking_tokens,
                            o.thinking_chunks,
                            o.answer.clone(),
                            o.answer_tokens,
                        )
                    };
                    assert_eq!(key(&v), key(&r), "step {step} hard {hard}");
                    natural += usize::from(r.stop_reason == StopReason::Natural);
                    budget += usize::from(r.stop_reason == StopReason::HardBudget);
                    compared += 1;
                }
                (r, v) => panic!("step {step} hard {hard}: server {r:?}, virtual {v:?}"),
            }
        }
    }
    assert_eq!(compared, 72);
    assert!(
        natural > 5 && budget > 5,
        "natural {natural}, budget {budget}"
    );
    // Open-loop plan requests: the whole plan in the answer, thinking or not.
    let mut plans = 0;
    for step in 0..12u32 {
        let thinking = step % 3 != 0;
        let tpl = if thinking {
            Template::ChatMl
        } else {
            Template::Plain
        };
        let user = common::plan_message(step, 3 + step % 5);
        let mut req = ThinkRequest::new(tpl.apply(None, &user, &Delimiters::default()), 40);
        req.thinking = thinking;
        req.c_output = 200;
        req.answer_prefix = "Plan:".into();
        req.sampling.seed = Some(u64::from(step));
        let real = session.think(&req).expect("server plan");
        let virt = model.think(&req, None).expect("virtual plan").outcome;
        assert_eq!(
            (&virt.answer, virt.answer_tokens, virt.thinking_tokens),
            (&real.answer, real.answer_tokens, real.thinking_tokens),
            "plan step {step}"
        );
        // The answer opens with `Plan:` once, then one line per planned action.
        assert!(real.answer.starts_with("Plan:\n"), "{:?}", real.answer);
        assert!(!real.answer[5..].contains("Plan:"), "{:?}", real.answer);
        assert_eq!(real.answer.lines().count() as u32, 1 + 3 + step % 5);
        plans += 1;
    }
    assert_eq!(plans, 12);
}

/// A plan request to the server: with p = 1 the answer is the oracle's plan line for
/// line; with the default model some lines are replaced, the same ones on every request.
#[test]
fn a_plan_request_gets_the_oracle_plan_corrupted_per_action() {
    let perfect = server(|c| {
        c.tokens_per_s = 0.0;
        c.p_floor = 1.0;
        c.p_ceil = 1.0;
    });
    let user = common::plan_message(0, 24);
    let oracle: Vec<String> = user
        .lines()
        .filter_map(|l| l.strip_prefix("Planner: "))
        .map(str::to_string)
        .collect();
    let req = {
        let mut r = ThinkRequest::new(
            Template::Plain.apply(None, &user, &Delimiters::default()),
            1,
        );
        r.thinking = false;
        r.c_output = 400;
        r.answer_prefix = "Plan:".into();
        r
    };
    let lines = |answer: &str| -> Vec<String> {
        answer
            .lines()
            .skip(1)
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    let out = target(&perfect).session().think(&req).unwrap();
    assert_eq!(lines(&out.answer), oracle);
    assert_eq!(perfect.stats().log[0].right, Some(true));
    let noisy = server(|c| c.tokens_per_s = 0.0);
    let mut session = target(&noisy).session();
    let a = lines(&session.think(&req).unwrap().answer);
    let b = lines(&session.think(&req).unwrap().answer);
    assert_eq!(a, b, "deterministic");
    assert_eq!(a.len(), oracle.len());
    let replaced = a.iter().zip(&oracle).filter(|(x, y)| x != y).count();
    assert!(
        replaced > 0 && replaced < a.len(),
        "{replaced} of {} replaced",
        a.len()
    );
    assert_eq!(noisy.stats().log[0].right, Some(false));
}

/// `plan_line_p` decides a plan's lines on its own: the oracle's plan at 1 even when
/// every single answer would be wrong, and no line of it at 0 when every answer is right.
/// Closed-loop answers keep their own probability.
#[test]
fn a_plan_line_probability_replaces_the_answers_for_plans_only() {
    let user = common::plan_message(0, 24);
    let oracle: Vec<String> = user
        .lines()
        .filter_map(|l| l.strip_prefix("Planner: "))
        .map(str::to_string)
        .collect();
    let mut req = ThinkRequest::new(
        Template::Plain.apply(None, &user, &Delimiters::default()),
        1,
    );
    req.thinking = false;
    req.c_output = 400;
    req.answer_prefix = "Plan:".into();
    let lines = |answer: &str| {
        answer
            .lines()
            .skip(1)
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    for (plan_line_p, answer_p) in [(1.0, 0.0), (0.0, 1.0)] {
        let srv = server(|c| {
            c.tokens_per_s = 0.0;
            c.p_direct = Some(answer_p);
            c.plan_line_p = Some(plan_line_p);
        });
        let got = lines(&target(&srv).session().think(&req).unwrap().answer);
        assert_eq!(got.len(), oracle.len());
        let kept = got.iter().zip(&oracle).filter(|(a, b)| a == b).count();
        if plan_line_p == 1.0 {
            assert_eq!(got, oracle);
        } else {
            assert_eq!(kept, 0, "{got:?}");
        }
        // A closed-loop answer of the same server follows p_direct.
        let mut one = ThinkRequest::new(
            Template::Plain.apply(None, &user_message(3), &Delimiters::default()),
            1,
        );
        one.thinking = false;
        one.c_output = 12;
        one.answer_prefix = "Action:".into();
        target(&srv).session().think(&one).unwrap();
        assert_eq!(srv.stats().log[1].right, Some(answer_p == 1.0));
    }
    let bad = SyntheticServer::start(
        SyntheticConfig {
            plan_line_p: Some(1.5),
            ..SyntheticConfig::default()
        },
        Arc::new(TestOracle),
    );
    assert!(bad.unwrap_err().to_string().contains("plan_line_p"));
}

/// A request without a thinking block whose answer opens with `Thought:` (ReAct) gets a
/// visible thought of the configured length, then its `Action:` line; the virtual model
/// gives the same answer (the chat endpoint: `chat_endpoint.rs`).
#[test]
fn a_request_that_opens_a_thought_reasons_aloud_then_acts() {
    use pace_llm_bridge::synthetic::VirtualModel;
    let cfg = |c: &mut SyntheticConfig| {
        c.tokens_per_s = 0.0;
        c.think_sigma = 0.0;
        c.thought_median_tokens = 30.0;
        c.p_direct = Some(1.0);
    };
    let srv = server(cfg);
    let mut vcfg = SyntheticConfig::default();
    cfg(&mut vcfg);
    let mut model = VirtualModel::new(vcfg, Arc::new(TestOracle)).unwrap();
    let mut req = ThinkRequest::new(
        Template::Plain.apply(None, &user_message(4), &Delimiters::default()),
        1,
    );
    req.thinking = false;
    req.c_output = 30 + 12;
    req.answer_prefix = pace_llm_bridge::oracle::THOUGHT_PREFIX.into();
    let real = target(&srv).session().think(&req).unwrap();
    let virt = model.think(&req, None).unwrap().outcome;
    assert_eq!(
        (&virt.answer, virt.answer_tokens),
        (&real.answer, real.answer_tokens)
    );
    assert!(real.answer.starts_with("Thought:"), "{:?}", real.answer);
    let (thought, action) = real.answer["Thought:".len()..]
        .split_once('\n')
        .expect("a line break after the thought");
    assert_eq!(thought.split_whitespace().count(), 30, "{thought:?}");
    assert_eq!(
        pace_llm_bridge::oracle::parse_action(action),
        Some("pick(robot1, lettuce1)")
    );
    assert_eq!(srv.stats().log[0].right, Some(true));
    // A cap below the thought: the answer ends inside it, with no action.
    req.c_output = 10;
    let short = target(&srv).session().think(&req).unwrap();
    assert_eq!(pace_llm_bridge::oracle::parse_action(&short.answer), None);
    // Without the opening, no thought: the answer is the action line alone.
    req.c_output = 42;
    req.answer_prefix = "Action:".into();
    let plain = target(&srv).session().think(&req).unwrap();
    assert!(!plain.answer.contains("Thought:"), "{:?}", plain.answer);
    assert!(plain.answer_tokens < 10, "{plain:?}");
}

/// A cut of a virtual thought keeps the tokens due before it and asks for the answer
/// with the early-stopping sentence; its timeline follows the rate model.
#[test]
fn a_virtual_cut_keeps_the_tokens_before_it() {
    use pace_llm_bridge::synthetic::VirtualModel;
    let cfg = SyntheticConfig {
        tokens_per_s: 100.0,
        ttft_base: Duration::from_millis(50),
        prefill_tokens_per_s: 0.0,
        think_median_tokens: 1000.0,
        think_sigma: 0.0,
        ..SyntheticConfig::default()
    };
    let mut model = VirtualModel::new(cfg, Arc::new(TestOracle)).unwrap();
    let req = {
        let mut r = ThinkRequest::new(
            Template::ChatMl.apply(None, &user_message(3), &Delimiters::default()),
            500,
        );
        r.c_output = 12;
        r.answer_prefix = "Action:".into();
        r
    };
    // 50 ms to the first token, then one every 10 ms: by 145 ms ten tokens are due.
    let v = model.think(&req, Some(Duration::from_millis(145))).unwrap();
    assert_eq!(v.outcome.stop_reason, StopReason::Cut);
    assert_eq!(v.outcome.thinking_tokens, 10);
    assert_eq!(v.timeline.thinking.len(), 10);
    assert_eq!(v.timeline.thinking[0], Duration::from_millis(50));
    assert_eq!(v.timeline.thinking_done, Duration::from_millis(145));
    assert_eq!(v.outcome.timings.thinking_ms, 145.0);
    assert!(v.timeline.end > v.timeline.thinking_done);
    assert!(v.outcome.answer.starts_with("Action:"));
    // Uncut, the hard budget ends it after 500 tokens: 50 + 499 x 10 ms.
    let full = model.think(&req, None).unwrap();
    assert_eq!(full.outcome.stop_reason, StopReason::HardBudget);
    assert_eq!(full.timeline.thinking_done, Duration::from_millis(5_040));
    // A cut after the thought is over changes nothing.
    let late = model.think(&req, Some(Duration::from_secs(60))).unwrap();
    assert_eq!(late.outcome.stop_reason, StopReason::HardBudget);
    assert_eq!(model.speed().snapshot().samples, 3);
}
