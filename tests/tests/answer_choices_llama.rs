//! Answers constrained to the valid actions against a real `llama-server` (SmolLM2-135M
//! on CPU, provisioned by `llm-bridge/tests/real-server/provision.sh`): the bridge's GBNF
//! `grammar` is honoured on `/v1/completions`, the native `/completion` and the chat
//! endpoint (`--jinja`, continuation and fallback), so every answer is one of the choices,
//! escapes included; a grammar the server refuses is a typed 400 of the answer phase.
//! The unconstrained control shows that the tiny model alone does not manage this.

use pace_llm_bridge::oracle::parse_action;
use pace_llm_bridge::real_server::LlamaServer;
use pace_llm_bridge::{
    ChatAnswer, ConstraintField, Delimiters, Dialect, Endpoint, Phase, ServerConfig, Session,
    Template, ThinkError, ThinkRequest,
};
use pace_sim::Problem;

/// The executive's prompt for the first state of the cheese sandwich, and its valid
/// actions plus one choice with every character a GBNF literal must escape.
fn prompt_and_choices() -> (String, Vec<String>) {
    let p = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).expect("problem");
    let s = p.initial_state();
    let obs = p.state_text(&s);
    let valid = p.valid_action_texts(&s);
    let user = pace_executive::prompt::user_message(&pace_executive::prompt::PromptParts {
        goal: p.goal_description(),
        observation: &obs,
        valid_actions: &valid,
        history: None,
        feedback: None,
        budget_text: None,
        plan: false,
        thought: false,
    });
    let mut choices = valid;
    choices.push(r#"say(robot1, "a\b" [c])"#.into());
    (user, choices)
}

fn request(user: &str, choices: &[String], thinking: bool, seed: u64) -> ThinkRequest {
    let tpl = if thinking {
        Template::ChatMl
    } else {
        Template::Plain
    };
    let mut r = ThinkRequest::from_template(
        tpl,
        Some(pace_executive::prompt::SYSTEM),
        user,
        &Delimiters::default(),
        8,
    );
    r.c_output = 40;
    r.answer_prefix = "Action:".into();
    r.answer_choices = choices.to_vec();
    // Sampling at temperature 1 with several seeds: the grammar, not luck, keeps the
    // answers inside the choices.
    r.sampling.temperature = 1.0;
    r.sampling.seed = Some(seed);
    r
}

/// The action of a constrained answer, which must be exactly `Action: <choice>`.
fn choice_of<'a>(answer: &'a str, choices: &[String]) -> &'a str {
    let a = answer
        .strip_prefix("Action: ")
        .unwrap_or_else(|| panic!("not `Action: ...`: {answer:?}"));
    assert!(choices.iter().any(|c| c == a), "not a choice: {answer:?}");
    assert_eq!(parse_action(answer), Some(a));
    a
}

#[test]
fn llama_server_keeps_constrained_answers_inside_the_choices() {
    let (user, choices) = prompt_and_choices();
    let server = LlamaServer::start(2, 4096, &[])
        .unwrap_or_else(|e| panic!("real llama-server unavailable: {e}"));
    let mut given = std::collections::BTreeSet::new();
    for dialect in [Dialect::LlamaCpp, Dialect::LlamaCppNative] {
        let mut s = Session::new(ServerConfig::new(server.url(), dialect)).expect("session");
        for seed in 0..5u64 {
            let req = request(&user, &choices, seed % 2 == 1, seed);
            let out = s.think(&req).unwrap_or_else(|e| {
                panic!("{dialect:?} seed {seed}: {e}\n{}", server.log_tail(20))
            });
            assert_eq!(out.answer_constraint, Some(ConstraintField::Grammar));
            given.insert(choice_of(&out.answer, &choices).to_string());
        }
    }
    eprintln!("constrained answers on the completions endpoints: {given:?}");

    // The control: the same requests without choices leave the choices mostly.
    let mut s = Session::new(ServerConfig::new(server.url(), Dialect::LlamaCpp)).expect("session");
    let outside = (0..5u64)
        .filter(|&seed| {
            let out = s
                .think(&request(&user, &[], seed % 2 == 1, seed))
                .expect("think");
            let a = out.answer.strip_prefix("Action: ").unwrap_or(&out.answer);
            !choices.iter().any(|c| c == a.trim_end())
        })
        .count();
    eprintln!("unconstrained answers outside the choices: {outside} of 5");
    assert!(
        outside > 0,
        "the tiny model alone named a choice every time"
    );

    // A grammar llama-server cannot parse: its 400, typed, in the answer phase.
    let mut req = request(&user, &choices, false, 1);
    req.sampling
        .extra
        .insert("grammar".into(), serde_json::json!("root ::= \"a"));
    match s.think(&req) {
        Err(ThinkError::BadRequest {
            phase: Phase::Answer,
            error,
        }) => assert!(
            error.message.to_ascii_lowercase().contains("grammar"),
            "{error}"
        ),
        other => panic!("expected a 400 in the answer phase, got {other:?}"),
    }
}

#[test]
fn llama_server_honours_the_grammar_on_the_chat_endpoint() {
    let (user, choices) = prompt_and_choices();
    let template = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../llm-bridge/tests/real-server/think.jinja"
    );
    let server = LlamaServer::start(2, 4096, &["--jinja", "--chat-template-file", template])
        .unwrap_or_else(|e| panic!("real llama-server unavailable: {e}"));
    for answer in [ChatAnswer::Continue, ChatAnswer::Fallback] {
        let mut cfg = ServerConfig::new(server.url(), Dialect::LlamaCpp);
        cfg.endpoint = Endpoint::Chat;
        cfg.chat_answer = answer;
        let mut s = Session::new(cfg).expect("session");
        for seed in 0..4u64 {
            // Thinking at budget 8: the bridge cuts the thought and asks for the answer in
            // a request of its own, which carries the grammar.
            let out = s
                .think(&request(&user, &choices, true, seed))
                .unwrap_or_else(|e| panic!("{answer:?} seed {seed}: {e}\n{}", server.log_tail(20)));
            assert_eq!(out.chat_answer, Some(answer), "{out:?}");
            assert_eq!(
                out.answer_constraint,
                Some(ConstraintField::Grammar),
                "{out:?}"
            );
            choice_of(&out.answer, &choices);
        }
    }
}
