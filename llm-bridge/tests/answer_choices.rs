//! Answers constrained to choices (`ThinkRequest::answer_choices`) against the synthetic
//! server: each dialect's field on both endpoints, only on answer requests, the answer
//! always one of the choices, the notes where nothing could be constrained, the typed
//! errors of a constraint the server refuses, and the virtual model's agreement.

mod common;

use common::{Target, TestOracle, server, user_message};
use pace_llm_bridge::oracle::parse_action;
use pace_llm_bridge::synthetic::{SyntheticServer, VirtualModel};
use pace_llm_bridge::{
    ChatAnswer, Delimiters, Dialect, Endpoint, Phase, StopReason, Template, ThinkError,
    ThinkRequest,
};
use serde_json::Value;
use std::sync::Arc;

/// The oracle's valid actions for `user_message`, and one with every character a grammar
/// or a regex must escape.
fn choices() -> Vec<String> {
    [
        "move(robot1, table1, stove1)",
        "pick(robot1, lettuce1)",
        "cut(robot1, lettuce1, board1)",
        r#"say(robot1, "a|b" \ [c].*)"#,
    ]
    .map(String::from)
    .to_vec()
}

/// A weak model: right one time in ten, every wrong answer an invalid string (when not
/// constrained).
fn weak_server() -> SyntheticServer {
    server(|c| {
        c.tokens_per_s = 0.0;
        c.p_floor = 0.1;
        c.p_ceil = 0.1;
        c.invalid_share = 1.0;
    })
}

fn target(s: &SyntheticServer, dialect: Dialect, endpoint: Endpoint) -> Target {
    Target {
        url: s.url(),
        endpoint,
        dialect,
        extra: Default::default(),
    }
}

/// A request for `step`: thinking (hard budget 5, below what the model wants, so the
/// answer is always a request of its own) or not, the answer line opened with `Action:`.
fn request(step: u32, thinking: bool, choices: &[String]) -> ThinkRequest {
    let tpl = if thinking {
        Template::ChatMl
    } else {
        Template::Plain
    };
    let mut r =
        ThinkRequest::from_template(tpl, None, &user_message(step), &Delimiters::default(), 5);
    r.c_output = 40;
    r.answer_prefix = "Action:".into();
    r.answer_choices = choices.to_vec();
    r.sampling.seed = Some(u64::from(step));
    r
}

/// The constraint fields a request body carries.
fn fields(body: &Value) -> Vec<&'static str> {
    let mut f = Vec::new();
    for k in ["grammar", "regex", "ebnf", "guided_choice"] {
        if !body[k].is_null() {
            f.push(k);
        }
    }
    if !body["structured_outputs"].is_null() {
        f.push("structured_outputs");
    }
    f
}

#[test]
fn a_constrained_answer_is_always_one_of_the_choices() {
    let s = weak_server();
    let cases = [
        (
            Dialect::LlamaCpp,
            Endpoint::Completions,
            ChatAnswer::Auto,
            "grammar",
        ),
        (
            Dialect::Vllm,
            Endpoint::Completions,
            ChatAnswer::Auto,
            "structured_outputs",
        ),
        (
            Dialect::SgLang,
            Endpoint::Completions,
            ChatAnswer::Auto,
            "regex",
        ),
        (
            Dialect::LlamaCpp,
            Endpoint::Chat,
            ChatAnswer::Continue,
            "grammar",
        ),
        (
            Dialect::Vllm,
            Endpoint::Chat,
            ChatAnswer::Continue,
            "structured_outputs",
        ),
        (
            Dialect::SgLang,
            Endpoint::Chat,
            ChatAnswer::Fallback,
            "regex",
        ),
    ];
    let choices = choices();
    let mut seen = std::collections::BTreeSet::new();
    for (dialect, endpoint, chat_answer, field) in cases {
        let t = target(&s, dialect, endpoint);
        let mut cfg = t.config();
        cfg.chat_answer = chat_answer;
        let mut session = pace_llm_bridge::Session::new(cfg).expect("session");
        let (mut right, mut answers) = (0, 0);
        for step in 0..24u32 {
            let thinking = step % 4 != 0;
            let log_from = s.stats().log.len();
            let out = session
                .think(&request(step, thinking, &choices))
                .unwrap_or_else(|e| panic!("{dialect:?} {endpoint:?} step {step}: {e}"));
            let case = format!("{dialect:?} {endpoint:?} step {step}: {out:?}");
            // Exactly one of the choices after `Action: `, nothing else.
            let action = out.answer.strip_prefix("Action: ").expect(&case);
            assert!(choices.iter().any(|c| c == action), "{case}");
            assert_eq!(parse_action(&out.answer), Some(action), "{case}");
            assert_eq!(out.answer_constraint, dialect.constraint_field(), "{case}");
            assert!(out.answer_constraint_note.is_none(), "{case}");
            if thinking {
                assert_eq!(out.stop_reason, StopReason::HardBudget, "{case}");
            }
            // The choices went only into the answer request, in the dialect's field.
            let log = &s.stats().log[log_from..];
            assert_eq!(log.len(), 1 + usize::from(thinking), "{case}");
            if thinking {
                assert!(fields(&log[0].body).is_empty(), "thinking request: {case}");
            }
            let answer = log.last().expect("answer request");
            assert_eq!(fields(&answer.body), [field], "{case}");
            right += usize::from(answer.right == Some(true));
            answers += 1;
            seen.insert(action.to_string());
        }
        // The weak model is mostly wrong, yet never outside the choices.
        assert!(
            right < answers / 2,
            "{dialect:?} {endpoint:?}: {right} right of {answers}"
        );
    }
    // Wrong answers are drawn from the choices, the escaped one among them.
    assert_eq!(seen.len(), choices.len(), "{seen:?}");
}

#[test]
fn the_same_weak_model_unconstrained_answers_invalid_strings() {
    // The control for the test above: without choices, most answers are not valid.
    let s = weak_server();
    let t = target(&s, Dialect::LlamaCpp, Endpoint::Completions);
    let mut session = t.session();
    let valid = choices();
    let invalid = (0..24u32)
        .filter(|&step| {
            let out = session.think(&request(step, true, &[])).expect("think");
            assert_eq!(out.answer_constraint, None);
            assert!(out.answer_constraint_note.is_none());
            let a = parse_action(&out.answer).unwrap_or("");
            !valid.iter().any(|c| c == a)
        })
        .count();
    assert!(invalid > 12, "{invalid} of 24 invalid");
    assert!(s.stats().log.iter().all(|r| fields(&r.body).is_empty()));
}

#[test]
fn choices_that_leave_out_the_right_action_give_another_choice() {
    let s = server(|c| {
        c.tokens_per_s = 0.0;
        c.p_floor = 1.0;
        c.p_ceil = 1.0;
    });
    let t = target(&s, Dialect::Vllm, Endpoint::Completions);
    let mut session = t.session();
    // The planner's action (pick) is not allowed.
    let allowed = vec![
        "move(robot1, table1, stove1)".to_string(),
        "cut(robot1, lettuce1, board1)".to_string(),
    ];
    for step in 0..8 {
        let out = session
            .think(&request(step, true, &allowed))
            .expect("think");
        let a = parse_action(&out.answer).expect("action");
        assert!(allowed.iter().any(|c| c == a), "{out:?}");
        assert_eq!(s.stats().log.last().expect("log").right, Some(false));
    }
    // Allowed, the right action is given as often as unconstrained (here: always).
    let out = session.think(&request(1, true, &choices())).expect("think");
    assert_eq!(parse_action(&out.answer), Some("pick(robot1, lettuce1)"));
}

#[test]
fn the_generic_dialect_and_in_stream_answers_say_they_were_not_constrained() {
    let s = weak_server();
    // The generic OpenAI API has no field for choices: none is sent, and the outcome says so.
    for endpoint in [Endpoint::Completions, Endpoint::Chat] {
        let mut session = target(&s, Dialect::OpenAi, endpoint).session();
        let out = session.think(&request(2, true, &choices())).expect("think");
        assert_eq!(out.answer_constraint, None);
        let note = out.answer_constraint_note.expect("note");
        assert!(
            note.contains("OpenAi") && note.contains("not constrained"),
            "{note}"
        );
    }
    assert!(s.stats().log.iter().all(|r| fields(&r.body).is_empty()));
    // On the chat endpoint a thought that ends by itself brings its answer in the same
    // stream, which carries no constraint.
    let short = server(|c| {
        c.tokens_per_s = 0.0;
        c.think_median_tokens = 10.0;
        c.think_sigma = 0.0;
    });
    let mut session = target(&short, Dialect::Vllm, Endpoint::Chat).session();
    let mut req = request(2, true, &choices());
    req.hard_budget = 400;
    let out = session.think(&req).expect("think");
    assert_eq!(out.stop_reason, StopReason::Natural, "{out:?}");
    assert_eq!(out.answer_constraint, None);
    assert!(
        out.answer_constraint_note
            .as_deref()
            .is_some_and(|n| n.contains("thinking stream")),
        "{out:?}"
    );
    assert_eq!(short.stats().log.len(), 1);
    assert!(fields(&short.stats().log[0].body).is_empty());
}

#[test]
fn a_constraint_the_server_refuses_is_a_typed_bad_request() {
    let s = weak_server();
    let t = target(&s, Dialect::LlamaCpp, Endpoint::Completions);
    let mut session = t.session();
    // A grammar the server cannot read (extra fields override the bridge's own, in every
    // request: here the answer request is the only one).
    let mut req = request(3, false, &choices());
    req.sampling
        .extra
        .insert("grammar".into(), Value::String("root ::= [a-z]+".into()));
    match session.think(&req) {
        Err(ThinkError::BadRequest {
            phase: Phase::Answer,
            error,
        }) => assert!(error.message.contains("grammar"), "{error}"),
        other => panic!("expected a 400 in the answer phase, got {other:?}"),
    }
    // Two constraint fields at once.
    let mut req = request(3, false, &choices());
    req.sampling
        .extra
        .insert("regex".into(), Value::String("a|b".into()));
    match session.think(&req) {
        Err(ThinkError::BadRequest { error, .. }) => {
            assert!(
                error.message.contains("only one answer constraint"),
                "{error}"
            )
        }
        other => panic!("expected a 400, got {other:?}"),
    }
    // A choice list that allows nothing.
    let mut vllm = target(&s, Dialect::Vllm, Endpoint::Completions).session();
    let mut req = request(3, false, &choices());
    req.sampling.extra.insert(
        "structured_outputs".into(),
        serde_json::json!({"choice": []}),
    );
    assert!(matches!(
        vllm.think(&req),
        Err(ThinkError::BadRequest { .. })
    ));
    // An empty choice is the caller's mistake, found before anything is sent.
    let before = s.stats().requests;
    let req = request(3, true, &["pick(robot1, lettuce1)".into(), " ".into()]);
    assert!(matches!(
        session.think(&req),
        Err(ThinkError::InvalidRequest(m)) if m.contains("answer_choices[1]")
    ));
    assert_eq!(s.stats().requests, before);
}

#[test]
fn the_virtual_model_answers_the_same_choices_as_the_server() {
    let s = weak_server();
    let vcfg = pace_llm_bridge::synthetic::SyntheticConfig {
        tokens_per_s: 0.0,
        p_floor: 0.1,
        p_ceil: 0.1,
        invalid_share: 1.0,
        ..Default::default()
    };
    let mut model = VirtualModel::new(vcfg, Arc::new(TestOracle)).expect("model");
    let mut session = target(&s, Dialect::Vllm, Endpoint::Completions).session();
    for step in 0..16u32 {
        let req = request(step, step % 3 != 0, &choices());
        let real = session.think(&req).expect("server");
        let virt = model.think(&req, None).expect("virtual").outcome;
        assert_eq!(
            (&virt.answer, virt.thinking_tokens, virt.answer_constraint),
            (&real.answer, real.thinking_tokens, real.answer_constraint),
            "step {step}"
        );
    }
    let req = request(1, true, &["pick(robot1, lettuce1)".into(), String::new()]);
    assert!(matches!(
        model.think(&req, None),
        Err(ThinkError::InvalidRequest(m)) if m.contains("answer_choices[1]")
    ));
}
