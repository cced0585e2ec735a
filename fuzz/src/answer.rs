//! Target `answer`: the parsers of the model's answer against a Robotouille state:
//! `pace_executive::prompt::parse_answer` (closed loop), `parse_plan` (open loop),
//! `pace_llm_bridge::oracle::parse_action`, and `pace_sim`'s action text parsers
//! (`parse_action`, `parse_action_tolerant`, `parse_action_any`) and observation parser.
//!
//! Input: byte 0 picks one of three embedded instances, byte 1 how many valid actions
//! (0 to 3, chosen from byte 1) are taken from the initial state first; the rest, as
//! (lossy) UTF-8, is the answer. Checks: an accepted answer is a valid action of the
//! state; a plan is not empty and has no empty line.

use std::sync::OnceLock;

use pace_executive::prompt::{parse_answer, parse_plan};
use pace_sim::{Problem, State};

use crate::Choices;

/// The instances the answers are parsed against.
pub const INSTANCES: [(&str, u64); 3] = [
    ("synchronous/0_cheese_sandwich", 42),
    ("synchronous/3_burger", 84),
    ("asynchronous/5_potato_soup", 42),
];

fn problems() -> &'static [Problem] {
    static P: OnceLock<Vec<Problem>> = OnceLock::new();
    P.get_or_init(|| {
        INSTANCES
            .iter()
            .map(|&(t, s)| Problem::load_instance(t, Some(s)).expect("embedded instance"))
            .collect()
    })
}

/// Most lines of an answer given to the single-action parsers one by one.
const MAX_LINES: usize = 16;

/// The target.
pub fn run(data: &[u8]) {
    let [pick, steps, answer @ ..] = data else {
        return;
    };
    let problems = problems();
    let p = &problems[usize::from(*pick) % problems.len()];
    let mut state = p.initial_state();
    let mut choices = Choices::new(&[*steps]);
    for _ in 0..usize::from(*steps) % 4 {
        let actions = p.valid_actions(&state);
        if actions.is_empty() {
            break;
        }
        let a = actions[choices.below(actions.len())];
        p.step(&mut state, &a).expect("a valid action steps");
    }
    let answer = String::from_utf8_lossy(answer);
    parse(p, &state, &answer);
}

fn parse(p: &Problem, s: &State, answer: &str) {
    let _ = pace_llm_bridge::oracle::parse_action(answer);
    if let Ok(a) = parse_answer(p, s, answer) {
        assert!(p.is_valid(s, &a), "parse_answer accepted an invalid action");
    }
    if let Ok(plan) = parse_plan(p, s, answer) {
        assert!(!plan.is_empty(), "an Ok plan has an action");
        for line in &plan {
            assert!(!line.trim().is_empty(), "a plan line is not blank");
            let _ = p.parse_action_any(s, line);
        }
    }
    for text in std::iter::once(answer).chain(answer.lines().take(MAX_LINES)) {
        if let Ok(a) = p.parse_action(s, text) {
            assert!(p.is_valid(s, &a));
        }
        if let Ok(a) = p.parse_action_tolerant(s, text) {
            assert!(p.is_valid(s, &a));
        }
        let _ = p.parse_action_any(s, text);
    }
    let _ = p.parse_observation(answer);
}
