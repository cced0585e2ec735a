//! The executive's iceoryx2 services and the one adapter between its typed events
//! ([`crate::events`]) and their `#[repr(C)]` messages. One node per thread, every
//! service under a per-run prefix (`P`), payloads fixed size and [`ZeroCopySend`].
//!
//! | service | payload | event | writer -> readers |
//! |---|---|---|---|
//! | `P/reasoning/grant` | [`GrantMsg`] (+ event) | [`ThinkPlan`] + state | execution -> reasoning, watchdog, recorder |
//! | `P/reasoning/progress` | [`ProgressMsg`] | [`Progress`] | reasoning -> watchdog, monitor |
//! | `P/reasoning/proposal` | [`ProposalMsg`] | [`Proposal`] | reasoning -> execution, watchdog, recorder |
//! | `P/watchdog/gap` | [`WatchdogMsg`] | [`WatchdogEvent`] | watchdog -> execution, recorder |
//! | `P/executive/step` | [`StepMsg`] | [`ExecEvent`] | execution -> recorder, monitor |
//! | `P/watchdog/wake` | event only | | execution, reasoning -> watchdog |
//!
//! Overflow policy: every subscriber buffer is bounded and *safe-overflow* (a full buffer
//! drops its oldest sample, the publisher never blocks). Every message carries a per-
//! publisher sequence number, so a reader that lost samples knows how many (the trace
//! writes a `lost` record). A message of another [`BUS_VERSION`], with a code that
//! names nothing or with a malformed text (a length beyond the field's capacity, a byte
//! that is not ASCII) is counted as a decode error ([`Sub::decode_errors`]) and dropped.
//! External processes (`pace monitor`, a logger, a robot-side supervisor) attach to the
//! same services by prefix.

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{NodeName, ServiceName, ZeroCopySend};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};
use pace_drivers::ipc::Svc;
use pace_drivers::protocol::service_name;
use pace_drivers::time::{MonoTime, Nanos};

use crate::budget::Tier;
use crate::events::{
    ActionText, ActuatorChange, ActuatorEvent, Cut, CutCause, EndReason, EpisodeEnd, ExecEvent,
    Gap, GapCause, GrantReason, JobId, Phase, Progress, Proposal, ProposalKind, StepEvent,
    StepOutcome, Text, ThinkPlan, ThoughtEnd, WatchdogEvent,
};
use crate::wire::{UnknownCode, wire_enum};

pub use crate::events::{ACTION_BYTES, TEXT_BYTES};

/// Version of these messages; readers count other versions as decode errors. 2: typed
/// plans (effective hard cap, tier, think flag), cuts that name their job, proposals
/// without the budget echo. 3: the grant's overhead and the proposal's first-token wait.
/// 4: open-loop plans (grant reason `plan_next`, proposal kinds `plan_invalid` and
/// `plan_exhausted`, end reasons `plan exhausted` and `plan invalid`; same layouts).
pub const BUS_VERSION: u32 = 5;
/// Bytes reserved for an encoded `pace-sim` state in a grant.
pub const STATE_BYTES: usize = 8192;

/// Service suffixes.
pub const GRANT: &str = "reasoning/grant";
/// Progress of the running thought.
pub const PROGRESS: &str = "reasoning/progress";
/// Proposed actions.
pub const PROPOSAL: &str = "reasoning/proposal";
/// Watchdog cuts and gap misses.
pub const GAP: &str = "watchdog/gap";
/// Step records.
pub const STEP: &str = "executive/step";
/// Wakes the watchdog.
pub const WAKE: &str = "watchdog/wake";

/// Why a message could not be turned into its event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Written by another version of these messages.
    #[error("bus message version {found}, this reader speaks {BUS_VERSION}")]
    Version {
        /// The version read.
        found: u32,
    },
    /// A code that names nothing.
    #[error(transparent)]
    Code(#[from] UnknownCode),
    /// A text field that breaks its invariant (longer than its capacity, or not ASCII:
    /// [`pace_drivers::api::text_is_valid`]); reading it would read past the field.
    #[error("bus message text field `{field}` is malformed (length beyond capacity or not ASCII)")]
    Text {
        /// The field.
        field: &'static str,
    },
    /// A number field out of its range.
    #[error("bus message field `{field}` is out of range: {value}")]
    Field {
        /// The field.
        field: &'static str,
        /// The value read.
        value: u64,
    },
}

fn check_text<const N: usize>(
    field: &'static str,
    s: &pace_drivers::api::StaticString<N>,
) -> Result<(), DecodeError> {
    if pace_drivers::api::text_is_valid(s) {
        Ok(())
    } else {
        Err(DecodeError::Text { field })
    }
}

fn check_version(v: u32) -> Result<(), DecodeError> {
    if v == BUS_VERSION {
        Ok(())
    } else {
        Err(DecodeError::Version { found: v })
    }
}

fn opt_time(ns: u64) -> Option<MonoTime> {
    (ns != 0).then_some(MonoTime(ns))
}

fn opt_ns(t: Option<MonoTime>) -> u64 {
    t.map_or(0, |t| t.0)
}

/// A message type of the bus and the event it carries.
pub trait Wire: core::fmt::Debug + ZeroCopySend + Copy + 'static {
    /// The typed event.
    type Event;
    /// The message for `e` (sequence number 0; the publisher numbers it).
    fn encode(e: &Self::Event) -> Self;
    /// The event, or why this message is not one.
    fn decode(&self) -> Result<Self::Event, DecodeError>;
    /// Sets the publication counter.
    fn set_seq(&mut self, seq: u64);
    /// The publication counter.
    fn seq(&self) -> u64;
}

/// A budget grant: the [`ThinkPlan`] and the encoded state to think about.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceGrantV2")]
#[repr(C)]
pub struct GrantMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`GrantReason`] code.
    pub reason: u32,
    /// Publication counter.
    pub seq: u64,
    /// Job id (strictly increasing).
    pub job: u64,
    /// The step the thought is for.
    pub step: u32,
    /// Soft budget (tokens).
    pub soft: u32,
    /// Effective hard cap (tokens; 0 = no thinking).
    pub hard_cap: u32,
    /// Rejected proposals of this step so far.
    pub tries: u32,
    /// [`Tier`] code of the prompt's budget text (0 = none).
    pub tier: u32,
    /// 1 when the model thinks.
    pub think: u32,
    /// Difficulty factor alpha.
    pub alpha: f64,
    /// Tokens per nominal second the grant assumed.
    pub v: f64,
    /// Answer margin, nominal s.
    pub answer_margin_s: f64,
    /// Per-request overhead the grant assumed, nominal s.
    pub overhead_s: f64,
    /// When the watchdog cuts the thought (`CLOCK_MONOTONIC` ns; 0 = never).
    pub cut_at_ns: u64,
    /// When the running action is expected to end (ns; 0 = no window).
    pub action_end_ns: u64,
    /// When the grant was published (ns).
    pub issued_ns: u64,
    /// The job whose reasoning and action are the history of the prompt (0 = none).
    pub history_job: u64,
    /// Bytes used in `state`.
    pub state_len: u32,
    /// Padding.
    pub reserved: u32,
    /// The encoded state to think about (`pace_sim::State::encode`).
    pub state: [u8; STATE_BYTES],
}

impl GrantMsg {
    /// An empty grant.
    pub fn zeroed() -> Self {
        GrantMsg {
            version: BUS_VERSION,
            reason: 0,
            seq: 0,
            job: 0,
            step: 0,
            soft: 0,
            hard_cap: 0,
            tries: 0,
            tier: 0,
            think: 0,
            alpha: 0.0,
            v: 0.0,
            answer_margin_s: 0.0,
            overhead_s: 0.0,
            cut_at_ns: 0,
            action_end_ns: 0,
            issued_ns: 0,
            history_job: 0,
            state_len: 0,
            reserved: 0,
            state: [0; STATE_BYTES],
        }
    }

    /// Writes `plan` into the message, leaving the state as it is (the execution thread
    /// encodes the state into its preallocated grant in place).
    pub fn set_plan(&mut self, plan: &ThinkPlan) {
        self.version = BUS_VERSION;
        self.reason = plan.reason.code();
        self.job = plan.job.0;
        self.step = plan.step;
        self.soft = plan.soft;
        self.hard_cap = plan.hard_cap;
        self.tries = plan.tries;
        self.tier = plan.tier.map_or(0, Tier::code);
        self.think = u32::from(plan.think);
        self.alpha = plan.alpha;
        self.v = plan.v;
        self.answer_margin_s = plan.answer_margin_s;
        self.overhead_s = plan.overhead_s;
        self.cut_at_ns = opt_ns(plan.cut_at);
        self.action_end_ns = opt_ns(plan.action_end);
        self.issued_ns = plan.issued.0;
        self.history_job = plan.history_job.map_or(0, |j| j.0);
    }

    /// The encoded state bytes (clamped to capacity).
    pub fn state_bytes(&self) -> &[u8] {
        &self.state[..(self.state_len as usize).min(STATE_BYTES)]
    }
}

impl Wire for GrantMsg {
    type Event = ThinkPlan;
    fn encode(plan: &ThinkPlan) -> Self {
        let mut m = GrantMsg::zeroed();
        m.set_plan(plan);
        m
    }
    fn decode(&self) -> Result<ThinkPlan, DecodeError> {
        check_version(self.version)?;
        Ok(ThinkPlan {
            job: JobId(self.job),
            step: self.step,
            reason: GrantReason::try_from(self.reason)?,
            soft: self.soft,
            hard_cap: self.hard_cap,
            tier: match self.tier {
                0 => None,
                c => Some(Tier::try_from(c)?),
            },
            think: self.think != 0,
            cut_at: opt_time(self.cut_at_ns),
            action_end: opt_time(self.action_end_ns),
            alpha: self.alpha,
            v: self.v,
            answer_margin_s: self.answer_margin_s,
            overhead_s: self.overhead_s,
            tries: self.tries,
            history_job: (self.history_job != 0).then_some(JobId(self.history_job)),
            issued: MonoTime(self.issued_ns),
        })
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

/// Progress of the running thought (throttled: at a phase change and every few tokens).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceProgressV2")]
#[repr(C)]
pub struct ProgressMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`Phase`] code.
    pub phase: u32,
    /// Publication counter.
    pub seq: u64,
    /// The job.
    pub job: u64,
    /// Tokens of the phase so far.
    pub tokens: u32,
    /// Padding.
    pub reserved: u32,
    /// When (ns).
    pub at_ns: u64,
}

impl Wire for ProgressMsg {
    type Event = Progress;
    fn encode(p: &Progress) -> Self {
        ProgressMsg {
            version: BUS_VERSION,
            phase: p.phase.code(),
            seq: 0,
            job: p.job.0,
            tokens: p.tokens,
            reserved: 0,
            at_ns: p.at.0,
        }
    }
    fn decode(&self) -> Result<Progress, DecodeError> {
        check_version(self.version)?;
        Ok(Progress {
            job: JobId(self.job),
            phase: Phase::try_from(self.phase)?,
            tokens: self.tokens,
            at: MonoTime(self.at_ns),
        })
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

/// A proposal: the reasoning thread's answer to a grant.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceProposalV2")]
#[repr(C)]
pub struct ProposalMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`ProposalKind`] code.
    pub kind: u32,
    /// Publication counter.
    pub seq: u64,
    /// The job answered.
    pub job: u64,
    /// The job's step.
    pub step: u32,
    /// Thinking tokens used.
    pub tokens: u32,
    /// [`ThoughtEnd`] code.
    pub thought_end: u32,
    /// 1 when the prompt carried feedback about a rejected answer.
    pub feedback: u32,
    /// `pace_drivers::world::action_id` of the proposed action (valid proposals).
    pub action_id: u64,
    /// Request sent (ns).
    pub started_ns: u64,
    /// Thinking ended (ns).
    pub thinking_end_ns: u64,
    /// Answer parsed (ns).
    pub ended_ns: u64,
    /// Bridge cut latency: `cut()` to stream closed (ns; 0 = not cut).
    pub cut_latency_ns: u64,
    /// Longest wait between two thinking tokens, or from the last one to a cut (ns).
    pub max_token_wait_ns: u64,
    /// Live decode rate of the server, tokens per wall second (0 = unknown).
    pub live_tokens_per_s: f64,
    /// [`Proposal::first_token_wait`], ns.
    pub first_token_wait_ns: u64,
    /// [`Proposal::live_overhead_s`].
    pub live_overhead_s: f64,
    /// The answer text (truncated).
    pub answer: Text,
    /// Feedback (invalid) or error text (truncated).
    pub detail: Text,
    /// [`Proposal::server`].
    pub server: u32,
}

impl Wire for ProposalMsg {
    type Event = Proposal;
    fn encode(p: &Proposal) -> Self {
        ProposalMsg {
            version: BUS_VERSION,
            kind: p.kind.code(),
            seq: 0,
            job: p.job.0,
            step: p.step,
            tokens: p.tokens,
            thought_end: p.end.code(),
            feedback: u32::from(p.feedback),
            action_id: p.action_id,
            started_ns: p.started.0,
            thinking_end_ns: p.thinking_end.0,
            ended_ns: p.ended.0,
            cut_latency_ns: p.cut_latency.0,
            max_token_wait_ns: p.max_token_wait.0,
            live_tokens_per_s: p.live_tokens_per_s,
            first_token_wait_ns: p.first_token_wait.0,
            live_overhead_s: p.live_overhead_s,
            answer: p.answer,
            detail: p.detail,
            server: u32::from(p.server),
        }
    }
    fn decode(&self) -> Result<Proposal, DecodeError> {
        check_version(self.version)?;
        check_text("answer", &self.answer)?;
        check_text("detail", &self.detail)?;
        Ok(Proposal {
            job: JobId(self.job),
            step: self.step,
            kind: ProposalKind::try_from(self.kind)?,
            action_id: self.action_id,
            tokens: self.tokens,
            end: ThoughtEnd::try_from(self.thought_end)?,
            feedback: self.feedback != 0,
            started: MonoTime(self.started_ns),
            thinking_end: MonoTime(self.thinking_end_ns),
            ended: MonoTime(self.ended_ns),
            cut_latency: Nanos(self.cut_latency_ns),
            max_token_wait: Nanos(self.max_token_wait_ns),
            live_tokens_per_s: self.live_tokens_per_s,
            first_token_wait: Nanos(self.first_token_wait_ns),
            live_overhead_s: self.live_overhead_s,
            answer: self.answer,
            detail: self.detail,
            server: u8::try_from(self.server).map_err(|_| DecodeError::Field {
                field: "server",
                value: u64::from(self.server),
            })?,
        })
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

wire_enum! {
    /// Which watchdog record a [`WatchdogMsg`] is.
    pub enum WatchdogKind {
        /// A cut.
        Cut = 1 => "cut",
        /// A gap miss.
        Gap = 2 => "gap",
    }
}

/// A watchdog record: a cut or a gap miss.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceWatchdogV2")]
#[repr(C)]
pub struct WatchdogMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`WatchdogKind`] code.
    pub kind: u32,
    /// Publication counter.
    pub seq: u64,
    /// The job concerned.
    pub job: u64,
    /// The step concerned.
    pub step: u32,
    /// [`CutCause`] or [`GapCause`] code.
    pub cause: u32,
    /// Cut: the cut instant planned; gap: the action's end (ready deadline) (ns).
    pub deadline_ns: u64,
    /// Cut: when `cut()` was called; gap: when the proposal was ready (ns).
    pub at_ns: u64,
}

impl Wire for WatchdogMsg {
    type Event = WatchdogEvent;
    fn encode(e: &WatchdogEvent) -> Self {
        let (kind, job, step, cause, deadline, at) = match e {
            WatchdogEvent::Cut(c) => (
                WatchdogKind::Cut,
                c.job,
                c.step,
                c.cause.code(),
                c.deadline,
                c.at,
            ),
            WatchdogEvent::Gap(g) => (
                WatchdogKind::Gap,
                g.job,
                g.step,
                g.cause.code(),
                g.deadline,
                g.ready,
            ),
        };
        WatchdogMsg {
            version: BUS_VERSION,
            kind: kind.code(),
            seq: 0,
            job: job.0,
            step,
            cause,
            deadline_ns: deadline.0,
            at_ns: at.0,
        }
    }
    fn decode(&self) -> Result<WatchdogEvent, DecodeError> {
        check_version(self.version)?;
        let (job, step) = (JobId(self.job), self.step);
        let (deadline, at) = (MonoTime(self.deadline_ns), MonoTime(self.at_ns));
        Ok(match WatchdogKind::try_from(self.kind)? {
            WatchdogKind::Cut => WatchdogEvent::Cut(Cut {
                job,
                step,
                cause: CutCause::try_from(self.cause)?,
                deadline,
                at,
            }),
            WatchdogKind::Gap => WatchdogEvent::Gap(Gap {
                job,
                step,
                cause: GapCause::try_from(self.cause)?,
                deadline,
                ready: at,
            }),
        })
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

wire_enum! {
    /// Which execution record a [`StepMsg`] is.
    pub enum StepKind {
        /// A step was dispatched or ended (the outcome says which).
        Step = 1 => "step",
        /// The episode started (its time origin).
        EpisodeStart = 2 => "episode_start",
        /// The episode ended.
        EpisodeEnd = 3 => "episode_end",
        /// The actuator's liveness changed ([`ActuatorEvent`]): `outcome` is the
        /// [`ActuatorChange`] code, `end_ns` its instant, `world` the actuator's
        /// fingerprint, `job` the model's.
        Actuator = 4 => "actuator",
    }
}

/// A step record (or the episode's end) of the execution thread.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceStepV2")]
#[repr(C)]
pub struct StepMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`StepKind`] code.
    pub kind: u32,
    /// Publication counter.
    pub seq: u64,
    /// Step index (episode end: steps dispatched).
    pub step: u32,
    /// [`StepOutcome`] code; episode end: [`EndReason`] code.
    pub outcome: u32,
    /// The job whose proposal runs.
    pub job: u64,
    /// Dispatch / start (ns).
    pub start_ns: u64,
    /// Expected end (ns).
    pub expected_end_ns: u64,
    /// Actual end (ns; 0 while running); episode end: its instant.
    pub end_ns: u64,
    /// Actuator idle before the start (ns).
    pub gap_ns: u64,
    /// Hand-over: previous action's end to this dispatch, proposal ready (ns; 0 otherwise).
    pub handover_ns: u64,
    /// Thinking tokens of the accepted thought.
    pub tokens: u32,
    /// Soft budget.
    pub soft: u32,
    /// Hard cap.
    pub hard: u32,
    /// [`ThoughtEnd`] code of the accepted thought.
    pub thought_end: u32,
    /// Alpha of the grant.
    pub alpha: f64,
    /// Start of the accepted thought (ns).
    pub think_start_ns: u64,
    /// End of the accepted thought (ns).
    pub think_end_ns: u64,
    /// Thinking time of all tries of the step (ns).
    pub think_ns: u64,
    /// Rejected proposals of the step.
    pub rejected: u32,
    /// Padding.
    pub reserved: u32,
    /// World fingerprint after the step (done) or at the episode's end.
    pub world: u64,
    /// The action (or, for an episode end, the detail of a fatal end).
    pub action: ActionText,
}

impl Wire for StepMsg {
    type Event = ExecEvent;
    fn encode(e: &ExecEvent) -> Self {
        let mut m = StepMsg {
            version: BUS_VERSION,
            kind: StepKind::Step.code(),
            seq: 0,
            step: 0,
            outcome: 0,
            job: 0,
            start_ns: 0,
            expected_end_ns: 0,
            end_ns: 0,
            gap_ns: 0,
            handover_ns: 0,
            tokens: 0,
            soft: 0,
            hard: 0,
            thought_end: 0,
            alpha: 0.0,
            think_start_ns: 0,
            think_end_ns: 0,
            think_ns: 0,
            rejected: 0,
            reserved: 0,
            world: 0,
            action: ActionText::new(),
        };
        match e {
            ExecEvent::Step(s) => {
                m.step = s.step;
                m.outcome = s.outcome.code();
                m.job = s.job.0;
                m.start_ns = s.start.0;
                m.expected_end_ns = s.expected_end.0;
                m.end_ns = opt_ns(s.end);
                m.gap_ns = s.gap.0;
                m.handover_ns = s.handover.0;
                m.tokens = s.tokens;
                m.soft = s.soft;
                m.hard = s.hard;
                m.thought_end = s.thought_end.code();
                m.alpha = s.alpha;
                m.think_start_ns = s.think_start.0;
                m.think_end_ns = s.think_end.0;
                m.think_ns = s.think.0;
                m.rejected = s.rejected;
                m.world = s.world;
                m.action = s.action;
            }
            ExecEvent::Start { at } => {
                m.kind = StepKind::EpisodeStart.code();
                m.start_ns = at.0;
            }
            ExecEvent::End(end) => {
                m.kind = StepKind::EpisodeEnd.code();
                m.step = end.steps;
                m.outcome = end.reason.code();
                m.end_ns = end.at.0;
                m.world = end.world;
                m.action = end.detail;
            }
            ExecEvent::Actuator(a) => {
                m.kind = StepKind::Actuator.code();
                m.step = a.step;
                m.outcome = a.change.code();
                m.end_ns = a.at.0;
                m.world = a.world;
                m.job = a.model;
            }
        }
        m
    }
    fn decode(&self) -> Result<ExecEvent, DecodeError> {
        check_version(self.version)?;
        check_text("action", &self.action)?;
        Ok(match StepKind::try_from(self.kind)? {
            StepKind::Step => ExecEvent::Step(StepEvent {
                step: self.step,
                job: JobId(self.job),
                action: self.action,
                outcome: StepOutcome::try_from(self.outcome)?,
                start: MonoTime(self.start_ns),
                expected_end: MonoTime(self.expected_end_ns),
                end: opt_time(self.end_ns),
                gap: Nanos(self.gap_ns),
                handover: Nanos(self.handover_ns),
                tokens: self.tokens,
                soft: self.soft,
                hard: self.hard,
                alpha: self.alpha,
                thought_end: ThoughtEnd::try_from(self.thought_end)?,
                think_start: MonoTime(self.think_start_ns),
                think_end: MonoTime(self.think_end_ns),
                think: Nanos(self.think_ns),
                rejected: self.rejected,
                world: self.world,
            }),
            StepKind::EpisodeStart => ExecEvent::Start {
                at: MonoTime(self.start_ns),
            },
            StepKind::EpisodeEnd => ExecEvent::End(EpisodeEnd {
                reason: EndReason::try_from(self.outcome)?,
                steps: self.step,
                at: MonoTime(self.end_ns),
                world: self.world,
                detail: self.action,
            }),
            StepKind::Actuator => ExecEvent::Actuator(ActuatorEvent {
                change: ActuatorChange::try_from(self.outcome)?,
                step: self.step,
                at: MonoTime(self.end_ns),
                world: self.world,
                model: self.job,
            }),
        })
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

/// Why the bus could not be opened: the drivers' iceoryx2 setup error (invalid name,
/// node, service with incompatible settings, port).
pub type BusError = pace_drivers::ipc::SetupError;

type Ps<T> = ps_factory::PortFactory<Svc, T, ()>;
type Ev = event_factory::PortFactory<Svc>;

/// One thread's node with every service of a run opened.
#[derive(Debug)]
pub struct Bus {
    prefix: String,
    node: Node<Svc>,
    grant: Ps<GrantMsg>,
    grant_event: Ev,
    progress: Ps<ProgressMsg>,
    proposal: Ps<ProposalMsg>,
    gap: Ps<WatchdogMsg>,
    step: Ps<StepMsg>,
    wake: Ev,
}

/// A publisher that numbers its samples.
#[derive(Debug)]
pub struct Pub<T: Wire> {
    port: Publisher<Svc, T, ()>,
    seq: u64,
    name: &'static str,
    /// Samples the port refused (loan or delivery failure); counted, never retried.
    pub failed: u64,
}

impl<T: Wire> Pub<T> {
    /// Samples handed to the port so far (sent or failed).
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Numbers and publishes `msg`. Never blocks (safe overflow at the readers); a
    /// refused sample is counted in [`Pub::failed`].
    pub fn send(&mut self, msg: &mut T) -> bool {
        self.seq += 1;
        msg.set_seq(self.seq);
        if let Ok(s) = self.port.loan_uninit()
            && s.write_payload(*msg).send().is_ok()
        {
            return true;
        }
        self.failed += 1;
        tracing::debug!("publication on {} failed", self.name);
        false
    }

    /// Encodes and publishes `event` (see [`Pub::send`]).
    pub fn publish(&mut self, event: &T::Event) -> bool {
        let mut m = T::encode(event);
        self.send(&mut m)
    }
}

/// A subscriber that counts samples lost to overflow (gaps in the sequence numbers).
#[derive(Debug)]
pub struct Sub<T: Wire> {
    port: Subscriber<Svc, T, ()>,
    last_seq: u64,
    /// Subscribed before the publisher's first sample: a first sample numbered above 1
    /// means the ones before it were lost (a reader that attaches late did not lose them).
    from_start: bool,
    /// Samples lost (overflowed before this reader took them).
    pub lost: u64,
    /// Samples dropped because they did not decode (another version, unknown code).
    pub decode_errors: u64,
}

impl<T: Wire> Sub<T> {
    /// For a reader subscribed before anything was published (the in-process recorder):
    /// samples missing before the first one it takes count as lost too.
    pub fn counting_from_start(mut self) -> Self {
        self.from_start = true;
        self
    }

    /// The next event, if any. A sample that does not decode is counted in
    /// [`Sub::decode_errors`], logged and skipped. Never blocks, never allocates.
    pub fn take(&mut self) -> Option<T::Event> {
        self.take_both().map(|(e, _)| e)
    }

    /// The next event with its message (e.g. a grant's state bytes).
    pub fn take_both(&mut self) -> Option<(T::Event, T)> {
        while let Some(m) = self.take_raw() {
            match m.decode() {
                Ok(e) => return Some((e, m)),
                Err(e) => {
                    self.decode_errors += 1;
                    tracing::warn!("dropped a bus message: {e}");
                }
            }
        }
        None
    }

    /// The next sample as it arrived (a copy), decoded or not.
    pub fn take_raw(&mut self) -> Option<T> {
        match self.port.receive() {
            Ok(Some(s)) => {
                let v = *s.payload();
                let seq = v.seq();
                // A new publisher (or a restarted one) starts again at 1.
                if seq > self.last_seq + 1 && (self.last_seq != 0 || self.from_start) {
                    self.lost += seq - self.last_seq - 1;
                }
                self.last_seq = seq;
                Some(v)
            }
            Ok(None) => None,
            Err(e) => {
                tracing::debug!("receive failed: {e:?}");
                None
            }
        }
    }
}

fn sname(prefix: &str, suffix: &str) -> Result<(String, ServiceName), BusError> {
    let full = service_name(prefix, suffix);
    let n = ServiceName::new(&full).map_err(|_| BusError::InvalidName(full.clone()))?;
    Ok((full, n))
}

impl Bus {
    /// Creates node `node_name` (removing stale resources of dead nodes first) and opens
    /// the run's services under `prefix`.
    pub fn open(prefix: &str, node_name: &str) -> Result<Bus, BusError> {
        let name =
            NodeName::new(node_name).map_err(|_| BusError::InvalidName(node_name.to_owned()))?;
        let node = NodeBuilder::new()
            .name(&name)
            .create::<Svc>()
            .map_err(|e| BusError::Node(format!("{node_name}: {e:?}")))?;
        let cleanup = node.try_cleanup_dead_nodes();
        if cleanup.cleanups > 0 {
            tracing::info!("iceoryx2: removed {} dead nodes", cleanup.cleanups);
        }
        let svc = |full: &str, e: &dyn core::fmt::Debug| BusError::Service {
            name: full.to_owned(),
            reason: format!("{e:?}"),
        };
        macro_rules! ps {
            ($suffix:expr, $t:ty, $history:expr, $buffer:expr) => {{
                let (full, n) = sname(prefix, $suffix)?;
                node.service_builder(&n)
                    .publish_subscribe::<$t>()
                    .max_publishers(2)
                    .max_subscribers(8)
                    .history_size($history)
                    .subscriber_max_buffer_size($buffer)
                    .enable_safe_overflow(true)
                    .open_or_create()
                    .map_err(|e| svc(&full, &e))?
            }};
        }
        macro_rules! ev {
            ($suffix:expr) => {{
                let (full, n) = sname(prefix, $suffix)?;
                node.service_builder(&n)
                    .event()
                    .open_or_create()
                    .map_err(|e| svc(&full, &e))?
            }};
        }
        let grant = ps!(GRANT, GrantMsg, 1, 16);
        let grant_event = ev!(GRANT);
        let progress = ps!(PROGRESS, ProgressMsg, 0, 64);
        let proposal = ps!(PROPOSAL, ProposalMsg, 0, 16);
        let gap = ps!(GAP, WatchdogMsg, 0, 64);
        let step = ps!(STEP, StepMsg, 0, 256);
        let wake = ev!(WAKE);
        Ok(Bus {
            prefix: prefix.to_owned(),
            node,
            grant,
            grant_event,
            progress,
            proposal,
            gap,
            step,
            wake,
        })
    }

    /// The run prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The node (e.g. for `Node::wait`, which reports Ctrl-C).
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    fn port_err(&self, suffix: &str, e: &dyn core::fmt::Debug) -> BusError {
        BusError::Port {
            name: service_name(&self.prefix, suffix),
            reason: format!("{e:?}"),
        }
    }
}

macro_rules! ports {
    ($pubfn:ident, $subfn:ident, $field:ident, $t:ty, $suffix:expr) => {
        impl Bus {
            #[doc = concat!("A publisher on `", stringify!($field), "`.")]
            pub fn $pubfn(&self) -> Result<Pub<$t>, BusError> {
                let port = self
                    .$field
                    .publisher_builder()
                    .create()
                    .map_err(|e| self.port_err($suffix, &e))?;
                Ok(Pub {
                    port,
                    seq: 0,
                    name: $suffix,
                    failed: 0,
                })
            }
            #[doc = concat!("A subscriber on `", stringify!($field), "`.")]
            pub fn $subfn(&self) -> Result<Sub<$t>, BusError> {
                let port = self
                    .$field
                    .subscriber_builder()
                    .create()
                    .map_err(|e| self.port_err($suffix, &e))?;
                Ok(Sub {
                    port,
                    last_seq: 0,
                    from_start: false,
                    lost: 0,
                    decode_errors: 0,
                })
            }
        }
    };
}
ports!(grant_pub, grant_sub, grant, GrantMsg, GRANT);
ports!(progress_pub, progress_sub, progress, ProgressMsg, PROGRESS);
ports!(proposal_pub, proposal_sub, proposal, ProposalMsg, PROPOSAL);
ports!(gap_pub, gap_sub, gap, WatchdogMsg, GAP);
ports!(step_pub, step_sub, step, StepMsg, STEP);

impl Bus {
    /// Notifier of the grant event (wakes the reasoning thread).
    pub fn grant_notifier(&self) -> Result<Notifier<Svc>, BusError> {
        self.grant_event
            .notifier_builder()
            .create()
            .map_err(|e| self.port_err(GRANT, &e))
    }
    /// Listener of the grant event.
    pub fn grant_listener(&self) -> Result<Listener<Svc>, BusError> {
        self.grant_event
            .listener_builder()
            .create()
            .map_err(|e| self.port_err(GRANT, &e))
    }
    /// Notifier that wakes the watchdog.
    pub fn wake_notifier(&self) -> Result<Notifier<Svc>, BusError> {
        self.wake
            .notifier_builder()
            .create()
            .map_err(|e| self.port_err(WAKE, &e))
    }
    /// The watchdog's wake-up listener.
    pub fn wake_listener(&self) -> Result<Listener<Svc>, BusError> {
        self.wake
            .listener_builder()
            .create()
            .map_err(|e| self.port_err(WAKE, &e))
    }
}

/// A fresh per-run prefix: `pace/<pid>-<counter>`.
pub fn fresh_prefix() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "pace/{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use pace_drivers::api::fixed_text;

    fn plan() -> ThinkPlan {
        ThinkPlan {
            job: JobId(7),
            step: 3,
            reason: GrantReason::RetryInvalid,
            soft: 540,
            hard_cap: 648,
            tier: Some(Tier::Plan),
            think: true,
            cut_at: Some(MonoTime(5_000)),
            action_end: None,
            alpha: 1.5,
            v: 150.0,
            answer_margin_s: 0.4,
            overhead_s: 0.2,
            tries: 1,
            history_job: Some(JobId(6)),
            issued: MonoTime(4_000),
        }
    }

    #[test]
    fn every_message_round_trips_its_event() {
        let p = plan();
        assert_eq!(GrantMsg::encode(&p).decode(), Ok(p));
        let mut q = Proposal::for_plan(&p, ProposalKind::Invalid, MonoTime(4_100));
        q.end = ThoughtEnd::DeadlineCut;
        q.detail = fixed_text("not a valid action");
        assert_eq!(ProposalMsg::encode(&q).decode(), Ok(q));
        let pr = Progress {
            job: JobId(7),
            phase: Phase::Answer,
            tokens: 12,
            at: MonoTime(4_200),
        };
        assert_eq!(ProgressMsg::encode(&pr).decode(), Ok(pr));
        let gap = WatchdogEvent::Gap(Gap {
            job: JobId(7),
            step: 3,
            cause: GapCause::ServerStall,
            deadline: MonoTime(10),
            ready: MonoTime(20),
        });
        assert_eq!(WatchdogMsg::encode(&gap).decode(), Ok(gap));
        let cut = WatchdogEvent::Cut(Cut {
            job: JobId(8),
            step: 4,
            cause: CutCause::Superseded,
            deadline: MonoTime(30),
            at: MonoTime(31),
        });
        assert_eq!(WatchdogMsg::encode(&cut).decode(), Ok(cut));
        let end = ExecEvent::End(EpisodeEnd {
            reason: EndReason::ServerErrors,
            steps: 0,
            at: MonoTime(99),
            world: 0xabc,
            detail: fixed_text("server error (3 in a row)"),
        });
        assert_eq!(StepMsg::encode(&end).decode(), Ok(end));
        let start = ExecEvent::Start { at: MonoTime(1) };
        assert_eq!(StepMsg::encode(&start).decode(), Ok(start));
        for change in ActuatorChange::ALL {
            let a = ExecEvent::Actuator(ActuatorEvent {
                change: *change,
                step: 3,
                at: MonoTime(7),
                world: 0xabc,
                model: 0xdef,
            });
            assert_eq!(StepMsg::encode(&a).decode(), Ok(a));
        }
        // The open-loop codes (BUS_VERSION 4).
        let next = ThinkPlan {
            reason: GrantReason::PlanNext,
            ..p
        };
        assert_eq!(GrantMsg::encode(&next).decode(), Ok(next));
        for kind in [ProposalKind::PlanInvalid, ProposalKind::PlanExhausted] {
            let mut q = Proposal::for_plan(&next, kind, MonoTime(4_100));
            q.detail = fixed_text("Move robot1 from table3 to table9");
            assert_eq!(ProposalMsg::encode(&q).decode(), Ok(q));
        }
        for reason in [EndReason::PlanInvalid, EndReason::PlanExhausted] {
            let end = ExecEvent::End(EpisodeEnd {
                reason,
                steps: 4,
                at: MonoTime(99),
                world: 0xabc,
                detail: fixed_text("Move robot1 from table3 to table9"),
            });
            assert_eq!(StepMsg::encode(&end).decode(), Ok(end));
        }
    }

    #[test]
    fn another_version_or_an_unknown_code_is_a_decode_error() {
        let mut m = GrantMsg::encode(&plan());
        m.version = 1;
        assert_eq!(m.decode(), Err(DecodeError::Version { found: 1 }));
        let mut m = GrantMsg::encode(&plan());
        m.tier = 9;
        assert!(matches!(
            m.decode(),
            Err(DecodeError::Code(UnknownCode {
                what: "Tier",
                code: 9
            }))
        ));
        let mut w = WatchdogMsg::encode(&WatchdogEvent::Gap(Gap {
            job: JobId(1),
            step: 1,
            cause: GapCause::Overrun,
            deadline: MonoTime(1),
            ready: MonoTime(2),
        }));
        w.cause = 0;
        assert!(w.decode().is_err());
        let mut s = StepMsg::encode(&ExecEvent::Start { at: MonoTime(1) });
        s.kind = 0;
        assert!(s.decode().is_err());
    }

    #[test]
    fn undecodable_samples_are_counted_by_the_subscriber() {
        pace_drivers::ipc::quiet_iceoryx2_logs();
        let prefix = fresh_prefix();
        let bus = Bus::open(&prefix, "pace-bus-test").unwrap();
        let mut publisher = bus.proposal_pub().unwrap();
        let mut sub = bus.proposal_sub().unwrap();
        let good = Proposal::for_plan(&plan(), ProposalKind::Valid, MonoTime(1));
        let mut bad = ProposalMsg::encode(&good);
        bad.kind = 42;
        assert!(publisher.send(&mut bad));
        assert!(publisher.publish(&good));
        assert_eq!(sub.take(), Some(good));
        assert_eq!(sub.decode_errors, 1);
        assert_eq!((sub.take(), sub.lost), (None, 0));
    }

    #[test]
    fn a_stalled_reader_loses_the_oldest_samples_and_counts_them() {
        pace_drivers::ipc::quiet_iceoryx2_logs();
        let prefix = fresh_prefix();
        let bus = Bus::open(&prefix, "pace-bus-test").unwrap();
        let mut publisher = bus.progress_pub().unwrap();
        let mut sub = bus.progress_sub().unwrap().counting_from_start();
        let mut late = bus.progress_sub().unwrap();
        // The progress buffer holds 64 samples; 100 are published before the readers look.
        for tokens in 1..=100 {
            let p = Progress {
                job: JobId(1),
                phase: Phase::Thinking,
                tokens,
                at: MonoTime(u64::from(tokens)),
            };
            assert!(publisher.publish(&p), "a publisher never blocks or fails");
        }
        let mut seen = Vec::new();
        while let Some(p) = sub.take() {
            seen.push(p.tokens);
        }
        // Safe overflow keeps the newest 64; the 36 oldest are counted as lost.
        assert_eq!(seen, (37..=100).collect::<Vec<u32>>());
        assert_eq!(sub.lost, 36);
        assert_eq!(sub.decode_errors, 0);
        // A reader that counts from its first sample (a monitor attached mid-run) sees the
        // same samples and calls none of them lost.
        let mut n = 0;
        while late.take().is_some() {
            n += 1;
        }
        assert_eq!((n, late.lost), (64, 0));
    }

    /// Writes `len` into the length field of `s` and `byte` at `at`, as a publisher in
    /// another process may (the field is `#[repr(C)]`: data, terminator, `u64` length
    /// last; every bit pattern of it is a value).
    fn corrupt<const N: usize>(
        s: &mut pace_drivers::api::StaticString<N>,
        len: u64,
        at: Option<(usize, u8)>,
    ) {
        let base = (s as *mut pace_drivers::api::StaticString<N>).cast::<u8>();
        // SAFETY: the length is the last 8 bytes of the `#[repr(C)]` `StaticString<N>`
        // (a `u64`, any value is one); `at` is inside its `N` data bytes (checked).
        unsafe {
            base.add(size_of::<pace_drivers::api::StaticString<N>>() - 8)
                .cast::<u64>()
                .write_unaligned(len);
            if let Some((i, b)) = at {
                assert!(i < N);
                base.add(i).write(b);
            }
        }
    }

    #[test]
    fn fuzz_bus_decode_text_beyond_its_capacity_is_a_decode_error() {
        // Found by the `bus_decode` fuzz target: a step message whose action length field
        // was u64::MAX decoded, and reading the action read past the 96-byte field.
        let end = ExecEvent::End(EpisodeEnd {
            reason: EndReason::PlanInvalid,
            steps: 4,
            at: MonoTime(99),
            world: 0xabc,
            detail: fixed_text("Move robot1 from table3 to table9"),
        });
        let good = StepMsg::encode(&end);
        let mut m = good;
        corrupt(&mut m.action, u64::MAX, None);
        assert_eq!(m.decode(), Err(DecodeError::Text { field: "action" }));
        let mut m = good;
        corrupt(&mut m.action, ACTION_BYTES as u64 + 1, None);
        assert_eq!(m.decode(), Err(DecodeError::Text { field: "action" }));
        let mut m = good;
        corrupt(&mut m.action, 5, Some((0, 0xc3)));
        assert_eq!(m.decode(), Err(DecodeError::Text { field: "action" }));
        // The proposal's two texts.
        let q = Proposal::for_plan(&plan(), ProposalKind::Invalid, MonoTime(4_100));
        let good = ProposalMsg::encode(&q);
        let mut m = good;
        corrupt(&mut m.answer, TEXT_BYTES as u64 + 1, None);
        assert_eq!(m.decode(), Err(DecodeError::Text { field: "answer" }));
        let mut m = good;
        corrupt(&mut m.detail, 3, Some((1, 0)));
        assert_eq!(m.decode(), Err(DecodeError::Text { field: "detail" }));
        assert!(
            DecodeError::Text { field: "detail" }
                .to_string()
                .contains("`detail`"),
            "the error names the field"
        );
        assert_eq!(good.decode(), Ok(q));
    }
}
