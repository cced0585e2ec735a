//! The executive's iceoryx2 services: one node per thread, every service under a per-run
//! prefix (`P`), payloads `#[repr(C)]`, fixed size, [`ZeroCopySend`].
//!
//! | service | payload | writer -> readers |
//! |---|---|---|
//! | `P/reasoning/grant` | [`GrantMsg`] (+ event) | execution -> reasoning, watchdog, recorder |
//! | `P/reasoning/progress` | [`ProgressMsg`] | reasoning -> watchdog, monitor |
//! | `P/reasoning/proposal` | [`ProposalMsg`] | reasoning -> execution, watchdog, recorder |
//! | `P/watchdog/gap` | [`WatchdogMsg`] (cuts and gap misses) | watchdog -> execution, recorder |
//! | `P/executive/step` | [`StepMsg`] (step start / end, episode end) | execution -> recorder, monitor |
//! | `P/watchdog/wake` | event only | execution, reasoning -> watchdog |
//!
//! Overflow policy: every subscriber buffer is bounded and *safe-overflow* (a full buffer
//! drops its oldest sample, the publisher never blocks). Every message carries a per-
//! publisher sequence number, so a reader that lost samples knows how many (the trace
//! writes a `lost` record). External processes (`pace monitor`, a logger, a robot-side
//! supervisor) attach to the same services by prefix.

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{NodeName, ServiceName, ZeroCopySend};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};
use iceoryx2_bb_container::string::StaticString;
use pace_drivers::ipc::Svc;
use pace_drivers::protocol::service_name;
use pace_drivers::world::FixedWriter;

/// Version of these messages; readers drop other versions.
pub const BUS_VERSION: u32 = 1;
/// Bytes reserved for an encoded `pace-sim` state in a grant.
pub const STATE_BYTES: usize = 8192;
/// Capacity of answer and detail texts.
pub const TEXT_BYTES: usize = 256;
/// Capacity of action texts.
pub const ACTION_BYTES: usize = pace_drivers::api::ACTION_TEXT_CAPACITY;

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

/// Why a grant was issued ([`GrantMsg::reason`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum GrantReason {
    /// The first action of the episode (no window: `b_first`).
    First = 1,
    /// The next action, thought about while the current one runs (on the prediction).
    Pipelined = 2,
    /// Serial methods: think while the actuator idles.
    Serial = 3,
    /// The speculated state was wrong: think again from the real observation.
    Misprediction = 4,
    /// The last proposal was not a valid action: think again with the feedback.
    RetryInvalid = 5,
    /// The episode is over: stop thinking, exit.
    Stop = 9,
}

impl GrantReason {
    /// From a wire code.
    pub fn from_code(c: u32) -> Option<Self> {
        Some(match c {
            1 => Self::First,
            2 => Self::Pipelined,
            3 => Self::Serial,
            4 => Self::Misprediction,
            5 => Self::RetryInvalid,
            9 => Self::Stop,
            _ => return None,
        })
    }
    /// Name for traces.
    pub fn name(self) -> &'static str {
        match self {
            Self::First => "first",
            Self::Pipelined => "pipelined",
            Self::Serial => "serial",
            Self::Misprediction => "misprediction",
            Self::RetryInvalid => "retry_invalid",
            Self::Stop => "stop",
        }
    }
}

/// A budget grant: what to think about, with which budget, until when.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceGrantV1")]
#[repr(C)]
pub struct GrantMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`GrantReason`] code.
    pub reason: u32,
    /// Publication counter.
    pub seq: u64,
    /// Job id (strictly increasing; 0 = none).
    pub job: u64,
    /// The step the thought is for.
    pub step: u32,
    /// Soft budget (tokens).
    pub soft: u32,
    /// Hard budget (tokens; 0 = no thinking).
    pub hard: u32,
    /// Rejected proposals of this step so far.
    pub tries: u32,
    /// Difficulty factor alpha.
    pub alpha: f64,
    /// Tokens per nominal second the grant assumed.
    pub v: f64,
    /// Answer margin, nominal s.
    pub answer_margin_s: f64,
    /// When the watchdog cuts the thought (`CLOCK_MONOTONIC` ns; 0 = never).
    pub cut_at_ns: u64,
    /// When the running action is expected to end: the proposal must be ready by then
    /// (ns; 0 = no window, e.g. first step or serial).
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
            hard: 0,
            tries: 0,
            alpha: 0.0,
            v: 0.0,
            answer_margin_s: 0.0,
            cut_at_ns: 0,
            action_end_ns: 0,
            issued_ns: 0,
            history_job: 0,
            state_len: 0,
            reserved: 0,
            state: [0; STATE_BYTES],
        }
    }
    /// The reason, if known.
    pub fn grant_reason(&self) -> Option<GrantReason> {
        GrantReason::from_code(self.reason)
    }
    /// The encoded state bytes (clamped to capacity).
    pub fn state_bytes(&self) -> &[u8] {
        &self.state[..(self.state_len as usize).min(STATE_BYTES)]
    }
}

/// [`ProgressMsg::phase`]: the request was sent.
pub const PHASE_STARTED: u32 = 1;
/// Thinking tokens are streaming.
pub const PHASE_THINKING: u32 = 2;
/// Answer tokens are streaming.
pub const PHASE_ANSWER: u32 = 3;

/// Progress of the running thought (throttled: at a phase change and every few tokens).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceProgressV1")]
#[repr(C)]
pub struct ProgressMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// `PHASE_*`.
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

/// [`ProposalMsg::kind`]: a valid action for the job's state.
pub const PROPOSAL_VALID: u32 = 1;
/// The answer is not a valid action (detail: the feedback).
pub const PROPOSAL_INVALID: u32 = 2;
/// The session failed (detail: the error).
pub const PROPOSAL_ERROR: u32 = 3;

/// How the thought ended ([`ProposalMsg::stop`]), the bridge's `StopReason`.
pub fn stop_code(r: pace_llm_bridge::StopReason) -> u32 {
    use pace_llm_bridge::StopReason as S;
    match r {
        S::Natural => 1,
        S::HardBudget => 2,
        S::DeadlineCut => 3,
        S::Cut => 4,
        S::ServerEnd => 5,
        S::NoThinking => 6,
    }
}

/// Name of a [`ProposalMsg::stop`] code.
pub fn stop_name(c: u32) -> &'static str {
    match c {
        1 => "natural",
        2 => "hard_budget",
        3 => "deadline_cut",
        4 => "cut",
        5 => "server_end",
        6 => "no_thinking",
        _ => "none",
    }
}

/// A proposal: the reasoning thread's answer to a grant.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceProposalV1")]
#[repr(C)]
pub struct ProposalMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// `PROPOSAL_*`.
    pub kind: u32,
    /// Publication counter.
    pub seq: u64,
    /// The job answered.
    pub job: u64,
    /// The job's step.
    pub step: u32,
    /// Thinking tokens used.
    pub tokens: u32,
    /// Soft budget of the grant.
    pub soft: u32,
    /// Hard budget sent.
    pub hard: u32,
    /// Stop reason code ([`stop_name`]).
    pub stop: u32,
    /// 1 when the thought was cut (hard budget, deadline or watchdog).
    pub cut: u32,
    /// 1 when the prompt carried feedback about a rejected answer.
    pub feedback: u32,
    /// Padding.
    pub reserved: u32,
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
    /// Longest wait between two thinking tokens, or from the last one to a cut (ns; the
    /// time to first token is not included).
    pub max_token_wait_ns: u64,
    /// Live decode rate of the server, tokens per wall second (0 = unknown).
    pub live_tokens_per_s: f64,
    /// The answer text (truncated).
    pub answer: StaticString<TEXT_BYTES>,
    /// Feedback (invalid) or error text (truncated).
    pub detail: StaticString<TEXT_BYTES>,
}

/// [`WatchdogMsg::kind`]: the watchdog cut a thought.
pub const WD_CUT: u32 = 1;
/// A gap miss: the actuator idled with no action ready.
pub const WD_GAP: u32 = 2;

/// Cause of a gap miss ([`WatchdogMsg::cause`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum GapCause {
    /// The thought and its answer took longer than the action's window.
    Overrun = 1,
    /// The cut itself was late (deadline to stream closed over the limit).
    CutLatency = 2,
    /// The server stalled (a token wait over the stall limit).
    ServerStall = 3,
    /// The proposal was not a valid action; the model thought again.
    InvalidAction = 4,
    /// The speculated state was wrong; the model thought again.
    Misprediction = 5,
    /// The server failed.
    ServerError = 6,
}

impl GapCause {
    /// From a wire code.
    pub fn from_code(c: u32) -> Option<Self> {
        Some(match c {
            1 => Self::Overrun,
            2 => Self::CutLatency,
            3 => Self::ServerStall,
            4 => Self::InvalidAction,
            5 => Self::Misprediction,
            6 => Self::ServerError,
            _ => return None,
        })
    }
    /// Name for traces.
    pub fn name(self) -> &'static str {
        match self {
            Self::Overrun => "overrun",
            Self::CutLatency => "cut_latency",
            Self::ServerStall => "server_stall",
            Self::InvalidAction => "invalid_action",
            Self::Misprediction => "misprediction",
            Self::ServerError => "server_error",
        }
    }
}

/// A watchdog record: a cut or a gap miss.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceWatchdogV1")]
#[repr(C)]
pub struct WatchdogMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// [`WD_CUT`] or [`WD_GAP`].
    pub kind: u32,
    /// Publication counter.
    pub seq: u64,
    /// The job concerned.
    pub job: u64,
    /// The step concerned.
    pub step: u32,
    /// For gaps: the [`GapCause`] code; for cuts: 1 = deadline, 2 = superseded, 3 = stop.
    pub cause: u32,
    /// Cut: the cut instant planned; gap: the action's end (ready deadline) (ns).
    pub deadline_ns: u64,
    /// Cut: when `cut()` was called; gap: when the proposal was ready (ns).
    pub at_ns: u64,
    /// Gap: `at - deadline` (ns).
    pub gap_ns: u64,
}

/// [`StepMsg::kind`]: an action was dispatched.
pub const STEP_STARTED: u32 = 1;
/// An action ended.
pub const STEP_DONE: u32 = 2;
/// The episode ended (`end` says why).
pub const EPISODE_END: u32 = 3;

/// [`StepMsg::end`] codes.
pub const END_GOAL: u32 = 1;
/// Step limit reached.
pub const END_STEP_LIMIT: u32 = 2;
/// Proposals exhausted.
pub const END_EXHAUSTED: u32 = 3;
/// Fatal error (detail in the action text field).
pub const END_FATAL: u32 = 4;
/// Stop requested (Ctrl-C).
pub const END_INTERRUPTED: u32 = 5;
/// Wall time limit.
pub const END_TIME_LIMIT: u32 = 6;

/// A step record of the execution thread.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceStepV1")]
#[repr(C)]
pub struct StepMsg {
    /// [`BUS_VERSION`].
    pub version: u32,
    /// `STEP_*` / [`EPISODE_END`].
    pub kind: u32,
    /// Publication counter.
    pub seq: u64,
    /// Step index.
    pub step: u32,
    /// Outcome (done): 1 success, 2 failed, 3 cancelled; episode end: `END_*`.
    pub outcome: u32,
    /// The job whose proposal runs.
    pub job: u64,
    /// Dispatch / start (ns).
    pub start_ns: u64,
    /// Expected end (ns).
    pub expected_end_ns: u64,
    /// Actual end (done) (ns).
    pub end_ns: u64,
    /// Actuator idle before the start (ns).
    pub gap_ns: u64,
    /// Completion of the previous action to this dispatch, when the proposal was ready
    /// at that completion (ns; 0 otherwise).
    pub handover_ns: u64,
    /// Thinking tokens / soft / hard of the accepted thought.
    pub tokens: u32,
    /// Soft budget.
    pub soft: u32,
    /// Hard budget.
    pub hard: u32,
    /// Cut (1) or not.
    pub cut: u32,
    /// Alpha of the grant.
    pub alpha: f64,
    /// Start / end of the accepted thought (ns).
    pub think_start_ns: u64,
    /// End of the accepted thought (ns).
    pub think_end_ns: u64,
    /// Thinking time of all tries of the step (ns).
    pub think_ns: u64,
    /// Rejected proposals of the step.
    pub rejected: u32,
    /// Stop reason code of the accepted thought.
    pub stop: u32,
    /// World fingerprint after the step (done).
    pub world: u64,
    /// The action (or, for a fatal end, the error).
    pub action: StaticString<ACTION_BYTES>,
}

impl StepMsg {
    /// An empty record.
    pub fn zeroed() -> Self {
        StepMsg {
            version: BUS_VERSION,
            kind: 0,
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
            cut: 0,
            alpha: 0.0,
            think_start_ns: 0,
            think_end_ns: 0,
            think_ns: 0,
            rejected: 0,
            stop: 0,
            world: 0,
            action: StaticString::new(),
        }
    }
}

/// A fixed-capacity text from `s` (truncated, non-ASCII replaced; never allocates).
pub fn text<const N: usize>(s: &str) -> StaticString<N> {
    let mut t = StaticString::new();
    let _ = core::fmt::Write::write_str(&mut FixedWriter(&mut t), s);
    t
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
pub struct Pub<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> {
    port: Publisher<Svc, T, ()>,
    seq: u64,
    name: &'static str,
    /// Samples the port refused (loan or delivery failure); counted, never retried.
    pub failed: u64,
}

/// Something with a publication counter.
pub trait Numbered {
    /// Sets the counter.
    fn set_seq(&mut self, seq: u64);
    /// The counter.
    fn seq(&self) -> u64;
}

macro_rules! numbered {
    ($($t:ty),*) => {$(
        impl Numbered for $t {
            fn set_seq(&mut self, seq: u64) { self.seq = seq; }
            fn seq(&self) -> u64 { self.seq }
        }
    )*};
}
numbered!(GrantMsg, ProgressMsg, ProposalMsg, WatchdogMsg, StepMsg);

impl<T: core::fmt::Debug + ZeroCopySend + Copy + Numbered + 'static> Pub<T> {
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
}

/// A subscriber that counts samples lost to overflow (gaps in the sequence numbers).
#[derive(Debug)]
pub struct Sub<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> {
    port: Subscriber<Svc, T, ()>,
    last_seq: u64,
    /// Samples lost (overflowed before this reader took them).
    pub lost: u64,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + Numbered + 'static> Sub<T> {
    /// The next sample, if any (a copy). Never blocks, never allocates.
    pub fn take(&mut self) -> Option<T> {
        match self.port.receive() {
            Ok(Some(s)) => {
                let v = *s.payload();
                let seq = v.seq();
                // A new publisher (or a restarted one) starts again at 1.
                if seq > self.last_seq + 1 && self.last_seq != 0 {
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
                    lost: 0,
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
