//! Target `actuator_decode`: the iceoryx2 actuator protocol's decoders
//! (`pace_drivers::protocol`): `CommandMsg::to_command` and `to_reset` (the robot side
//! reads a command), `StateMsg::to_status`, `submit_result`, `reset_result` and
//! `cancel_result` (the executive
//! reads the actuator's state), each message built from raw bytes as a subscriber finds
//! it in shared memory ([`crate::raw::from_bytes`]).
//!
//! Input: byte 0 picks the message (even: command, odd: state); the rest are its bytes
//! (zero-padded). A decoded value's texts must keep their invariant
//! ([`crate::raw::use_text`]) and the value must encode and decode to itself; a decoded
//! command is resolved against a Robotouille world as the simulated actuator does.

use std::sync::OnceLock;

use pace_drivers::api::{ActuatorStatus, InstanceRef, Outcome};
use pace_drivers::protocol::{CommandMsg, StateMsg};
use pace_drivers::sim::World;
use pace_drivers::time::Nanos;
use pace_drivers::world::SimWorld;

use crate::raw::{from_bytes, use_text};

/// The instance a command is resolved against.
pub const INSTANCE: (&str, u64) = ("synchronous/0_cheese_sandwich", 42);

fn world() -> &'static SimWorld {
    static W: OnceLock<SimWorld> = OnceLock::new();
    W.get_or_init(|| SimWorld::load(INSTANCE.0, Some(INSTANCE.1)).expect("embedded"))
}

/// The target.
pub fn run(data: &[u8]) {
    let Some((&kind, bytes)) = data.split_first() else {
        return;
    };
    if kind % 2 == 0 {
        command(&from_bytes::<CommandMsg>(bytes));
    } else {
        state(&from_bytes::<StateMsg>(bytes));
    }
}

fn command(m: &CommandMsg) {
    if let Ok((task, seed)) = m.to_reset() {
        let again = CommandMsg::reset(m.seq, InstanceRef { task, seed })
            .expect("a decoded reset's task fits the field");
        assert_eq!(
            again.to_reset(),
            Ok((task, seed)),
            "a reset re-encodes to itself"
        );
        // The simulated actuator's world loads it or refuses it, never panics.
        let mut w = world().clone();
        let _ = w.reset_to(InstanceRef { task, seed });
    }
    let Ok(cmd) = m.to_command() else {
        return;
    };
    use_text("command text", &cmd.text);
    assert_eq!(
        CommandMsg::execute(m.seq, &cmd).to_command(),
        Ok(cmd),
        "a command re-encodes to itself"
    );
    let w = world();
    let s = w.initial_state();
    if let Some(a) = w.resolve(&s, &cmd) {
        let _ = w.category(&a);
    }
}

fn state(m: &StateMsg) {
    if let Ok(status) = m.to_status() {
        if let ActuatorStatus::Done {
            outcome: Outcome::Failed { detail, .. },
            ..
        } = &status
        {
            use_text("failure detail", detail);
        }
        let _ = format!("{status:?}");
        let mut again = StateMsg::idle(m.pid, Nanos(m.heartbeat_ns));
        again.set_status(&status);
        assert_eq!(
            again.to_status(),
            Ok(status),
            "a status re-encodes to itself"
        );
    }
    let submit = m.submit_result();
    let mut again = *m;
    again.set_submit_ack(m.ack_seq, &submit);
    assert_eq!(
        again.submit_result(),
        submit,
        "a submit ack re-encodes to itself"
    );
    let reset = m.reset_result();
    let mut again = *m;
    again.set_reset_ack(m.ack_seq, &reset);
    assert_eq!(
        again.reset_result(),
        reset,
        "a reset ack re-encodes to itself"
    );
    let cancel = m.cancel_result();
    let mut again = *m;
    again.set_cancel_ack(m.ack_seq, &cancel);
    assert_eq!(
        again.cancel_result(),
        cancel,
        "a cancel ack re-encodes to itself"
    );
}
