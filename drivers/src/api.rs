//! The actuator contract: the types and the [`Actuator`] trait the executive programs
//! against. Nothing here knows how an action is carried out (in-process timeline or an
//! external robot process); see [`crate::sim`] and [`crate::ipc`] for the two
//! implementations.
//!
//! Every type is `Copy` and fixed-size: commands and statuses cross the real-time cycle
//! and process boundaries without allocating.

use crate::time::{MonoTime, Nanos};
use iceoryx2_bb_container::string::{String as _, StringModificationError};

pub use iceoryx2_bb_container::string::StaticString;

/// Capacity of an action's text (e.g. `"pick lettuce1 from table2"`), in bytes.
pub const ACTION_TEXT_CAPACITY: usize = 96;
/// Capacity of a failure detail message, in bytes.
pub const DETAIL_CAPACITY: usize = 64;

/// The text of an action, in a fixed-capacity (ASCII) string.
pub type ActionText = StaticString<ACTION_TEXT_CAPACITY>;
/// A short human-readable detail attached to a failure.
pub type DetailText = StaticString<DETAIL_CAPACITY>;

/// A `fmt::Write` into a fixed-capacity string: truncates at capacity and replaces every
/// byte the container refuses (non-ASCII, NUL) with `?`. Never allocates and never
/// fails, so formatting into it is safe on the real-time path.
#[derive(Debug)]
pub struct FixedWriter<'a, const N: usize>(pub &'a mut StaticString<N>);

impl<const N: usize> core::fmt::Write for FixedWriter<'_, N> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for b in s.bytes() {
            if self.0.len() == N {
                break;
            }
            let b = if b == 0 || b >= 128 { b'?' } else { b };
            let _ = self.0.push(b);
        }
        Ok(())
    }
}

/// Builds a fixed-capacity string from `s` through [`FixedWriter`] (truncated,
/// sanitised).
pub fn fixed_text<const N: usize>(s: &str) -> StaticString<N> {
    let mut out = StaticString::<N>::new();
    let _ = core::fmt::Write::write_str(&mut FixedWriter(&mut out), s);
    out
}

/// Builds a fixed-capacity string from `s` exactly; fails if it does not fit or is not ASCII.
pub fn exact_text<const N: usize>(s: &str) -> Result<StaticString<N>, TextError> {
    if s.len() > N {
        return Err(TextError::TooLong {
            len: s.len(),
            capacity: N,
        });
    }
    if s.bytes().any(|b| b == 0 || b >= 128) {
        return Err(TextError::NotAscii);
    }
    StaticString::from_bytes(s.as_bytes()).map_err(|e: StringModificationError| match e {
        StringModificationError::InsertWouldExceedCapacity => TextError::TooLong {
            len: s.len(),
            capacity: N,
        },
        StringModificationError::InvalidCharacter => TextError::NotAscii,
    })
}

/// Whether a fixed-capacity text read from another process keeps the container's
/// invariant: a length within the capacity and only ASCII bytes other than NUL (what
/// [`fixed_text`] and [`exact_text`] write). A `#[repr(C)]` message in shared memory
/// holds whatever bytes its publisher wrote: a decoder must check every text with this
/// before it hands the text on, since `as_bytes`, `as_str`, `Debug` and comparisons
/// trust the length (a larger one reads past the field) and the bytes (`as_str` does not
/// check UTF-8). Reads no byte past the capacity.
pub fn text_is_valid<const N: usize>(s: &StaticString<N>) -> bool {
    s.len() <= N && s.as_bytes().iter().all(|&b| b != 0 && b < 128)
}

/// Why a string could not be put into a fixed-capacity field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TextError {
    /// Longer than the field.
    #[error("text of {len} bytes exceeds the capacity of {capacity}")]
    TooLong {
        /// The text's length.
        len: usize,
        /// The field's capacity.
        capacity: usize,
    },
    /// Contains a byte outside printable ASCII (or NUL).
    #[error("text is not ASCII")]
    NotAscii,
}

/// The kind of an action, which decides its nominal duration (DESIGN.md section 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ActionCategory {
    /// `move`: 3.0 s.
    Move = 0,
    /// `pick`, `place`, `stack`, `unstack`: 4.0 s.
    Manipulate = 1,
    /// `cut`, `cook`, `fry`, `boil`: 5.0 s.
    Process = 2,
    /// `fill`: 6.0 s.
    Fill = 3,
    /// `wait` / no-op: configurable.
    Noop = 4,
}

impl ActionCategory {
    /// All categories, in wire order.
    pub const ALL: [ActionCategory; 5] = [
        ActionCategory::Move,
        ActionCategory::Manipulate,
        ActionCategory::Process,
        ActionCategory::Fill,
        ActionCategory::Noop,
    ];

    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The category for a wire code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(ActionCategory::Move),
            1 => Some(ActionCategory::Manipulate),
            2 => Some(ActionCategory::Process),
            3 => Some(ActionCategory::Fill),
            4 => Some(ActionCategory::Noop),
            _ => None,
        }
    }
}

/// An opaque, world-defined encoding of an action (for `pace-sim`: definition index and
/// object ids packed into 64 bits). The text in [`ActionCommand::text`] is the portable,
/// human-readable form; the id lets an in-process world decode the action without parsing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(transparent)]
pub struct ActionId(pub u64);

/// The executive's step number (0-based index of the action in the episode).
pub type Step = u32;

/// A command to execute one action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActionCommand {
    /// Step number; echoed in every status about this action.
    pub step: Step,
    /// World-defined action encoding.
    pub action: ActionId,
    /// The action as text, e.g. `"move robot1 from table1 to stove2"`.
    pub text: ActionText,
    /// The action's category.
    pub category: ActionCategory,
    /// The duration the executive expects (its copy of the time model, already scaled).
    /// Informative: an actuator uses its own model (or the real robot) and reports the
    /// expected end when it accepts.
    pub nominal: Nanos,
    /// Hard limit: if the action has not finished by this instant (monotonic clock), the
    /// actuator stops it and reports [`FailureReason::DeadlineExceeded`]. `None`: no limit.
    pub deadline: Option<MonoTime>,
}

impl ActionCommand {
    /// A command with no deadline; `text` is truncated to capacity.
    pub fn new(
        step: Step,
        action: ActionId,
        text: &str,
        category: ActionCategory,
        nominal: Nanos,
    ) -> Self {
        ActionCommand {
            step,
            action,
            text: fixed_text(text),
            category,
            nominal,
            deadline: None,
        }
    }

    /// The same command with a hard deadline.
    pub fn with_deadline(mut self, deadline: MonoTime) -> Self {
        self.deadline = Some(deadline);
        self
    }
}

/// Why an action failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FailureReason {
    /// Fault injection decided this action fails (it took its time; the world is unchanged).
    Injected = 1,
    /// The action did not finish by the command's deadline.
    DeadlineExceeded = 2,
    /// The world rejected the action when it was applied.
    WorldRejected = 3,
    /// The robot driver reported a failure (see the detail text).
    Driver = 4,
}

impl FailureReason {
    /// The wire code.
    pub const fn code(self) -> u8 {
        self as u8
    }
    /// The reason for a wire code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(FailureReason::Injected),
            2 => Some(FailureReason::DeadlineExceeded),
            3 => Some(FailureReason::WorldRejected),
            4 => Some(FailureReason::Driver),
            _ => None,
        }
    }
}

/// How an action ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The action's effect was applied to the world.
    Succeeded,
    /// The action failed; the world is unchanged.
    Failed {
        /// Why.
        reason: FailureReason,
        /// A short human-readable detail.
        detail: DetailText,
    },
    /// The action was cancelled before its end; the world is unchanged.
    Cancelled,
}

impl Outcome {
    /// A failure with a detail text (truncated to capacity).
    pub fn failed(reason: FailureReason, detail: &str) -> Self {
        Outcome::Failed {
            reason,
            detail: fixed_text(detail),
        }
    }
    /// `true` for [`Outcome::Succeeded`].
    pub fn is_success(&self) -> bool {
        matches!(self, Outcome::Succeeded)
    }
}

/// A 64-bit fingerprint of the world state (for `pace-sim`: `State::fingerprint()`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(transparent)]
pub struct WorldFingerprint(pub u64);

/// What the actuator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActuatorStatus {
    /// Ready, nothing executed yet (or since a reset).
    Idle,
    /// Executing `step`.
    Running {
        /// The step being executed.
        step: Step,
        /// When it started.
        start: MonoTime,
        /// When it is expected to end.
        expected_end: MonoTime,
    },
    /// The last action ended; ready for the next command.
    Done {
        /// The step that ended.
        step: Step,
        /// How it ended.
        outcome: Outcome,
        /// When it started.
        start: MonoTime,
        /// When it was scheduled to end.
        expected_end: MonoTime,
        /// When it actually ended.
        end: MonoTime,
        /// The world state after it ended.
        world: WorldFingerprint,
    },
    /// The actuator stopped answering (dead process, missed heartbeats).
    Lost {
        /// When the loss was detected.
        since: MonoTime,
    },
}

impl ActuatorStatus {
    /// `true` when a new command would be accepted (idle or done).
    pub fn is_ready(&self) -> bool {
        matches!(self, ActuatorStatus::Idle | ActuatorStatus::Done { .. })
    }
    /// The step this status is about, if any.
    pub fn step(&self) -> Option<Step> {
        match self {
            ActuatorStatus::Running { step, .. } | ActuatorStatus::Done { step, .. } => Some(*step),
            _ => None,
        }
    }
}

/// What an accepted command looks like to the executive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    /// The accepted step.
    pub step: Step,
    /// When execution started.
    pub start: MonoTime,
    /// When the actuator expects it to end.
    pub expected_end: MonoTime,
}

/// Why [`Actuator::submit`] refused a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SubmitError {
    /// Another action is still running.
    #[error("busy: step {running} is still running")]
    Busy {
        /// The running step.
        running: Step,
    },
    /// The action is not valid in the current world state (or cannot be decoded).
    #[error("invalid action for the current world state")]
    InvalidAction,
    /// The command's deadline is already in the past.
    #[error("deadline already passed")]
    DeadlinePassed,
    /// The actuator is lost (dead process, no heartbeat).
    #[error("actuator lost")]
    Lost,
    /// The actuator did not acknowledge in time.
    #[error("no acknowledgement within the timeout")]
    Timeout,
    /// The transport failed.
    #[error("transport failure: {0}")]
    Transport(TransportFailure),
}

/// Why [`Actuator::cancel`] failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CancelError {
    /// Nothing is running.
    #[error("nothing is running")]
    NotRunning,
    /// A different step is running.
    #[error("step {running} is running, not the one to cancel")]
    WrongStep {
        /// The running step.
        running: Step,
    },
    /// The actuator is lost.
    #[error("actuator lost")]
    Lost,
    /// The actuator did not acknowledge in time.
    #[error("no acknowledgement within the timeout")]
    Timeout,
    /// The transport failed.
    #[error("transport failure: {0}")]
    Transport(TransportFailure),
}

/// Why [`Actuator::reset`] did not reset the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ResetError {
    /// An action is still running (cancel it first).
    #[error("busy: step {running} is still running")]
    Busy {
        /// The running step.
        running: Step,
    },
    /// The actuator cannot put its world into an instance's initial state (a real robot:
    /// a person resets the scene).
    #[error("this actuator cannot reset its world")]
    Unsupported,
    /// The actuator does not know the instance.
    #[error("the actuator does not know this instance")]
    UnknownInstance,
    /// The actuator is lost.
    #[error("actuator lost")]
    Lost,
    /// The actuator did not acknowledge in time.
    #[error("no acknowledgement within the timeout")]
    Timeout,
    /// The transport failed (or the task name does not fit the command).
    #[error("transport failure: {0}")]
    Transport(TransportFailure),
}

/// The instance an actuator resets its world to ([`Actuator::reset`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InstanceRef<'a> {
    /// The task, e.g. `synchronous/0_cheese_sandwich`.
    pub task: &'a str,
    /// The generated instance's seed; `None` for the unseeded base task.
    pub seed: Option<u64>,
}

/// Why [`Actuator::poll`] failed. A lost actuator is a status, not a poll error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PollError {
    /// The transport failed.
    #[error("transport failure: {0}")]
    Transport(TransportFailure),
    /// The world rejected an action that had been validated at submit (a bug in the world
    /// model or a concurrent modification); the action is reported failed.
    #[error("world rejected a validated action")]
    WorldInconsistent,
}

/// A transport-level failure (iceoryx2 port operations), without allocation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TransportFailure {
    /// Loaning or sending a sample failed.
    #[error("send failed")]
    Send,
    /// Receiving a sample failed.
    #[error("receive failed")]
    Receive,
    /// Notifying or waiting on an event failed.
    #[error("event failed")]
    Event,
    /// A received message was malformed (unknown code, bad version).
    #[error("malformed message")]
    Malformed,
}

/// The interface the executive programs against. Two implementations: the in-process
/// [`crate::sim::SimActuator`] and [`crate::ipc::Iceoryx2Actuator`] (an external robot
/// process speaking the protocol in `drivers/PROTOCOL.md`).
///
/// Call [`Actuator::poll`] every cycle; it advances the timeline (in-process) or drains the
/// protocol messages (external) and returns the current status. None of the methods
/// allocates after construction.
pub trait Actuator {
    /// Starts executing `cmd`. Returns when the actuator has accepted (or refused) it.
    fn submit(&mut self, cmd: &ActionCommand) -> Result<Accepted, SubmitError>;
    /// Stops the running `step`; it ends with [`Outcome::Cancelled`] and the world is
    /// unchanged.
    fn cancel(&mut self, step: Step) -> Result<(), CancelError>;
    /// Advances to the current time and returns the status.
    fn poll(&mut self) -> Result<ActuatorStatus, PollError>;
    /// The status as of the last `poll` / `submit` / `cancel`.
    fn status(&self) -> ActuatorStatus;
    /// Blocks until the actuator may have news (an external actuator published a state)
    /// or until `until`, whichever is first; `true` if it waited. Returns `false` at once
    /// when the status only changes by polling (the in-process actuator, the default), so
    /// a caller never spins on it. Lets the execution thread take an external action's
    /// end when it arrives instead of at its next cycle.
    fn wait_for_news(&mut self, until: MonoTime) -> bool {
        let _ = until;
        false
    }
    /// After [`ActuatorStatus::Lost`]: `Ok(Some(status))` once the actuator is heard again
    /// (a restarted process publishing its state); the loss is over and `status` is the
    /// one it reports. `Ok(None)` while it is still silent. Without a loss: the current
    /// status. An in-process actuator is never lost (the default: its status).
    fn reconnect(&mut self) -> Result<Option<ActuatorStatus>, PollError> {
        self.poll().map(Some)
    }
    /// The world fingerprint the actuator reports now: after its last ended action, or
    /// its initial world before any (a restarted process reports the world it restarted
    /// with). `None` if it reports none. A real driver reports its real world here, so
    /// that an executive resuming after a loss can tell whether its model still holds.
    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        None
    }
    /// Puts the world into `instance`'s initial state, between episodes (nothing may be
    /// running); afterwards the actuator is idle and [`Actuator::world_fingerprint`]
    /// reports the new world. A simulator can; a real robot cannot (the default,
    /// [`ResetError::Unsupported`]): an executive then checks that the world it finds
    /// is the one its model starts from. May allocate (it is not on the execution path).
    fn reset(&mut self, instance: InstanceRef<'_>) -> Result<(), ResetError> {
        let _ = instance;
        Err(ResetError::Unsupported)
    }
    /// Messages this side has published (an external actuator: its commands; 0 for an
    /// in-process one). Instrumentation: the execution thread's allocation test pairs
    /// them with iceoryx2's one allocation per published sample.
    fn messages_sent(&self) -> u64 {
        0
    }
}

impl<A: Actuator + ?Sized> Actuator for Box<A> {
    fn submit(&mut self, cmd: &ActionCommand) -> Result<Accepted, SubmitError> {
        (**self).submit(cmd)
    }
    fn cancel(&mut self, step: Step) -> Result<(), CancelError> {
        (**self).cancel(step)
    }
    fn poll(&mut self) -> Result<ActuatorStatus, PollError> {
        (**self).poll()
    }
    fn status(&self) -> ActuatorStatus {
        (**self).status()
    }
    fn wait_for_news(&mut self, until: MonoTime) -> bool {
        (**self).wait_for_news(until)
    }
    fn reconnect(&mut self) -> Result<Option<ActuatorStatus>, PollError> {
        (**self).reconnect()
    }
    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        (**self).world_fingerprint()
    }
    fn reset(&mut self, instance: InstanceRef<'_>) -> Result<(), ResetError> {
        (**self).reset(instance)
    }
    fn messages_sent(&self) -> u64 {
        (**self).messages_sent()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_text_truncates_and_sanitises() {
        let t: StaticString<4> = fixed_text("abcdef");
        assert_eq!(t.as_bytes(), b"abcd");
        let t: StaticString<8> = fixed_text("a\u{e9}b");
        assert_eq!(t.as_bytes(), b"a??b");
    }

    #[test]
    fn exact_text_rejects_long_and_non_ascii() {
        assert!(exact_text::<3>("abcd").is_err());
        assert_eq!(exact_text::<8>("\u{e9}"), Err(TextError::NotAscii));
        assert_eq!(exact_text::<8>("move").unwrap().as_bytes(), b"move");
    }

    #[test]
    fn codes_round_trip() {
        for c in ActionCategory::ALL {
            assert_eq!(ActionCategory::from_code(c.code()), Some(c));
        }
        assert_eq!(ActionCategory::from_code(9), None);
        for r in [
            FailureReason::Injected,
            FailureReason::DeadlineExceeded,
            FailureReason::WorldRejected,
            FailureReason::Driver,
        ] {
            assert_eq!(FailureReason::from_code(r.code()), Some(r));
        }
        assert_eq!(FailureReason::from_code(0), None);
    }

    #[test]
    fn status_readiness() {
        assert!(ActuatorStatus::Idle.is_ready());
        let running = ActuatorStatus::Running {
            step: 3,
            start: MonoTime(1),
            expected_end: MonoTime(2),
        };
        assert!(!running.is_ready());
        assert_eq!(running.step(), Some(3));
        assert!(!ActuatorStatus::Lost { since: MonoTime(5) }.is_ready());
    }
}
