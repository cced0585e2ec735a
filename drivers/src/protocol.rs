//! The wire format of the iceoryx2 actuator protocol (schema: `drivers/PROTOCOL.md`).
//!
//! Two publish-subscribe services and two event services, all under a per-run prefix `P`:
//!
//! | service | pattern | payload | writer -> reader |
//! |---|---|---|---|
//! | `P/actuator/command` | publish-subscribe | [`CommandMsg`] | executive -> actuator |
//! | `P/actuator/command` | event | id 1 = "new command" | executive -> actuator |
//! | `P/actuator/state` | publish-subscribe | [`StateMsg`] | actuator -> executive(s) |
//! | `P/actuator/state` | event | id 1 = "new state" | actuator -> executive(s) |
//!
//! Messages are `#[repr(C)]`, fixed size, [`ZeroCopySend`]; enums travel as `u32` codes
//! so that a C or C++ robot driver can produce them.

use iceoryx2::prelude::ZeroCopySend;
use iceoryx2_bb_container::string::StaticString;
use iceoryx2_bb_container::string::String as _;

use crate::api::{
    ACTION_TEXT_CAPACITY, ActionCategory, ActionCommand, ActionId, ActuatorStatus, CancelError,
    DETAIL_CAPACITY, FailureReason, InstanceRef, Outcome, ResetError, SubmitError,
    TransportFailure, WorldFingerprint, exact_text, text_is_valid,
};
use crate::time::{MonoTime, Nanos};

/// Protocol version; a reader drops messages of another version as malformed.
pub const PROTOCOL_VERSION: u32 = 1;

/// Service name suffix of the command services.
pub const COMMAND_SERVICE: &str = "actuator/command";
/// Service name suffix of the state services.
pub const STATE_SERVICE: &str = "actuator/state";

/// The full name of a service under `prefix` (`"{prefix}/{suffix}"`).
pub fn service_name(prefix: &str, suffix: &str) -> String {
    let prefix = prefix.trim_end_matches('/');
    if prefix.is_empty() {
        suffix.to_owned()
    } else {
        format!("{prefix}/{suffix}")
    }
}

/// [`CommandMsg::kind`]: execute an action.
pub const CMD_EXECUTE: u32 = 1;
/// [`CommandMsg::kind`]: cancel the running step.
pub const CMD_CANCEL: u32 = 2;
/// [`CommandMsg::kind`]: reset the world to an instance's initial state (`text` the
/// task, `action_id` the seed when `step` is 1, the unseeded base task when it is 0).
pub const CMD_RESET: u32 = 3;

/// A command from the executive to the actuator.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceActuatorCommandV1")]
#[repr(C)]
pub struct CommandMsg {
    /// [`PROTOCOL_VERSION`].
    pub version: u32,
    /// [`CMD_EXECUTE`] or [`CMD_CANCEL`].
    pub kind: u32,
    /// Request number, strictly increasing per executive; echoed as [`StateMsg::ack_seq`].
    pub seq: u64,
    /// Step number (for cancel: the step to cancel).
    pub step: u32,
    /// [`ActionCategory`] code.
    pub category: u32,
    /// World-defined action encoding.
    pub action_id: u64,
    /// The executive's expected duration, ns.
    pub nominal_ns: u64,
    /// Hard deadline on `CLOCK_MONOTONIC`, ns; 0 = none.
    pub deadline_ns: u64,
    /// The action text (ASCII).
    pub text: StaticString<ACTION_TEXT_CAPACITY>,
}

impl CommandMsg {
    /// An execute command.
    pub fn execute(seq: u64, cmd: &ActionCommand) -> Self {
        CommandMsg {
            version: PROTOCOL_VERSION,
            kind: CMD_EXECUTE,
            seq,
            step: cmd.step,
            category: u32::from(cmd.category.code()),
            action_id: cmd.action.0,
            nominal_ns: cmd.nominal.0,
            deadline_ns: cmd.deadline.map_or(0, |d| d.0.max(1)),
            text: cmd.text,
        }
    }

    /// A cancel command.
    pub fn cancel(seq: u64, step: u32) -> Self {
        CommandMsg {
            version: PROTOCOL_VERSION,
            kind: CMD_CANCEL,
            seq,
            step,
            category: u32::from(ActionCategory::Noop.code()),
            action_id: 0,
            nominal_ns: 0,
            deadline_ns: 0,
            text: StaticString::new(),
        }
    }

    /// A reset command; `None` when the task name does not fit the text field (or is not
    /// ASCII).
    pub fn reset(seq: u64, instance: InstanceRef<'_>) -> Option<Self> {
        Some(CommandMsg {
            version: PROTOCOL_VERSION,
            kind: CMD_RESET,
            seq,
            step: u32::from(instance.seed.is_some()),
            category: u32::from(ActionCategory::Noop.code()),
            action_id: instance.seed.unwrap_or(0),
            nominal_ns: 0,
            deadline_ns: 0,
            text: exact_text(instance.task).ok()?,
        })
    }

    /// The task (text) and seed of a reset message. Malformed: another version, not a
    /// reset, a `step` other than 0 or 1, or a text that breaks its invariant.
    pub fn to_reset(&self) -> Result<(&str, Option<u64>), TransportFailure> {
        if self.version != PROTOCOL_VERSION || self.kind != CMD_RESET || self.step > 1 {
            return Err(TransportFailure::Malformed);
        }
        if !text_is_valid(&self.text) {
            return Err(TransportFailure::Malformed);
        }
        let task =
            core::str::from_utf8(self.text.as_bytes()).map_err(|_| TransportFailure::Malformed)?;
        Ok((task, (self.step == 1).then_some(self.action_id)))
    }

    /// The action command carried by an execute message. Malformed: another version,
    /// not an execute command, an unknown category, or a text that breaks its invariant
    /// ([`text_is_valid`]: too long for the field, or not ASCII).
    pub fn to_command(&self) -> Result<ActionCommand, TransportFailure> {
        if self.version != PROTOCOL_VERSION || self.kind != CMD_EXECUTE {
            return Err(TransportFailure::Malformed);
        }
        if !text_is_valid(&self.text) {
            return Err(TransportFailure::Malformed);
        }
        let category = u8::try_from(self.category)
            .ok()
            .and_then(ActionCategory::from_code)
            .ok_or(TransportFailure::Malformed)?;
        Ok(ActionCommand {
            step: self.step,
            action: ActionId(self.action_id),
            text: self.text,
            category,
            nominal: Nanos(self.nominal_ns),
            deadline: (self.deadline_ns != 0).then_some(MonoTime(self.deadline_ns)),
        })
    }
}

/// [`StateMsg::status`]: idle.
pub const ST_IDLE: u32 = 0;
/// [`StateMsg::status`]: running `step`.
pub const ST_RUNNING: u32 = 1;
/// [`StateMsg::status`]: `step` ended with `outcome`.
pub const ST_DONE: u32 = 2;

/// [`StateMsg::outcome`]: succeeded.
pub const OUT_SUCCEEDED: u32 = 1;
/// [`StateMsg::outcome`]: failed with `failure`.
pub const OUT_FAILED: u32 = 2;
/// [`StateMsg::outcome`]: cancelled.
pub const OUT_CANCELLED: u32 = 3;

/// [`StateMsg::ack`]: no command handled yet.
pub const ACK_NONE: u32 = 0;
/// [`StateMsg::ack`]: execute accepted.
pub const ACK_ACCEPTED: u32 = 1;
/// [`StateMsg::ack`]: execute refused, busy with `ack_running_step`.
pub const ACK_BUSY: u32 = 2;
/// [`StateMsg::ack`]: execute refused, invalid action.
pub const ACK_INVALID: u32 = 3;
/// [`StateMsg::ack`]: execute refused, deadline passed.
pub const ACK_DEADLINE_PASSED: u32 = 4;
/// [`StateMsg::ack`]: cancel done.
pub const ACK_CANCELLED: u32 = 5;
/// [`StateMsg::ack`]: cancel refused, nothing running.
pub const ACK_NOT_RUNNING: u32 = 6;
/// [`StateMsg::ack`]: cancel refused, `ack_running_step` is running.
pub const ACK_WRONG_STEP: u32 = 7;
/// [`StateMsg::ack`]: the command was malformed.
pub const ACK_MALFORMED: u32 = 8;
/// [`StateMsg::ack`]: reset done; the message's `world` is the new world.
pub const ACK_RESET: u32 = 9;
/// [`StateMsg::ack`]: reset refused, this actuator cannot reset its world.
pub const ACK_RESET_UNSUPPORTED: u32 = 10;
/// [`StateMsg::ack`]: reset refused, unknown instance.
pub const ACK_UNKNOWN_INSTANCE: u32 = 11;

/// The actuator's state, published on every change and at least once per heartbeat period.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceActuatorStateV1")]
#[repr(C)]
pub struct StateMsg {
    /// [`PROTOCOL_VERSION`].
    pub version: u32,
    /// [`ST_IDLE`], [`ST_RUNNING`] or [`ST_DONE`].
    pub status: u32,
    /// Publication counter (heartbeats included).
    pub seq: u64,
    /// The last command handled ([`CommandMsg::seq`]); 0 = none.
    pub ack_seq: u64,
    /// The result of that command (`ACK_*`).
    pub ack: u32,
    /// For [`ACK_BUSY`] / [`ACK_WRONG_STEP`]: the running step.
    pub ack_running_step: u32,
    /// The step the status is about.
    pub step: u32,
    /// For [`ST_DONE`]: `OUT_*`.
    pub outcome: u32,
    /// For [`OUT_FAILED`]: a [`FailureReason`] code.
    pub failure: u32,
    /// The actuator process id.
    pub pid: u32,
    /// Start of `step`, `CLOCK_MONOTONIC` ns.
    pub start_ns: u64,
    /// Expected end of `step`, ns.
    pub expected_end_ns: u64,
    /// Actual end of `step` (for [`ST_DONE`]), ns.
    pub end_ns: u64,
    /// World fingerprint after the last ended action.
    pub world: u64,
    /// When this message was published, ns.
    pub sent_ns: u64,
    /// The actuator's heartbeat period, ns (the reader's liveness timeout should be a few
    /// periods).
    pub heartbeat_ns: u64,
    /// For [`OUT_FAILED`]: a detail text.
    pub detail: StaticString<DETAIL_CAPACITY>,
}

impl StateMsg {
    /// Whether `other` says nothing new against this one: the same status, step, end,
    /// acknowledgement and world (a heartbeat; its counter and timestamps differ).
    pub fn same_news(&self, other: &StateMsg) -> bool {
        (
            self.status,
            self.step,
            self.outcome,
            self.ack_seq,
            self.ack,
            self.end_ns,
            self.world,
            self.pid,
        ) == (
            other.status,
            other.step,
            other.outcome,
            other.ack_seq,
            other.ack,
            other.end_ns,
            other.world,
            other.pid,
        )
    }

    /// An idle message with nothing acknowledged.
    pub fn idle(pid: u32, heartbeat: Nanos) -> Self {
        StateMsg {
            version: PROTOCOL_VERSION,
            status: ST_IDLE,
            seq: 0,
            ack_seq: 0,
            ack: ACK_NONE,
            ack_running_step: 0,
            step: 0,
            outcome: 0,
            failure: 0,
            pid,
            start_ns: 0,
            expected_end_ns: 0,
            end_ns: 0,
            world: 0,
            sent_ns: 0,
            heartbeat_ns: heartbeat.0,
            detail: StaticString::new(),
        }
    }

    /// Writes `status` into the status fields (ack fields unchanged).
    pub fn set_status(&mut self, status: &ActuatorStatus) {
        self.outcome = 0;
        self.failure = 0;
        self.detail = StaticString::new();
        match *status {
            ActuatorStatus::Idle | ActuatorStatus::Lost { .. } => {
                self.status = ST_IDLE;
            }
            ActuatorStatus::Running {
                step,
                start,
                expected_end,
            } => {
                self.status = ST_RUNNING;
                self.step = step;
                self.start_ns = start.0;
                self.expected_end_ns = expected_end.0;
                self.end_ns = 0;
            }
            ActuatorStatus::Done {
                step,
                outcome,
                start,
                expected_end,
                end,
                world,
            } => {
                self.status = ST_DONE;
                self.step = step;
                self.start_ns = start.0;
                self.expected_end_ns = expected_end.0;
                self.end_ns = end.0;
                self.world = world.0;
                match outcome {
                    Outcome::Succeeded => self.outcome = OUT_SUCCEEDED,
                    Outcome::Cancelled => self.outcome = OUT_CANCELLED,
                    Outcome::Failed { reason, detail } => {
                        self.outcome = OUT_FAILED;
                        self.failure = u32::from(reason.code());
                        self.detail = detail;
                    }
                }
            }
        }
    }

    /// Records the result of handling command `seq`.
    pub fn set_submit_ack(&mut self, seq: u64, result: &Result<(), SubmitError>) {
        self.ack_seq = seq;
        self.ack_running_step = 0;
        self.ack = match result {
            Ok(()) => ACK_ACCEPTED,
            Err(SubmitError::Busy { running }) => {
                self.ack_running_step = *running;
                ACK_BUSY
            }
            Err(SubmitError::InvalidAction) => ACK_INVALID,
            Err(SubmitError::DeadlinePassed) => ACK_DEADLINE_PASSED,
            Err(_) => ACK_MALFORMED,
        };
    }

    /// Records the result of handling cancel command `seq`.
    pub fn set_cancel_ack(&mut self, seq: u64, result: &Result<(), CancelError>) {
        self.ack_seq = seq;
        self.ack_running_step = 0;
        self.ack = match result {
            Ok(()) => ACK_CANCELLED,
            Err(CancelError::NotRunning) => ACK_NOT_RUNNING,
            Err(CancelError::WrongStep { running }) => {
                self.ack_running_step = *running;
                ACK_WRONG_STEP
            }
            Err(_) => ACK_MALFORMED,
        };
    }

    /// Records the result of handling reset command `seq`.
    pub fn set_reset_ack(&mut self, seq: u64, result: &Result<(), ResetError>) {
        self.ack_seq = seq;
        self.ack_running_step = 0;
        self.ack = match result {
            Ok(()) => ACK_RESET,
            Err(ResetError::Busy { running }) => {
                self.ack_running_step = *running;
                ACK_BUSY
            }
            Err(ResetError::Unsupported) => ACK_RESET_UNSUPPORTED,
            Err(ResetError::UnknownInstance) => ACK_UNKNOWN_INSTANCE,
            Err(_) => ACK_MALFORMED,
        };
    }

    /// Records a malformed command `seq`.
    pub fn set_malformed_ack(&mut self, seq: u64) {
        self.ack_seq = seq;
        self.ack = ACK_MALFORMED;
        self.ack_running_step = 0;
    }

    /// The status this message describes. Malformed: another version, an unknown
    /// status, outcome or failure code, or a failure detail that breaks its invariant
    /// ([`text_is_valid`]).
    pub fn to_status(&self) -> Result<ActuatorStatus, TransportFailure> {
        if self.version != PROTOCOL_VERSION {
            return Err(TransportFailure::Malformed);
        }
        match self.status {
            ST_IDLE => Ok(ActuatorStatus::Idle),
            ST_RUNNING => Ok(ActuatorStatus::Running {
                step: self.step,
                start: MonoTime(self.start_ns),
                expected_end: MonoTime(self.expected_end_ns),
            }),
            ST_DONE => {
                let outcome = match self.outcome {
                    OUT_SUCCEEDED => Outcome::Succeeded,
                    OUT_CANCELLED => Outcome::Cancelled,
                    OUT_FAILED if !text_is_valid(&self.detail) => {
                        return Err(TransportFailure::Malformed);
                    }
                    OUT_FAILED => Outcome::Failed {
                        reason: u8::try_from(self.failure)
                            .ok()
                            .and_then(FailureReason::from_code)
                            .ok_or(TransportFailure::Malformed)?,
                        detail: self.detail,
                    },
                    _ => return Err(TransportFailure::Malformed),
                };
                Ok(ActuatorStatus::Done {
                    step: self.step,
                    outcome,
                    start: MonoTime(self.start_ns),
                    expected_end: MonoTime(self.expected_end_ns),
                    end: MonoTime(self.end_ns),
                    world: WorldFingerprint(self.world),
                })
            }
            _ => Err(TransportFailure::Malformed),
        }
    }

    /// The submit result encoded in the ack fields (for an execute command).
    pub fn submit_result(&self) -> Result<(), SubmitError> {
        match self.ack {
            ACK_ACCEPTED => Ok(()),
            ACK_BUSY => Err(SubmitError::Busy {
                running: self.ack_running_step,
            }),
            ACK_INVALID => Err(SubmitError::InvalidAction),
            ACK_DEADLINE_PASSED => Err(SubmitError::DeadlinePassed),
            _ => Err(SubmitError::Transport(TransportFailure::Malformed)),
        }
    }

    /// The reset result encoded in the ack fields (for a reset command).
    pub fn reset_result(&self) -> Result<(), ResetError> {
        match self.ack {
            ACK_RESET => Ok(()),
            ACK_BUSY => Err(ResetError::Busy {
                running: self.ack_running_step,
            }),
            ACK_RESET_UNSUPPORTED => Err(ResetError::Unsupported),
            ACK_UNKNOWN_INSTANCE => Err(ResetError::UnknownInstance),
            _ => Err(ResetError::Transport(TransportFailure::Malformed)),
        }
    }

    /// The cancel result encoded in the ack fields (for a cancel command).
    pub fn cancel_result(&self) -> Result<(), CancelError> {
        match self.ack {
            ACK_CANCELLED => Ok(()),
            ACK_NOT_RUNNING => Err(CancelError::NotRunning),
            ACK_WRONG_STEP => Err(CancelError::WrongStep {
                running: self.ack_running_step,
            }),
            _ => Err(CancelError::Transport(TransportFailure::Malformed)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_prefixed() {
        assert_eq!(
            service_name("run42/", COMMAND_SERVICE),
            "run42/actuator/command"
        );
        assert_eq!(service_name("", STATE_SERVICE), "actuator/state");
    }

    #[test]
    fn command_round_trips() {
        let cmd = ActionCommand::new(
            7,
            ActionId(0xdead),
            "move robot1 from table1 to stove1",
            ActionCategory::Move,
            Nanos::from_millis(30),
        )
        .with_deadline(MonoTime(123));
        let msg = CommandMsg::execute(9, &cmd);
        assert_eq!(msg.seq, 9);
        assert_eq!(msg.to_command().unwrap(), cmd);
        let mut bad = msg;
        bad.category = 77;
        assert_eq!(bad.to_command(), Err(TransportFailure::Malformed));
        let mut old = msg;
        old.version = 0;
        assert!(old.to_command().is_err());
        assert!(CommandMsg::cancel(1, 7).to_command().is_err());
    }

    #[test]
    fn reset_round_trips_and_its_acks_decode() {
        let seeded = InstanceRef {
            task: "synchronous/0_cheese_sandwich",
            seed: Some(42),
        };
        let msg = CommandMsg::reset(3, seeded).unwrap();
        assert_eq!(
            msg.to_reset(),
            Ok(("synchronous/0_cheese_sandwich", Some(42)))
        );
        assert!(msg.to_command().is_err(), "a reset is not an action");
        let base = CommandMsg::reset(
            4,
            InstanceRef {
                seed: None,
                ..seeded
            },
        )
        .unwrap();
        assert_eq!(base.to_reset(), Ok(("synchronous/0_cheese_sandwich", None)));
        let mut odd = msg;
        odd.step = 2;
        assert_eq!(odd.to_reset(), Err(TransportFailure::Malformed));
        assert_eq!(
            CommandMsg::execute(
                1,
                &ActionCommand::new(0, ActionId(1), "x", ActionCategory::Move, Nanos(1))
            )
            .to_reset(),
            Err(TransportFailure::Malformed)
        );
        let long = "t".repeat(ACTION_TEXT_CAPACITY + 1);
        assert!(
            CommandMsg::reset(
                5,
                InstanceRef {
                    task: &long,
                    seed: None
                }
            )
            .is_none()
        );
        let mut st = StateMsg::idle(1, Nanos::from_millis(10));
        for r in [
            Ok(()),
            Err(ResetError::Busy { running: 4 }),
            Err(ResetError::Unsupported),
            Err(ResetError::UnknownInstance),
        ] {
            st.set_reset_ack(3, &r);
            assert_eq!(st.ack_seq, 3);
            assert_eq!(st.reset_result(), r);
        }
        st.set_malformed_ack(3);
        assert!(matches!(st.reset_result(), Err(ResetError::Transport(_))));
    }

    #[test]
    fn status_round_trips() {
        let statuses = [
            ActuatorStatus::Idle,
            ActuatorStatus::Running {
                step: 3,
                start: MonoTime(10),
                expected_end: MonoTime(20),
            },
            ActuatorStatus::Done {
                step: 3,
                outcome: Outcome::failed(FailureReason::Injected, "boom"),
                start: MonoTime(10),
                expected_end: MonoTime(20),
                end: MonoTime(21),
                world: WorldFingerprint(99),
            },
            ActuatorStatus::Done {
                step: 4,
                outcome: Outcome::Cancelled,
                start: MonoTime(10),
                expected_end: MonoTime(20),
                end: MonoTime(15),
                world: WorldFingerprint(99),
            },
        ];
        let mut msg = StateMsg::idle(1, Nanos::from_millis(10));
        for s in statuses {
            msg.set_status(&s);
            assert_eq!(msg.to_status().unwrap(), s);
        }
        msg.status = 9;
        assert!(msg.to_status().is_err());
    }

    #[test]
    fn acks_round_trip() {
        let mut msg = StateMsg::idle(1, Nanos::from_millis(10));
        for r in [
            Ok(()),
            Err(SubmitError::Busy { running: 5 }),
            Err(SubmitError::InvalidAction),
            Err(SubmitError::DeadlinePassed),
        ] {
            msg.set_submit_ack(3, &r);
            assert_eq!(msg.ack_seq, 3);
            assert_eq!(msg.submit_result(), r);
        }
        for r in [
            Ok(()),
            Err(CancelError::NotRunning),
            Err(CancelError::WrongStep { running: 2 }),
        ] {
            msg.set_cancel_ack(4, &r);
            assert_eq!(msg.cancel_result(), r);
        }
    }

    /// Writes `len` into the length field of `s` and `byte` at `at`, as a publisher in
    /// another process may: the field is `#[repr(C)]` (data, terminator, `u64` length
    /// last) and every bit pattern of it is a value.
    fn corrupt<const N: usize>(s: &mut StaticString<N>, len: u64, at: Option<(usize, u8)>) {
        let base = (s as *mut StaticString<N>).cast::<u8>();
        // SAFETY: the length is the last 8 bytes of the `#[repr(C)]` `StaticString<N>`
        // (a `u64`, any value is one); `at` is inside its `N` data bytes (checked).
        unsafe {
            base.add(size_of::<StaticString<N>>() - 8)
                .cast::<u64>()
                .write_unaligned(len);
            if let Some((i, b)) = at {
                assert!(i < N);
                base.add(i).write(b);
            }
        }
    }

    #[test]
    fn fuzz_actuator_decode_command_text_beyond_its_capacity_is_malformed() {
        // Found by the `actuator_decode` fuzz target: a command whose text length field
        // exceeded the 96-byte capacity decoded, and reading the text read past it.
        let cmd = ActionCommand::new(
            7,
            ActionId(0xdead),
            "move robot1 from table1 to stove1",
            ActionCategory::Move,
            Nanos::from_millis(30),
        );
        let good = CommandMsg::execute(9, &cmd);
        for (len, at) in [
            (36_283_883_716_608, None),
            (ACTION_TEXT_CAPACITY as u64 + 1, None),
            (u64::MAX, None),
            (4, Some((1, 0xff))),
            (4, Some((2, 0))),
        ] {
            let mut bad = good;
            corrupt(&mut bad.text, len, at);
            assert_eq!(
                bad.to_command(),
                Err(TransportFailure::Malformed),
                "{len} {at:?}"
            );
        }
        // A full-capacity ASCII text is fine.
        let mut full = good;
        full.text = crate::api::fixed_text(&"x".repeat(ACTION_TEXT_CAPACITY));
        assert_eq!(full.to_command().unwrap().text.len(), ACTION_TEXT_CAPACITY);
    }

    #[test]
    fn fuzz_actuator_decode_failure_detail_beyond_its_capacity_is_malformed() {
        // The same finding on the state side: a failed outcome's detail.
        let mut msg = StateMsg::idle(1, Nanos::from_millis(10));
        let failed = ActuatorStatus::Done {
            step: 3,
            outcome: Outcome::failed(FailureReason::Injected, "boom"),
            start: MonoTime(10),
            expected_end: MonoTime(20),
            end: MonoTime(21),
            world: WorldFingerprint(99),
        };
        msg.set_status(&failed);
        assert_eq!(msg.to_status(), Ok(failed));
        let mut bad = msg;
        corrupt(&mut bad.detail, DETAIL_CAPACITY as u64 + 9, None);
        assert_eq!(bad.to_status(), Err(TransportFailure::Malformed));
        let mut bad = msg;
        corrupt(&mut bad.detail, 4, Some((0, 0x80)));
        assert_eq!(bad.to_status(), Err(TransportFailure::Malformed));
        // A detail is only read for a failure: a garbage one beside a success is ignored.
        let mut ok = msg;
        ok.outcome = OUT_SUCCEEDED;
        corrupt(&mut ok.detail, u64::MAX, None);
        assert!(matches!(
            ok.to_status(),
            Ok(ActuatorStatus::Done {
                outcome: Outcome::Succeeded,
                ..
            })
        ));
    }
}
