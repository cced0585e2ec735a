//! The executive's typed events: what its threads decide and tell each other.
//!
//! The budget decision is made once, by the execution thread's allocator, into a
//! [`ThinkPlan`]; the reasoning thread carries it out and answers with a [`Proposal`];
//! the watchdog reports [`Cut`]s and [`Gap`]s; the execution thread reports
//! [`StepEvent`]s and one [`EpisodeEnd`]. On the iceoryx2 services these travel as the
//! `#[repr(C)]` messages of [`crate::run::bus`], which converts in exactly one place;
//! the recorder, `pace monitor` and the summary read these types, never wire codes.
//!
//! Every event is `Copy` and fixed-size (texts are `StaticString`s): the execution
//! thread builds them without allocating.

use pace_drivers::api::StaticString;
use pace_drivers::time::{MonoTime, Nanos};

use crate::budget::Tier;
use crate::wire::wire_enum;

/// Capacity of answer and detail texts.
pub const TEXT_BYTES: usize = 256;
/// Capacity of action texts (and of an episode end's detail).
pub const ACTION_BYTES: usize = pace_drivers::api::ACTION_TEXT_CAPACITY;

/// An answer, feedback or error text.
pub type Text = StaticString<TEXT_BYTES>;
/// An action text.
pub type ActionText = StaticString<ACTION_BYTES>;

/// A thinking job: one grant, one thought, one proposal. Ids increase strictly within a
/// run; the execution thread hands them out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct JobId(pub u64);

impl core::fmt::Display for JobId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", self.0)
    }
}

wire_enum! {
    /// Why a thought was granted.
    pub enum GrantReason {
        /// The first action of the episode (no window: `b_first`).
        First = 1 => "first",
        /// The next action, thought about while the current one runs (on the prediction).
        Pipelined = 2 => "pipelined",
        /// Serial methods: think while the actuator idles.
        Serial = 3 => "serial",
        /// The speculated state was wrong: think again from the real observation.
        Misprediction = 4 => "misprediction",
        /// The last proposal was not a valid action: think again with the feedback.
        RetryInvalid = 5 => "retry_invalid",
        /// Open-loop methods: the next action of the plan the first request returned,
        /// answered without a request (no thinking, no budget).
        PlanNext = 6 => "plan_next",
        /// The last request failed at the server (down, stalled, an HTTP error, a
        /// malformed stream): ask again after the backoff, nothing dispatched meanwhile.
        RetryServer = 10 => "retry_server",
        /// The episode is over: stop thinking, exit.
        Stop = 9 => "stop",
    }
}

wire_enum! {
    /// Where a running thought is.
    pub enum Phase {
        /// The request was sent.
        Started = 1 => "started",
        /// Thinking tokens are streaming.
        Thinking = 2 => "thinking",
        /// Answer tokens are streaming.
        Answer = 3 => "answer",
    }
}

wire_enum! {
    /// What the reasoning thread answered (the names are the trace's record kinds).
    pub enum ProposalKind {
        /// A valid action for the job's state.
        Valid = 1 => "proposal",
        /// The answer is not a valid action (detail: the feedback given on the retry).
        Invalid = 2 => "rejected",
        /// The session failed (detail: the error).
        ServerError = 3 => "server_error",
        /// Open loop: the plan's next action is not a valid action in the job's state
        /// (detail: the action text), or the plan answer had no action line (detail: why).
        /// No retry, no feedback: the episode ends (`plan invalid`).
        PlanInvalid = 4 => "plan_invalid",
        /// Open loop: the plan has no action left; the episode ends (`plan exhausted`).
        PlanExhausted = 5 => "plan_exhausted",
    }
}

wire_enum! {
    /// How a thought ended: the bridge's `StopReason`, plus `none` for a thought that
    /// never ended because the session failed.
    pub enum ThoughtEnd {
        /// No thought finished (server error).
        Unfinished = 0 => "none",
        /// The model closed its thought itself.
        Natural = 1 => "natural",
        /// The hard budget was reached.
        HardBudget = 2 => "hard_budget",
        /// The watchdog cut it at the deadline.
        DeadlineCut = 3 => "deadline_cut",
        /// Cut for another reason (never on an accepted thought).
        Cut = 4 => "cut",
        /// The server ended the stream for another reason.
        ServerEnd = 5 => "server_end",
        /// The request had no thinking phase.
        NoThinking = 6 => "no_thinking",
    }
}

impl From<pace_llm_bridge::StopReason> for ThoughtEnd {
    fn from(r: pace_llm_bridge::StopReason) -> Self {
        use pace_llm_bridge::StopReason as S;
        match r {
            S::Natural => ThoughtEnd::Natural,
            S::HardBudget => ThoughtEnd::HardBudget,
            S::DeadlineCut => ThoughtEnd::DeadlineCut,
            S::Cut => ThoughtEnd::Cut,
            S::ServerEnd => ThoughtEnd::ServerEnd,
            S::NoThinking => ThoughtEnd::NoThinking,
        }
    }
}

impl ThoughtEnd {
    /// Whether the thought was truncated (hard budget or a cut).
    pub fn is_cut(self) -> bool {
        matches!(
            self,
            ThoughtEnd::HardBudget | ThoughtEnd::DeadlineCut | ThoughtEnd::Cut
        )
    }
}

wire_enum! {
    /// Why the watchdog cut a thought.
    pub enum CutCause {
        /// The running action's end minus the answer margin arrived.
        Deadline = 1 => "deadline",
        /// A newer grant replaced the job.
        Superseded = 2 => "superseded",
        /// The episode ended.
        Stop = 3 => "stop",
    }
}

wire_enum! {
    /// Why the actuator idled before a step (a gap miss). The watchdog decides all but
    /// `serial` and `unattributed`; the summary marks idle time of serial methods `serial` and idle time the
    /// watchdog did not report `unattributed`.
    pub enum GapCause {
        /// The thought and its answer took longer than the action's window.
        Overrun = 1 => "overrun",
        /// The cut itself was late (deadline to stream closed over the limit).
        CutLatency = 2 => "cut_latency",
        /// The server stalled (a token wait over the stall limit).
        ServerStall = 3 => "server_stall",
        /// A proposal of the step was not a valid action; the model thought again.
        InvalidAction = 4 => "invalid_action",
        /// The speculated state was wrong; the model thought again.
        Misprediction = 5 => "misprediction",
        /// The server failed.
        ServerError = 6 => "server_error",
        /// A serial method: the actuator idles while the model thinks, by design.
        Serial = 7 => "serial",
        /// Idle time no watchdog record explains.
        Unattributed = 8 => "unattributed",
        /// The wait for the first token (the server's prefill of the prompt) was over the
        /// stall limit: not a stall between tokens.
        Prefill = 9 => "prefill",
    }
}

wire_enum! {
    /// How a dispatched action is doing.
    pub enum StepOutcome {
        /// Dispatched, not ended yet.
        Running = 0 => "running",
        /// Its effect was applied.
        Succeeded = 1 => "succeeded",
        /// It failed; the world is unchanged.
        Failed = 2 => "failed",
        /// It was cancelled (the episode ended while it ran).
        Cancelled = 3 => "cancelled",
        /// The actuator was lost while it ran: how it ended is unknown, the world model
        /// is left unchanged, and the step is planned again once the actuator is back.
        Lost = 4 => "lost",
    }
}

impl From<&pace_drivers::api::Outcome> for StepOutcome {
    fn from(o: &pace_drivers::api::Outcome) -> Self {
        use pace_drivers::api::Outcome as O;
        match o {
            O::Succeeded => StepOutcome::Succeeded,
            O::Failed { .. } => StepOutcome::Failed,
            O::Cancelled => StepOutcome::Cancelled,
        }
    }
}

wire_enum! {
    /// Why an episode ended.
    pub enum EndReason {
        /// The goal holds.
        Goal = 1 => "goal",
        /// The step limit was reached.
        StepLimit = 2 => "step limit",
        /// Too many proposals in a row were invalid.
        Exhausted = 3 => "proposals exhausted",
        /// An internal error (detail says which); the robot was left idle.
        Fatal = 4 => "fatal",
        /// Ctrl-C or another stop request; the running action was cancelled.
        Interrupted = 5 => "interrupted",
        /// The wall-time limit passed.
        TimeLimit = 6 => "time limit",
        /// The reasoning server failed too many times in a row.
        ServerErrors = 7 => "server errors",
        /// The actuator failed, was lost or refused a command.
        ActuatorFault = 8 => "actuator fault",
        /// The robot's world no longer matches the model.
        WorldDiverged = 9 => "world diverged",
        /// Open loop: every action of the plan ran and the goal does not hold.
        PlanExhausted = 10 => "plan exhausted",
        /// Open loop: the plan's next action is not valid in the actual state (detail: the
        /// action text), or the plan had no action at all (detail: why).
        PlanInvalid = 11 => "plan invalid",
    }
}

wire_enum! {
    /// How the execution thread handles a lost actuator (`actuator_recovery`): each is
    /// a trace record of this kind.
    pub enum ActuatorChange {
        /// Lost (no state for the liveness timeout): the robot holds its safe state,
        /// nothing is dispatched until `actuator_resumed`; the running step is `lost`.
        Lost = 1 => "actuator_lost",
        /// Heard again (e.g. a restarted process); resumed once it is ready and its
        /// world is checked.
        Back = 2 => "actuator_back",
        /// Its world fingerprint matches the model: dispatching resumes.
        Resumed = 3 => "actuator_resumed",
        /// Its world fingerprint does not match the model (or it reports none): the
        /// episode ends `world diverged`.
        Diverged = 4 => "actuator_diverged",
        /// Not back and ready within the recovery timeout: the episode ends
        /// `actuator fault`.
        Timeout = 5 => "actuator_timeout",
    }
}

/// A change of the actuator's liveness as the execution thread handled it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActuatorEvent {
    /// What changed.
    pub change: ActuatorChange,
    /// The step it is about: the lost one, or else the next step to dispatch.
    pub step: u32,
    /// When.
    pub at: MonoTime,
    /// The world fingerprint the actuator reports (0: none, or not known yet).
    pub world: u64,
    /// The model's world fingerprint at that moment.
    pub model: u64,
}

/// The resolved budget decision for one thought: everything the reasoning thread needs
/// to carry it out without deciding anything again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThinkPlan {
    /// The job.
    pub job: JobId,
    /// The step the thought is for.
    pub step: u32,
    /// Why it was granted.
    pub reason: GrantReason,
    /// Soft budget (tokens), as the allocator computed it.
    pub soft: u32,
    /// The effective hard cap the bridge truncates at (tokens; 0 when not thinking).
    pub hard_cap: u32,
    /// The tier whose instruction the prompt carries (`None`: no budget text).
    pub tier: Option<Tier>,
    /// Whether the model thinks at all.
    pub think: bool,
    /// When the watchdog cuts the thought (`None`: never).
    pub cut_at: Option<MonoTime>,
    /// When the running action is expected to end: the proposal is due then (`None`: no
    /// window, first step or serial).
    pub action_end: Option<MonoTime>,
    /// Difficulty factor of the grant.
    pub alpha: f64,
    /// Tokens per nominal second the grant assumed.
    pub v: f64,
    /// Answer margin, nominal s.
    pub answer_margin_s: f64,
    /// Per-request overhead the grant assumed, nominal s.
    pub overhead_s: f64,
    /// Rejected proposals of this step so far.
    pub tries: u32,
    /// The job whose reasoning and action are the prompt's history.
    pub history_job: Option<JobId>,
    /// When the plan was issued.
    pub issued: MonoTime,
}

impl ThinkPlan {
    /// The plan that tells every reader the episode is over (`job` beyond every job
    /// granted; it cuts the thought in flight).
    pub fn stop(job: JobId, step: u32, issued: MonoTime) -> Self {
        ThinkPlan {
            job,
            step,
            reason: GrantReason::Stop,
            soft: 0,
            hard_cap: 0,
            tier: None,
            think: false,
            cut_at: None,
            action_end: None,
            alpha: 0.0,
            v: 0.0,
            answer_margin_s: 0.0,
            overhead_s: 0.0,
            tries: 0,
            history_job: None,
            issued,
        }
    }

    /// The budget instruction for the prompt, if the plan has one.
    pub fn budget_text(&self) -> Option<String> {
        self.tier.map(|t| t.instruction(self.soft))
    }
}

/// The reasoning thread's answer to a [`ThinkPlan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    /// The job answered.
    pub job: JobId,
    /// The job's step.
    pub step: u32,
    /// Valid, invalid or a server error.
    pub kind: ProposalKind,
    /// `pace_drivers::world::action_id` of the proposed action (valid proposals).
    pub action_id: u64,
    /// Thinking tokens used.
    pub tokens: u32,
    /// How the thought ended.
    pub end: ThoughtEnd,
    /// Whether the prompt carried feedback about a rejected answer.
    pub feedback: bool,
    /// Request sent.
    pub started: MonoTime,
    /// Thinking ended.
    pub thinking_end: MonoTime,
    /// Answer parsed.
    pub ended: MonoTime,
    /// Bridge cut latency: `cut()` to stream closed (zero: not cut).
    pub cut_latency: Nanos,
    /// Longest wait between two thinking tokens, or from the last one to a cut (the time
    /// to first token is not included).
    pub max_token_wait: Nanos,
    /// Live decode rate of the server, tokens per wall second (0 = unknown).
    pub live_tokens_per_s: f64,
    /// The longest wait for a first token over the try's requests: request sent to the
    /// first thinking token (to the cut when none came), and the answer request's wait
    /// for its first token after the thinking ended.
    pub first_token_wait: Nanos,
    /// The bridge's per-request overhead estimate, wall seconds (0 = unknown): see
    /// `pace_llm_bridge::SpeedSnapshot::overhead_s`.
    pub live_overhead_s: f64,
    /// The answer text (truncated).
    pub answer: Text,
    /// Feedback (invalid) or error text (truncated).
    pub detail: Text,
    /// Which server of the run's list answered or failed (0: the primary; see
    /// `RunSpec::fallbacks`).
    pub server: u8,
}

impl Proposal {
    /// An empty proposal of `kind` for `plan`, started at `started`.
    pub fn for_plan(plan: &ThinkPlan, kind: ProposalKind, started: MonoTime) -> Self {
        Proposal {
            job: plan.job,
            step: plan.step,
            kind,
            action_id: 0,
            tokens: 0,
            end: ThoughtEnd::Unfinished,
            feedback: false,
            started,
            thinking_end: started,
            ended: started,
            cut_latency: Nanos::ZERO,
            max_token_wait: Nanos::ZERO,
            live_tokens_per_s: 0.0,
            first_token_wait: Nanos::ZERO,
            live_overhead_s: 0.0,
            answer: Text::new(),
            detail: Text::new(),
            server: 0,
        }
    }

    /// Thinking time of this try.
    pub fn think_time(&self) -> Nanos {
        self.ended.saturating_since(self.started)
    }
}

/// Thinking progress of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// The job.
    pub job: JobId,
    /// Its phase.
    pub phase: Phase,
    /// Tokens of the phase so far.
    pub tokens: u32,
    /// When.
    pub at: MonoTime,
}

/// The watchdog cut a job's thought.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cut {
    /// The job cut.
    pub job: JobId,
    /// Its step.
    pub step: u32,
    /// Why.
    pub cause: CutCause,
    /// The cut instant planned (the call's instant for unplanned cuts).
    pub deadline: MonoTime,
    /// When `cut()` was called.
    pub at: MonoTime,
}

/// A gap miss: a step's proposal was ready after the action before it had ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// The job whose proposal was late.
    pub job: JobId,
    /// The step.
    pub step: u32,
    /// Why, as the watchdog decided.
    pub cause: GapCause,
    /// The previous action's end (the proposal's due time).
    pub deadline: MonoTime,
    /// When the proposal was ready.
    pub ready: MonoTime,
}

impl Gap {
    /// How late the proposal was.
    pub fn gap(&self) -> Nanos {
        self.ready.saturating_since(self.deadline)
    }
}

/// What the watchdog reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchdogEvent {
    /// A thought was cut.
    Cut(Cut),
    /// A gap miss.
    Gap(Gap),
}

/// A step: published when its action is dispatched (`outcome` running) and again when
/// it ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepEvent {
    /// Step index.
    pub step: u32,
    /// The job whose proposal runs.
    pub job: JobId,
    /// The action.
    pub action: ActionText,
    /// How it is doing.
    pub outcome: StepOutcome,
    /// Dispatch / start.
    pub start: MonoTime,
    /// Expected end.
    pub expected_end: MonoTime,
    /// Actual end (`None` while running).
    pub end: Option<MonoTime>,
    /// Actuator idle before the start.
    pub gap: Nanos,
    /// End of the previous action to this dispatch, when the proposal was ready at that
    /// end (zero otherwise).
    pub handover: Nanos,
    /// Thinking tokens of the accepted thought.
    pub tokens: u32,
    /// Soft budget of its plan.
    pub soft: u32,
    /// Hard cap of its plan.
    pub hard: u32,
    /// Alpha of its plan.
    pub alpha: f64,
    /// How the accepted thought ended.
    pub thought_end: ThoughtEnd,
    /// Start of the accepted thought.
    pub think_start: MonoTime,
    /// End of the accepted thought (answer parsed).
    pub think_end: MonoTime,
    /// Thinking time of all tries of the step.
    pub think: Nanos,
    /// Rejected proposals of the step.
    pub rejected: u32,
    /// World fingerprint after the step (0 while running).
    pub world: u64,
}

impl StepEvent {
    /// Whether the accepted thought was truncated.
    pub fn cut(&self) -> bool {
        self.thought_end.is_cut()
    }
}

/// The episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeEnd {
    /// Why.
    pub reason: EndReason,
    /// Steps dispatched.
    pub steps: u32,
    /// When.
    pub at: MonoTime,
    /// World fingerprint at the end.
    pub world: u64,
    /// The error of a fatal end (truncated; empty otherwise).
    pub detail: ActionText,
}

/// What the execution thread reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExecEvent {
    /// The first cycle: the episode's time origin (traces and the summary count from it).
    Start {
        /// The origin.
        at: MonoTime,
    },
    /// A step was dispatched or ended.
    Step(StepEvent),
    /// The episode ended.
    End(EpisodeEnd),
    /// The actuator was lost, came back, resumed, diverged or did not come back.
    Actuator(ActuatorEvent),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::assert_round_trips;

    #[test]
    fn every_wire_enum_round_trips_and_rejects_unknown_codes() {
        assert_round_trips(GrantReason::ALL, GrantReason::code, GrantReason::as_str);
        assert_round_trips(Phase::ALL, Phase::code, Phase::as_str);
        assert_round_trips(ProposalKind::ALL, ProposalKind::code, ProposalKind::as_str);
        assert_round_trips(ThoughtEnd::ALL, ThoughtEnd::code, ThoughtEnd::as_str);
        assert_round_trips(CutCause::ALL, CutCause::code, CutCause::as_str);
        assert_round_trips(GapCause::ALL, GapCause::code, GapCause::as_str);
        assert_round_trips(StepOutcome::ALL, StepOutcome::code, StepOutcome::as_str);
        assert_round_trips(
            ActuatorChange::ALL,
            ActuatorChange::code,
            ActuatorChange::as_str,
        );
        assert_round_trips(EndReason::ALL, EndReason::code, EndReason::as_str);
        assert_round_trips(Tier::ALL, Tier::code, Tier::as_str);
        let e = GapCause::try_from(99).unwrap_err();
        assert_eq!(e.to_string(), "unknown GapCause code 99");
    }

    /// Every end reason, grant reason and proposal kind (a trace record kind) is
    /// documented in TRACE.md, as the trace spells it.
    #[test]
    fn every_end_grant_and_proposal_value_is_documented() {
        let trace_md = include_str!("../TRACE.md");
        let documented = |name: &str| trace_md.contains(&format!("`{name}`"));
        for r in EndReason::ALL {
            assert!(documented(r.as_str()), "TRACE.md lacks end reason {r}");
        }
        for r in GrantReason::ALL {
            assert!(documented(r.as_str()), "TRACE.md lacks grant reason {r}");
        }
        for c in ActuatorChange::ALL {
            assert!(
                trace_md.contains(&format!("| `{}` |", c.as_str())),
                "TRACE.md has no row for record kind {c}"
            );
        }
        // `running` is a dispatch, never the outcome of a `step` record.
        for o in StepOutcome::ALL.iter().skip(1) {
            assert!(documented(o.as_str()), "TRACE.md lacks step outcome {o}");
        }
        for k in ProposalKind::ALL {
            assert!(
                trace_md.contains(&format!("| `{}` |", k.as_str())),
                "TRACE.md has no row for record kind {k}"
            );
        }
        assert_eq!(EndReason::ALL.len(), 11);
    }

    #[test]
    fn thought_ends_mirror_the_bridge() {
        use pace_llm_bridge::StopReason as S;
        for (r, name) in [
            (S::Natural, "natural"),
            (S::HardBudget, "hard_budget"),
            (S::DeadlineCut, "deadline_cut"),
            (S::Cut, "cut"),
            (S::ServerEnd, "server_end"),
            (S::NoThinking, "no_thinking"),
        ] {
            // The bridge's serde name and ours agree.
            assert_eq!(serde_json::to_value(r).unwrap(), name);
            assert_eq!(ThoughtEnd::from(r).as_str(), name);
        }
        assert!(ThoughtEnd::HardBudget.is_cut() && !ThoughtEnd::Natural.is_cut());
    }
}
