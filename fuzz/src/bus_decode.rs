//! Target `bus_decode`: `Wire::decode` of the executive's five bus messages
//! (`pace_executive::run::bus`), each built from raw bytes as a subscriber finds them in
//! shared memory ([`crate::raw::from_bytes`]).
//!
//! Input: byte 0 picks the message (0 grant, 1 progress, 2 proposal, 3 watchdog, 4 step,
//! modulo 5); the rest are the message's bytes (zero-padded). A decoded event's texts
//! must keep their invariant ([`crate::raw::use_text`]) and the event must encode and
//! decode to itself. A grant's state bytes are also decoded against a Robotouille
//! instance (`Problem::decode_state`, as the reasoning thread does) and the state used.

use std::sync::OnceLock;

use pace_executive::events::{ExecEvent, Proposal};
use pace_executive::run::bus::{GrantMsg, ProgressMsg, ProposalMsg, StepMsg, WatchdogMsg, Wire};
use pace_sim::{Problem, State};

use crate::Choices;
use crate::raw::{from_bytes, use_text};

/// The instance a grant's state is decoded against.
pub const INSTANCE: (&str, u64) = ("synchronous/0_cheese_sandwich", 42);

fn problem() -> &'static Problem {
    static P: OnceLock<Problem> = OnceLock::new();
    P.get_or_init(|| Problem::load_instance(INSTANCE.0, Some(INSTANCE.1)).expect("embedded"))
}

/// Decodes `m`; if it is an event, checks that it re-encodes to the same event (compared
/// through `Debug`, so that a NaN float compares equal) and returns it.
fn decode<T: Wire>(m: &T, texts: impl Fn(&T::Event)) -> Option<T::Event>
where
    T::Event: core::fmt::Debug,
{
    let e = m.decode().ok()?;
    texts(&e);
    let again = T::encode(&e).decode();
    assert_eq!(
        format!("{again:?}"),
        format!("{:?}", Ok::<_, ()>(&e)),
        "an event re-encodes to itself"
    );
    Some(e)
}

fn proposal_texts(p: &Proposal) {
    use_text("proposal answer", &p.answer);
    use_text("proposal detail", &p.detail);
}

fn step_texts(e: &ExecEvent) {
    match e {
        ExecEvent::Step(s) => use_text("step action", &s.action),
        ExecEvent::End(end) => use_text("episode end detail", &end.detail),
        ExecEvent::Start { .. } | ExecEvent::Actuator(_) => {}
    }
}

/// The target.
pub fn run(data: &[u8]) {
    let Some((&kind, bytes)) = data.split_first() else {
        return;
    };
    match kind % 5 {
        0 => grant(bytes),
        1 => {
            decode(&from_bytes::<ProgressMsg>(bytes), |_| {});
        }
        2 => {
            decode(&from_bytes::<ProposalMsg>(bytes), proposal_texts);
        }
        3 => {
            decode(&from_bytes::<WatchdogMsg>(bytes), |_| {});
        }
        _ => {
            decode(&from_bytes::<StepMsg>(bytes), step_texts);
        }
    }
}

fn grant(bytes: &[u8]) {
    let m = from_bytes::<GrantMsg>(bytes);
    let _ = decode(&m, |_| {});
    let p = problem();
    let state_bytes = m.state_bytes();
    let Ok(state) = p.decode_state(state_bytes) else {
        return;
    };
    let mut buf = vec![0u8; state.encoded_len()];
    let n = state.encode(&mut buf).expect("encoded_len bytes suffice");
    assert_eq!(
        &buf[..n],
        state_bytes,
        "a decoded state encodes to its bytes"
    );
    use_state(p, state, &mut Choices::new(bytes));
}

/// Uses a decoded state as the reasoning thread and the oracle do: its text, its valid
/// actions (each parsed back from its text), a step.
fn use_state(p: &Problem, mut state: State, choices: &mut Choices) {
    let _ = p.is_goal(&state);
    let _ = p.true_predicates(&state);
    let text = p.state_text(&state);
    let _ = p.observation_text(&state);
    let _ = p.parse_observation(&text);
    let actions = p.valid_actions(&state);
    for a in actions.iter().take(64) {
        let t = p.action_text(a);
        let _ = p.parse_action(&state, &t);
        let _ = p.predict(&state, a);
    }
    if !actions.is_empty() {
        let a = actions[choices.below(actions.len())];
        let _ = p.step(&mut state, &a);
        let _ = p.state_text(&state);
    }
}
