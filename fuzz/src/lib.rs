//! The bodies of PACE's fuzz targets (`fuzz_targets/*.rs` are one-line wrappers), kept in
//! a library so that the seed generator (`examples/seeds.rs`) and the corpus replay test
//! (`tests/replay.rs`) run the same code without libFuzzer.
//!
//! Every target feeds its input to a parser or decoder that takes untrusted input and
//! checks that it returns `Ok` or `Err` and never panics. Where a result comes back, the
//! target also uses it the way the project does (a decoded message's texts are read, a
//! loaded problem is stepped, a method configuration drives the budget allocator), and
//! asserts the documented properties of the result: a panic in either is a finding.

pub mod actuator_decode;
pub mod answer;
pub mod bus_decode;
pub mod domain_json;
pub mod goal_decode;
pub mod method_toml;
pub mod problem_json;
pub mod raw;
pub mod sse;

use pace_sim::{Action, Problem, State};

/// The fuzz targets, in the order `run.sh` runs them.
pub const TARGETS: &[&str] = &[
    "sse",
    "domain_json",
    "problem_json",
    "answer",
    "method_toml",
    "bus_decode",
    "actuator_decode",
    "goal_decode",
];

/// Runs target `name` on `data` (the replay test and the seed check).
pub fn run_target(name: &str, data: &[u8]) {
    match name {
        "sse" => sse::run(data),
        "domain_json" => domain_json::run(data),
        "problem_json" => problem_json::run(data),
        "answer" => answer::run(data),
        "method_toml" => method_toml::run(data),
        "bus_decode" => bus_decode::run(data),
        "actuator_decode" => actuator_decode::run(data),
        "goal_decode" => goal_decode::run(data),
        other => panic!("no fuzz target {other}"),
    }
}

/// A small deterministic generator for choices derived from the input (xorshift64*).
#[derive(Debug, Clone)]
pub struct Choices(u64);

impl Choices {
    /// A generator seeded from `bytes`.
    pub fn new(bytes: &[u8]) -> Self {
        let mut s = 0x9e37_79b9_7f4a_7c15_u64;
        for &b in bytes {
            s = (s ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        Choices(s | 1)
    }

    /// The next value below `n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        if n == 0 { 0 } else { (v % n as u64) as usize }
    }
}

/// Most valid actions a target looks at in one state (grounding a fuzzed problem can give
/// many).
const MAX_ACTIONS: usize = 4096;

/// Uses a problem the way the executive does: the initial state's observation and valid
/// actions, the observation parsed back, the state encoded and decoded, and a few steps
/// chosen by `choices`. Checks the loader's promises: the encoded state decodes to
/// itself, the observation parses back to the same observable state, every valid action
/// is valid and its text parses back to it.
pub fn exercise_problem(p: &Problem, choices: &mut Choices, steps: usize) {
    let _ = p.goal_description();
    let _ = p.goal_conjunctions();
    let mut state = p.initial_state();
    for _ in 0..=steps {
        check_state(p, &state);
        let actions = valid_actions(p, &state);
        if actions.is_empty() || p.is_goal(&state) {
            return;
        }
        let a = actions[choices.below(actions.len())];
        match p.step(&mut state, &a) {
            Ok(_) => {}
            Err(e) => panic!("a valid action failed to step: {e:?}"),
        }
    }
}

fn valid_actions(p: &Problem, state: &State) -> Vec<Action> {
    let mut out = Vec::new();
    p.for_each_valid_action(state, |a| {
        if out.len() < MAX_ACTIONS {
            out.push(a);
        }
    });
    out
}

fn check_state(p: &Problem, state: &State) {
    let _ = p.true_predicates(state);
    let obs = p.observation_text(state);
    let text = p.state_text(state);
    match p.parse_observation(&text) {
        Ok(back) => assert!(
            back.same_observable(state),
            "the state text does not parse back to the same state:\n{text}"
        ),
        Err(e) => panic!("the state text does not parse back: {e:?}\n{text}"),
    }
    let _ = p.parse_observation(&obs);
    let mut buf = vec![0u8; state.encoded_len()];
    let n = state.encode(&mut buf).expect("encoded_len bytes suffice");
    assert_eq!(n, buf.len(), "encode wrote encoded_len bytes");
    assert_eq!(
        p.decode_state(&buf).as_ref(),
        Ok(state),
        "a state decodes to itself"
    );
    for a in valid_actions(p, state).into_iter().take(64) {
        assert!(p.is_valid(state, &a), "a valid action is valid");
        let t = p.action_text(&a);
        match p.parse_action(state, &t) {
            // Two groundings may share a text (parameters the template does not show).
            Ok(b) => assert_eq!(p.action_text(&b), t, "{t:?} parses back"),
            Err(e) => panic!("the valid action {t:?} does not parse back: {e:?}"),
        }
        let _ = p.category(&a);
    }
}
