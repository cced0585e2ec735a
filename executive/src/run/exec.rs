//! The execution thread: a [`CycleEngine`] (absolute deadlines, skip ahead on overrun)
//! driving an [`Actuator`], with the speculation check and the budget allocator.
//!
//! Everything the loop touches is allocated before the first cycle: the states (with
//! room for their effect lists), the step records (capacity = the step limit), the grant
//! buffer, the ports. After that a cycle only copies into that storage; the counting
//! allocator test in `tests/tests/exec_no_alloc.rs` proves it. It never waits for the
//! reasoning thread: proposals and watchdog records are taken with non-blocking
//! receives, grants are published (the readers' buffers overflow safely).
//!
//! Open-loop methods: after the first grant every grant is `plan_next` (no thinking, no
//! budget); the reasoning side, which holds the plan, answers it at once. A
//! `plan_invalid` or `plan_exhausted` answer ends the episode (no retry, no feedback);
//! the ending's detail (the action text) is kept in a fixed-size text until
//! [`ExecCore::finish`], so ending allocates nothing either.

use core::ops::ControlFlow;
use iceoryx2_bb_container::string::String as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pace_drivers::api::{Actuator, ActuatorStatus, Outcome, SubmitError};
use pace_drivers::cycle::{CycleEngine, CycleStats, Tick};
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos, TimeScale};
use pace_drivers::timeline::TimeModel;
use pace_drivers::world::{STATE_RESERVE, action_id, command_for};
use pace_sim::{Action, Problem, State};

use super::bus::{self, Bus, BusError, GrantMsg, ProposalMsg, StepMsg, WatchdogMsg};
use crate::budget::{BudgetAllocator, LiveSpeed};
use crate::config::MethodConfig;
use crate::events::{
    ActionText, ActuatorChange, ActuatorEvent, EndReason, EpisodeEnd, ExecEvent, Gap, GapCause,
    GrantReason, JobId, Proposal, ProposalKind, StepEvent, StepOutcome, ThinkPlan, WatchdogEvent,
};
use pace_drivers::api::fixed_text;

/// How long the end of an episode waits for the actuator to confirm a cancel (wall).
pub const CANCEL_CONFIRM_WAIT: Nanos = Nanos::from_millis(500);
/// A cycle waiting for an external action's end stops this long before the next tick.
const NEWS_MARGIN: Nanos = Nanos::from_micros(30);

/// What the execution thread needs.
#[derive(Debug, Clone)]
pub struct ExecConfig {
    /// The problem.
    pub problem: Arc<Problem>,
    /// The method.
    pub method: MethodConfig,
    /// Wall seconds per nominal second.
    pub time_scale: f64,
    /// Step limit.
    pub limit: u32,
    /// Bus prefix.
    pub prefix: String,
    /// Cycle period.
    pub period: Nanos,
    /// Wall-time limit of the episode.
    pub time_limit: Nanos,
    /// Consecutive server errors before the episode ends.
    pub max_server_errors: u32,
    /// How a failing server is retried, and for how long.
    pub server_retry: ServerRetry,
    /// How long (wall) the episode waits for a lost actuator to come back, holding the
    /// robot's safe state; zero: a loss ends the episode at once (`actuator fault`).
    pub actuator_recovery: Nanos,
}

/// The retry policy of a failing reasoning server. While the server fails, the robot
/// holds a safe state: nothing is dispatched without a valid proposal, and the running
/// action (if any) finishes. The episode ends with `server errors` once at least
/// `max_server_errors` requests failed in a row *and* the outage has lasted
/// `outage_limit` (wall time from the first failure of the row).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerRetry {
    /// Wait before the first retry; it doubles per failure in a row.
    pub backoff_initial: Nanos,
    /// Longest wait between two retries.
    pub backoff_max: Nanos,
    /// How long an outage may last before the episode gives up (0: after
    /// `max_server_errors` failures, however quick).
    pub outage_limit: Nanos,
}

impl ServerRetry {
    /// `pace run`'s policy: retries after 100 ms, 200 ms, ... up to 5 s apart, and no
    /// outage allowance (three failures in a row end the episode).
    pub const DEFAULT: ServerRetry = ServerRetry {
        backoff_initial: Nanos::from_millis(100),
        backoff_max: Nanos::from_millis(5_000),
        outage_limit: Nanos::ZERO,
    };

    /// The wait before retry number `failures_in_row` (1-based).
    pub fn backoff(&self, failures_in_row: u32) -> Nanos {
        let doublings = failures_in_row.saturating_sub(1).min(30);
        let wait = self.backoff_initial.0.saturating_mul(1u64 << doublings);
        Nanos(wait.min(self.backoff_max.0))
    }
}

impl Default for ServerRetry {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Why the execution thread could not start.
#[derive(Debug, thiserror::Error)]
pub enum ExecStartError {
    /// Its bus ports.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The cycle engine refused the period.
    #[error("cycle period: {0}")]
    Cycle(#[from] pace_drivers::cycle::CycleCreateError),
}

/// Why the episode ended, with the error text of a fault.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ending {
    /// Why.
    pub reason: EndReason,
    /// What went wrong (faults only).
    pub detail: Option<String>,
}

impl Ending {
    fn plain(reason: EndReason) -> Self {
        Ending {
            reason,
            detail: None,
        }
    }
}

/// One step as the execution thread recorded it.
#[derive(Debug, Clone, Copy)]
pub struct StepSlot {
    /// The step as last published (outcome running until the action ended).
    pub event: StepEvent,
    /// Gap cause reported by the watchdog.
    pub cause: Option<GapCause>,
    /// The watchdog's gap (proposal ready minus action end).
    pub watchdog_gap: Nanos,
}

/// What the execution thread returns.
#[derive(Debug)]
pub struct ExecOutcome {
    /// Step records.
    pub records: Vec<StepSlot>,
    /// Why it ended.
    pub end: Ending,
    /// The goal holds in the final state.
    pub success: bool,
    /// Start of the episode (first cycle).
    pub t0: MonoTime,
    /// End of the last action (or the end of the loop).
    pub last_end: MonoTime,
    /// Cycle counters and wake-up latency.
    pub cycle: CycleStats,
    /// Hand-over latency: action end to the next dispatch, when the proposal was ready.
    pub handover: Box<LatencyHistogram>,
    /// Mispredictions.
    pub mispredictions: u32,
    /// Invalid proposals.
    pub invalid: u32,
    /// Server errors (retried).
    pub server_errors: u32,
    /// Samples the execution thread's publishers could not send.
    pub publish_failures: u64,
    /// Proposals and watchdog records that did not decode.
    pub decode_errors: u64,
    /// Why the running action could not be cancelled at the end, if it could not.
    pub cancel_error: Option<String>,
    /// Thinking of the step that was never dispatched (all its tries).
    pub unaccepted_think: Nanos,
    /// The wake-up latency histogram itself (copied after the last cycle, so the cycle
    /// loop stays allocation-free); `None` on the virtual clock.
    pub wake_latency: Option<Box<LatencyHistogram>>,
}

#[derive(Debug)]
struct Outstanding {
    plan: ThinkPlan,
}

/// A lost actuator the episode waits for (`ExecConfig::actuator_recovery`): nothing is
/// dispatched meanwhile.
#[derive(Debug, Clone, Copy)]
struct Recovery {
    /// The episode ends if it is not back and ready by then.
    until: MonoTime,
    /// `actuator_back` was reported.
    back: bool,
}

#[derive(Debug)]
struct Running {
    step: u32,
    action: Action,
    nominal_s: f64,
    expected_end: MonoTime,
}

/// The execution thread's inputs and outputs, as the core sees them: the real-time shell
/// implements it on the bus ([`BusIo`]), tests and the virtual-time mode in memory.
/// Implementations must not allocate on the real-time path.
pub trait ExecIo {
    /// The next proposal that arrived, if any (never blocks).
    fn next_proposal(&mut self) -> Option<Proposal>;
    /// The next gap record of the watchdog, if any (never blocks).
    fn next_gap(&mut self) -> Option<Gap>;
    /// Hands `plan` and the state to think about to the reasoning side; an error (the
    /// state does not fit the message) ends the episode.
    fn plan(&mut self, plan: &ThinkPlan, state: &State) -> Result<(), String>;
    /// Reports a step, the start or the end.
    fn event(&mut self, e: &ExecEvent);
    /// Hands the last plan over again, unchanged (a restarted reasoning thread missed
    /// it). Nothing to do where plans cannot be missed (the default).
    fn replan(&mut self) {}
}

/// The execution thread's decisions: the actuator timeline, the speculation check, the
/// budget allocator and the hand-over, driven by [`ExecCore::cycle`] on any [`Clock`].
/// Everything it touches is allocated in [`ExecCore::new`].
#[derive(Debug)]
pub struct ExecCore<'a, A: Actuator, C: Clock, I: ExecIo> {
    cfg: &'a ExecConfig,
    p: &'a Problem,
    act: A,
    clock: C,
    io: I,
    model: TimeModel,
    scale: TimeScale,
    alloc: BudgetAllocator,

    actual: State,
    predicted: State,
    job_state: State,
    ready_state: State,

    records: Vec<StepSlot>,
    handover: Box<LatencyHistogram>,
    outstanding: Option<Outstanding>,
    ready: Option<(Proposal, ThinkPlan)>,
    running: Option<Running>,
    pending_reason: Option<GrantReason>,
    /// A gap reported before its step was dispatched (the watchdog sees the proposal
    /// first).
    early_gap: Option<Gap>,
    next_job: u64,
    history_job: Option<JobId>,
    tries: u32,
    exhausted: u32,
    server_errors_in_row: u32,
    /// When the current run of server errors began (`None`: the server answers).
    outage_since: Option<MonoTime>,
    /// No request before this instant (the backoff after a server error).
    retry_not_before: Option<MonoTime>,
    step_think: Nanos,
    step_rejected: u32,
    last_end: Option<MonoTime>,
    live: LiveSpeed,
    t0: MonoTime,
    mispredictions: u32,
    invalid: u32,
    server_errors: u32,
    end: Option<Ending>,
    /// Set while a lost actuator is awaited.
    recovery: Option<Recovery>,
    /// The detail of an ending decided without allocating (open loop's `plan invalid`),
    /// moved into the [`Ending`] by [`ExecCore::finish`].
    end_text: ActionText,
}

impl<'a, A: Actuator, C: Clock, I: ExecIo> ExecCore<'a, A, C, I> {
    /// A core for `cfg` driving `act` on `clock`, talking through `io`; every buffer
    /// is allocated here.
    pub fn new(cfg: &'a ExecConfig, act: A, clock: C, io: I) -> Self {
        let p = &*cfg.problem;
        let st = || {
            let mut s = p.initial_state();
            s.reserve(STATE_RESERVE, STATE_RESERVE);
            s
        };
        ExecCore {
            cfg,
            p,
            act,
            clock,
            io,
            model: TimeModel::scaled(cfg.time_scale),
            scale: TimeScale(cfg.time_scale),
            alloc: BudgetAllocator::new(cfg.method.budget.clone()),
            actual: st(),
            predicted: st(),
            job_state: st(),
            ready_state: st(),
            records: Vec::with_capacity(cfg.limit as usize + 1),
            handover: Box::new(LatencyHistogram::new()),
            outstanding: None,
            ready: None,
            running: None,
            pending_reason: None,
            early_gap: None,
            next_job: 1,
            history_job: None,
            tries: 0,
            exhausted: 0,
            server_errors_in_row: 0,
            outage_since: None,
            retry_not_before: None,
            step_think: Nanos::ZERO,
            step_rejected: 0,
            last_end: None,
            live: LiveSpeed::NONE,
            t0: MonoTime::ZERO,
            mispredictions: 0,
            invalid: 0,
            server_errors: 0,
            end: None,
            recovery: None,
            end_text: ActionText::new(),
        }
    }

    /// The time origin: reports the episode's start.
    pub fn start(&mut self) {
        self.t0 = self.clock.now();
        self.io.event(&ExecEvent::Start { at: self.t0 });
    }

    /// The io (tests feed proposals and read plans through it).
    pub fn io_mut(&mut self) -> &mut I {
        &mut self.io
    }

    /// The io.
    pub fn io(&self) -> &I {
        &self.io
    }

    /// The actuator.
    pub fn actuator(&self) -> &A {
        &self.act
    }

    /// The actuator, after the episode (a bench reads what it recorded).
    pub fn into_actuator(self) -> A {
        self.act
    }

    /// Whether the episode has ended (the next [`ExecCore::cycle`] breaks). The detail
    /// of a `plan invalid` end is added by [`ExecCore::finish`].
    pub fn ended(&self) -> Option<&Ending> {
        self.end.as_ref()
    }

    /// The steps dispatched so far.
    pub fn steps(&self) -> &[StepSlot] {
        &self.records
    }

    /// Ends the episode with `reason` (the driver of the core saw something the core
    /// cannot, e.g. a virtual-time run with nothing left to happen).
    pub fn abort(&mut self, reason: EndReason, detail: String) {
        self.fail(reason, detail);
    }

    /// A restarted reasoning thread has not seen the thought it is owed: the outstanding
    /// plan is handed over again (nothing happens when no thought is outstanding).
    pub fn replan_outstanding(&mut self) {
        if self.outstanding.is_some() {
            self.io.replan();
        }
    }

    /// When the running action is expected to end, if one runs.
    pub fn running_until(&self) -> Option<MonoTime> {
        self.running.as_ref().map(|r| r.expected_end)
    }

    /// When the backoff after a server error ends, if the core is waiting for it.
    pub fn retry_at(&self) -> Option<MonoTime> {
        self.retry_not_before
    }
}

/// Where the execution thread is, for [`ExecHook`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExecPhase {
    /// Start-up is over: the first cycle comes next.
    Started,
    /// The last cycle ran; `published` samples were sent by the cycles in between.
    Ended {
        /// Samples published by the cycles (grants and step records).
        published: u64,
    },
}

/// Called on the execution thread at the [`ExecPhase`] boundaries (e.g. by the
/// counting-allocator test, which counts this thread's allocations in between).
pub type ExecHook = fn(ExecPhase);

/// The bus side of the execution thread: non-blocking takes, safe-overflow publishes,
/// one preallocated grant message.
#[derive(Debug)]
pub struct BusIo {
    grant_pub: bus::Pub<GrantMsg>,
    step_pub: bus::Pub<StepMsg>,
    proposal_sub: bus::Sub<ProposalMsg>,
    gap_sub: bus::Sub<WatchdogMsg>,
    grant_notifier: iceoryx2::port::notifier::Notifier<pace_drivers::ipc::Svc>,
    wake_notifier: iceoryx2::port::notifier::Notifier<pace_drivers::ipc::Svc>,
    grant_buf: Box<GrantMsg>,
}

impl BusIo {
    /// Opens the execution thread's ports.
    pub fn open(bus: &Bus) -> Result<Self, BusError> {
        Ok(BusIo {
            grant_pub: bus.grant_pub()?,
            step_pub: bus.step_pub()?,
            proposal_sub: bus.proposal_sub()?,
            gap_sub: bus.gap_sub()?,
            grant_notifier: bus.grant_notifier()?,
            wake_notifier: bus.wake_notifier()?,
            grant_buf: Box::new(GrantMsg::zeroed()),
        })
    }

    fn sent(&self) -> u64 {
        self.grant_pub.sent() + self.step_pub.sent()
    }
}

impl ExecIo for BusIo {
    fn next_proposal(&mut self) -> Option<Proposal> {
        self.proposal_sub.take()
    }

    fn next_gap(&mut self) -> Option<Gap> {
        // Cut records are for the trace; the execution thread needs the gaps.
        loop {
            match self.gap_sub.take()? {
                WatchdogEvent::Gap(g) => return Some(g),
                WatchdogEvent::Cut(_) => {}
            }
        }
    }

    fn plan(&mut self, plan: &ThinkPlan, state: &State) -> Result<(), String> {
        let gm = &mut *self.grant_buf;
        gm.set_plan(plan);
        if plan.reason == GrantReason::Stop {
            gm.state_len = 0;
        } else {
            match state.encode(&mut gm.state) {
                Ok(n) => gm.state_len = n as u32,
                Err(e) => return Err(format!("state does not fit the grant message: {e}")),
            }
        }
        self.grant_pub.send(gm);
        let _ = self.grant_notifier.notify();
        let _ = self.wake_notifier.notify();
        Ok(())
    }

    fn event(&mut self, e: &ExecEvent) {
        self.step_pub.publish(e);
    }

    fn replan(&mut self) {
        self.grant_pub.send(&mut *self.grant_buf);
        let _ = self.grant_notifier.notify();
        let _ = self.wake_notifier.notify();
    }
}

/// How the actuator's world was made the instance's initial world before an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorldAtStart {
    /// The actuator reset it (a simulator).
    Reset,
    /// It cannot reset, and the world it reports is the model's initial world already.
    Matched,
    /// It cannot reset and reports no world: nothing to check against.
    Unchecked,
}

/// Why the actuator's world cannot start the episode (nothing was dispatched).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WorldStartError {
    /// The world it reports is not the instance's initial world, and it could not reset.
    #[error(
        "the actuator's world {world:#x} is not the initial world of {instance} ({model:#x}) and it did not reset ({why}): reset the scene or restart the actuator on this instance"
    )]
    Differs {
        /// The instance.
        instance: String,
        /// What the actuator reports.
        world: u64,
        /// The model's initial world.
        model: u64,
        /// Why it did not reset.
        why: pace_drivers::api::ResetError,
    },
    /// It reset, but reports another world than the model's.
    #[error(
        "the actuator reset to {instance} but reports world {world:#x}, the model says {model:#x}"
    )]
    ResetMismatch {
        /// The instance.
        instance: String,
        /// What the actuator reports.
        world: u64,
        /// The model's initial world.
        model: u64,
    },
    /// It is busy, lost or did not answer.
    #[error("the actuator could not reset to {instance}: {why}")]
    Unavailable {
        /// The instance.
        instance: String,
        /// Why.
        why: pace_drivers::api::ResetError,
    },
}

/// Before an episode on an actuator that outlives episodes (an external process): asks
/// it to reset its world to `problem`'s initial state, and otherwise checks that the
/// world it reports is that state, so the model and the world start equal.
pub fn prepare_world<A: Actuator>(
    act: &mut A,
    problem: &Problem,
) -> Result<WorldAtStart, WorldStartError> {
    use pace_drivers::api::{InstanceRef, ResetError};
    let task = problem.task().unwrap_or("");
    let instance = match problem.seed() {
        Some(s) => format!("{task} seed {s}"),
        None => task.to_owned(),
    };
    let model = problem.initial_state().fingerprint();
    let why = match act.reset(InstanceRef {
        task,
        seed: problem.seed(),
    }) {
        Ok(()) => {
            let world = act_world(act);
            return if world == model || world == 0 {
                Ok(WorldAtStart::Reset)
            } else {
                Err(WorldStartError::ResetMismatch {
                    instance,
                    world,
                    model,
                })
            };
        }
        // An actuator older than the reset command answers "malformed".
        Err(
            e @ (ResetError::Unsupported
            | ResetError::UnknownInstance
            | ResetError::Transport(pace_drivers::api::TransportFailure::Malformed)),
        ) => e,
        Err(why) => return Err(WorldStartError::Unavailable { instance, why }),
    };
    match act_world(act) {
        0 => Ok(WorldAtStart::Unchecked),
        w if w == model => Ok(WorldAtStart::Matched),
        world => Err(WorldStartError::Differs {
            instance,
            world,
            model,
            why,
        }),
    }
}

fn act_world<A: Actuator>(act: &mut A) -> u64 {
    let _ = act.poll();
    act.world_fingerprint().map_or(0, |w| w.0)
}

/// Runs the episode on the calling thread (the execution thread) until it ends.
pub fn run<A: Actuator>(
    cfg: &ExecConfig,
    act: A,
    stop: &AtomicBool,
    replan: &AtomicBool,
    bus: &Bus,
    hook: Option<ExecHook>,
) -> Result<ExecOutcome, ExecStartError> {
    let io = BusIo::open(bus)?;
    let mut engine = CycleEngine::new(MonotonicClock, cfg.period)?;
    let mut core = ExecCore::new(cfg, act, MonotonicClock, io);
    core.start();
    let never = AtomicBool::new(false);
    // Everything the thread publishes: bus messages and an external actuator's commands.
    let sent = |core: &ExecCore<'_, A, MonotonicClock, BusIo>| {
        core.io.sent() + core.actuator().messages_sent()
    };
    let sent_at_start = sent(&core);
    if let Some(h) = hook {
        h(ExecPhase::Started);
    }
    engine.run(&never, |tick| {
        // Raised by the episode's supervision after it restarted the reasoning thread.
        // A load first: the common case stays a plain read, no write to the shared line.
        if replan.load(Ordering::Relaxed) && replan.swap(false, Ordering::Relaxed) {
            core.replan_outstanding();
        }
        core.cycle(tick, stop.load(Ordering::Relaxed))
    });
    if let Some(h) = hook {
        h(ExecPhase::Ended {
            published: sent(&core) - sent_at_start,
        });
    }
    let mut outcome = core.finish(engine.stats());
    outcome.wake_latency = Some(Box::new(engine.histogram().clone()));
    let io = &core.io;
    outcome.publish_failures = io.grant_pub.failed + io.step_pub.failed;
    outcome.decode_errors = io.proposal_sub.decode_errors + io.gap_sub.decode_errors;
    Ok(outcome)
}

impl<A: Actuator, C: Clock, I: ExecIo> ExecCore<'_, A, C, I> {
    /// One cycle at `tick`: the step, and a second one at the running action's end if
    /// that comes before the next cycle (so the actuator does not idle for the rest of
    /// the period). `stop`: a stop was requested (Ctrl-C).
    pub fn cycle(&mut self, tick: &Tick, stop: bool) -> ControlFlow<()> {
        if self.end.is_none() {
            self.step_cycle(tick.woke, stop);
        }
        let next = tick.deadline + self.cfg.period;
        // Both waits stop short of the next tick: a cycle that ran past it would make the
        // cycle engine skip that tick, and an end arriving then would wait a whole period.
        let wait_until = MonoTime(next.0.saturating_sub(NEWS_MARGIN.0));
        if self.end.is_none()
            && let Some(r) = &self.running
            && r.expected_end < wait_until
            && r.expected_end > self.clock.now()
        {
            self.clock.sleep_until(r.expected_end);
            self.step_cycle(self.clock.now(), stop);
        }
        // An external actuator's end arrives after its expected end (its own wake-up and
        // the state message): take it when it arrives, not at the next cycle.
        while self.end.is_none()
            && let Some(r) = &self.running
            && r.expected_end <= self.clock.now()
            && self.clock.now() < wait_until
            && self.act.wait_for_news(wait_until)
        {
            self.step_cycle(self.clock.now(), stop);
        }
        if self.end.is_some() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }

    fn fail(&mut self, reason: EndReason, detail: String) {
        if self.end.is_none() {
            self.end = Some(Ending {
                reason,
                detail: Some(detail),
            });
        }
    }

    fn end_with(&mut self, reason: EndReason) {
        self.end = Some(Ending::plain(reason));
    }

    fn step_cycle(&mut self, now: MonoTime, stop: bool) {
        if stop {
            return self.end_with(EndReason::Interrupted);
        }
        if now.saturating_since(self.t0) > self.cfg.time_limit {
            return self.end_with(EndReason::TimeLimit);
        }
        if self.recovery.is_some() {
            self.await_actuator(now);
            if self.end.is_some() {
                return;
            }
        }
        let status = match self.act.poll() {
            Ok(s) => s,
            Err(e) => return self.fail(EndReason::ActuatorFault, format!("actuator: {e}")),
        };
        match status {
            ActuatorStatus::Lost { .. } if self.recovery.is_none() => {
                self.actuator_lost(now);
                if self.end.is_some() {
                    return;
                }
            }
            ActuatorStatus::Done {
                step,
                outcome,
                start,
                end,
                world,
                ..
            } if self.running.as_ref().is_some_and(|r| r.step == step) => {
                self.action_ended(outcome, start, end, world.0);
                if self.end.is_some() {
                    return;
                }
            }
            _ => {}
        }
        self.take_proposals();
        if self.end.is_some() {
            return;
        }
        self.take_watchdog();
        // The safe state: nothing is dispatched while the actuator is awaited (thoughts
        // go on, and the ready proposal waits).
        if self.recovery.is_none() {
            self.dispatch();
        }
        if self.end.is_some() {
            return;
        }
        self.keep_reasoning_busy(now);
    }

    /// The actuator is lost. Without a recovery timeout the episode ends (`actuator
    /// fault`). With one, the robot holds its safe state: the running step is recorded
    /// `lost` (its outcome is unknown, the world model is left unchanged, so the
    /// thought or proposal about its predicted result is a misprediction and the step is
    /// planned again) and [`ExecCore::await_actuator`] waits for the actuator.
    fn actuator_lost(&mut self, now: MonoTime) {
        if self.cfg.actuator_recovery == Nanos::ZERO {
            return self.fail(EndReason::ActuatorFault, "actuator lost".into());
        }
        let step = match self.running.take() {
            Some(r) => {
                let start = self
                    .records
                    .get(r.step as usize)
                    .map_or(now, |s| s.event.start);
                self.record_end(r.step, StepOutcome::Lost, start, now);
                self.check_speculation();
                r.step
            }
            None => self.records.len() as u32,
        };
        self.recovery = Some(Recovery {
            until: now + self.cfg.actuator_recovery,
            back: false,
        });
        self.actuator_event(ActuatorChange::Lost, step, now);
    }

    /// While the actuator is awaited: once it is heard again and ready, dispatching
    /// resumes if the world it reports is the model's; a different (or no) world ends
    /// the episode `world diverged`, no actuator by the deadline `actuator fault`.
    fn await_actuator(&mut self, now: MonoTime) {
        let Some(rec) = self.recovery else { return };
        let step = self.records.len() as u32;
        let status = match self.act.reconnect() {
            Ok(s) => s,
            Err(e) => return self.fail(EndReason::ActuatorFault, format!("actuator: {e}")),
        };
        if let Some(s) = status.filter(|s| !matches!(s, ActuatorStatus::Lost { .. })) {
            if !rec.back {
                self.actuator_event(ActuatorChange::Back, step, now);
                self.recovery = Some(Recovery { back: true, ..rec });
            }
            // A stalled (not restarted) actuator may still run the lost action: wait.
            if s.is_ready() {
                let model = self.actual.fingerprint();
                let world = self.act.world_fingerprint().map_or(0, |w| w.0);
                if world == model {
                    self.recovery = None;
                    self.actuator_event(ActuatorChange::Resumed, step, now);
                    // Gaps and hand-overs of the next step count from here.
                    if !self.records.is_empty() {
                        self.last_end = Some(now);
                    }
                    return;
                }
                self.actuator_event(ActuatorChange::Diverged, step, now);
                return self.fail(
                    EndReason::WorldDiverged,
                    format!(
                        "the actuator came back with world {world:#x}, the model says {model:#x}"
                    ),
                );
            }
        }
        if now >= rec.until {
            self.actuator_event(ActuatorChange::Timeout, step, now);
            self.fail(
                EndReason::ActuatorFault,
                format!(
                    "actuator lost and not back within {:.3} s",
                    self.cfg.actuator_recovery.as_secs_f64()
                ),
            );
        }
    }

    fn actuator_event(&mut self, change: ActuatorChange, step: u32, at: MonoTime) {
        let world = match change {
            ActuatorChange::Lost | ActuatorChange::Timeout => 0,
            _ => self.act.world_fingerprint().map_or(0, |w| w.0),
        };
        self.io.event(&ExecEvent::Actuator(ActuatorEvent {
            change,
            step,
            at,
            world,
            model: self.actual.fingerprint(),
        }));
    }

    fn action_ended(&mut self, outcome: Outcome, start: MonoTime, end: MonoTime, world: u64) {
        let Some(r) = self.running.take() else { return };
        let ok = outcome.is_success();
        if ok && let Err(e) = self.p.step(&mut self.actual, &r.action) {
            return self.fail(
                EndReason::WorldDiverged,
                format!("the world model rejects executed step {}: {e}", r.step),
            );
        }
        if world != 0 && world != self.actual.fingerprint() {
            return self.fail(EndReason::WorldDiverged, format!(
                "world fingerprint after step {} is {world:#x}, the model says {:#x}: the robot's world diverged",
                r.step,
                self.actual.fingerprint()
            ));
        }
        self.record_end(r.step, (&outcome).into(), start, end);
        self.last_end = Some(end);
        self.alloc.record(ok);
        if self.p.is_goal(&self.actual) {
            return self.end_with(EndReason::Goal);
        }
        if self.records.len() as u32 >= self.cfg.limit {
            return self.end_with(EndReason::StepLimit);
        }
        self.check_speculation();
    }

    /// Speculation check: the thought in flight, or the ready proposal, was about the
    /// predicted state; against the actual one it is superseded.
    fn check_speculation(&mut self) {
        if self.outstanding.is_some() && !self.job_state.same_observable(&self.actual) {
            self.mispredictions += 1;
            self.outstanding = None; // superseded: the watchdog cuts it on the next grant
            self.pending_reason = Some(GrantReason::Misprediction);
        }
        if self.ready.is_some() && !self.ready_state.same_observable(&self.actual) {
            self.mispredictions += 1;
            self.ready = None;
            self.pending_reason = Some(GrantReason::Misprediction);
        }
    }

    /// Marks step `step` ended and publishes it.
    fn record_end(&mut self, step: u32, outcome: StepOutcome, start: MonoTime, end: MonoTime) {
        let world = self.actual.fingerprint();
        if let Some(slot) = self.records.get_mut(step as usize) {
            let e = &mut slot.event;
            e.outcome = outcome;
            e.start = start;
            e.end = Some(end);
            e.world = world;
            self.io.event(&ExecEvent::Step(*e));
        }
    }

    fn take_proposals(&mut self) {
        while let Some(p) = self.io.next_proposal() {
            let Some(o) = self.outstanding.take_if(|o| o.plan.job == p.job) else {
                continue; // superseded job
            };
            self.step_think += p.think_time();
            if p.live_tokens_per_s > 0.0 {
                self.live.v = Some(self.scale.nominal_rate(p.live_tokens_per_s));
            }
            if p.live_overhead_s > 0.0 {
                self.live.overhead_s =
                    Some(self.scale.nominal(Nanos::from_secs_f64(p.live_overhead_s)));
            }
            match p.kind {
                ProposalKind::Valid => {
                    self.server_answers();
                    self.ready_state.copy_from(&self.job_state);
                    self.ready = Some((p, o.plan));
                }
                ProposalKind::Invalid => {
                    self.server_answers();
                    self.invalid += 1;
                    self.step_rejected += 1;
                    self.tries += 1;
                    self.alloc.record(false);
                    self.pending_reason = Some(GrantReason::RetryInvalid);
                    if self.tries >= self.cfg.method.max_tries_per_step {
                        self.exhausted += 1;
                        self.tries = 0;
                        if self.exhausted >= self.cfg.method.max_exhausted {
                            return self.end_with(EndReason::Exhausted);
                        }
                    }
                }
                // Open loop: the plan is used up, or its next action is not valid in the
                // actual state. No retry and no feedback: the episode ends.
                ProposalKind::PlanExhausted => return self.end_with(EndReason::PlanExhausted),
                ProposalKind::PlanInvalid => {
                    self.server_answers();
                    self.invalid += 1;
                    self.end_text = fixed_text(p.detail.as_str());
                    return self.end_with(EndReason::PlanInvalid);
                }
                ProposalKind::ServerError => {
                    self.server_errors += 1;
                    self.server_errors_in_row += 1;
                    let now = self.clock.now();
                    let since = *self.outage_since.get_or_insert(p.started.min(now));
                    let retry = self.cfg.server_retry;
                    if self.server_errors_in_row >= self.cfg.max_server_errors
                        && now.saturating_since(since) >= retry.outage_limit
                    {
                        return self.fail(
                            EndReason::ServerErrors,
                            format!(
                                "server error ({} in a row over {:.1} s): {}",
                                self.server_errors_in_row,
                                now.saturating_since(since).as_secs_f64(),
                                p.detail.as_str()
                            ),
                        );
                    }
                    self.retry_not_before = Some(now + retry.backoff(self.server_errors_in_row));
                    self.pending_reason = Some(GrantReason::RetryServer);
                }
            }
        }
    }

    /// The server answered (validly or not): the outage, if any, is over.
    fn server_answers(&mut self) {
        self.server_errors_in_row = 0;
        self.outage_since = None;
        self.retry_not_before = None;
    }

    fn take_watchdog(&mut self) {
        while let Some(g) = self.io.next_gap() {
            match self.records.get_mut(g.step as usize) {
                Some(slot) => {
                    slot.cause = Some(g.cause);
                    slot.watchdog_gap = g.gap();
                }
                None => self.early_gap = Some(g),
            }
        }
    }

    fn dispatch(&mut self) {
        if self.running.is_some() || !self.act.status().is_ready() {
            return;
        }
        let Some((prop, plan)) = self.ready.take() else {
            return;
        };
        let p = self.p;
        let mut found = None;
        p.for_each_valid_action(&self.actual, |a| {
            if found.is_none() && action_id(p, &a).0 == prop.action_id {
                found = Some(a);
            }
        });
        let Some(action) = found else {
            // Validated against a state that is not the actual one: think again.
            self.mispredictions += 1;
            self.pending_reason = Some(GrantReason::Misprediction);
            return;
        };
        let step = self.records.len() as u32;
        let cmd = command_for(p, step, &action, &self.model);
        let acc = match self.act.submit(&cmd) {
            Ok(a) => a,
            // Lost before it accepted: the proposal waits for the actuator to come back.
            Err(SubmitError::Lost) if self.cfg.actuator_recovery > Nanos::ZERO => {
                self.ready = Some((prop, plan));
                return self.actuator_lost(self.clock.now());
            }
            Err(e) => {
                return self.fail(
                    EndReason::ActuatorFault,
                    format!("actuator refused step {step}: {e}"),
                );
            }
        };
        if let Err(e) = p.predict_into(&self.actual, &action, &mut self.predicted) {
            return self.fail(EndReason::Fatal, format!("cannot predict step {step}: {e}"));
        }
        let start = acc.start;
        let (gap, handover) = match self.last_end {
            Some(le) => {
                let gap = start.saturating_since(le);
                // The proposal was there when the last action ended: pure hand-over
                // (recorded even when it took no time at all, as on a mock clock).
                let h = (prop.ended <= le).then(|| self.clock.now().saturating_since(le));
                (gap, h)
            }
            None => (Nanos::ZERO, None),
        };
        if let Some(h) = handover {
            self.handover.record(h);
        }
        let handover = handover.unwrap_or(Nanos::ZERO);
        let event = StepEvent {
            step,
            job: prop.job,
            action: cmd.text,
            outcome: StepOutcome::Running,
            start,
            expected_end: acc.expected_end,
            end: None,
            gap,
            handover,
            tokens: prop.tokens,
            soft: plan.soft,
            hard: plan.hard_cap,
            alpha: plan.alpha,
            thought_end: prop.end,
            think_start: prop.started,
            think_end: prop.ended,
            think: self.step_think,
            rejected: self.step_rejected,
            world: 0,
        };
        // A gap of a later step stays until that step is dispatched.
        let (cause, watchdog_gap) = match self.early_gap.take_if(|g| g.step == step) {
            Some(g) => (Some(g.cause), g.gap()),
            None => (None, Nanos::ZERO),
        };
        self.records.push(StepSlot {
            event,
            cause,
            watchdog_gap,
        });
        self.io.event(&ExecEvent::Step(event));
        let nominal_s = self.scale.nominal(cmd.nominal);
        self.running = Some(Running {
            step,
            action,
            nominal_s,
            expected_end: acc.expected_end,
        });
        if self.cfg.method.history {
            self.history_job = Some(prop.job);
        }
        self.tries = 0;
        self.exhausted = 0;
        self.step_think = Nanos::ZERO;
        self.step_rejected = 0;
        self.pending_reason = None;
    }

    fn keep_reasoning_busy(&mut self, now: MonoTime) {
        if self.outstanding.is_some() || self.ready.is_some() {
            return;
        }
        if self.retry_not_before.is_some_and(|t| now < t) {
            return; // backing off a failing server
        }
        self.retry_not_before = None;
        let m = &self.cfg.method;
        let next_step = self.records.len() as u32;
        let (window, action_end) = match &self.running {
            Some(r) => {
                // Serial methods think only while the actuator idles.
                if !m.pipelined() || self.p.is_goal(&self.predicted) || next_step >= self.cfg.limit
                {
                    return;
                }
                (Some(r.nominal_s), r.expected_end)
            }
            None => (None, MonoTime::ZERO),
        };
        // Open loop: after the first step, the plan's next action (no request).
        let plan_next = m.open_loop() && next_step > 0;
        let pending = self.pending_reason.take();
        let reason = if plan_next {
            GrantReason::PlanNext
        } else {
            pending.unwrap_or(if next_step == 0 {
                GrantReason::First
            } else if m.pipelined() {
                GrantReason::Pipelined
            } else {
                GrantReason::Serial
            })
        };
        let g = match (reason, window) {
            (GrantReason::First, _) => self.alloc.first(self.live),
            (_, Some(w)) => self.alloc.next(w, self.live),
            (_, None) => match self.records.last() {
                Some(last) => {
                    let e = &last.event;
                    let exec_s = self.scale.nominal(e.expected_end.saturating_since(e.start));
                    self.alloc.next(exec_s, self.live)
                }
                None => self.alloc.first(self.live),
            },
        };
        let cut_at =
            (window.is_some() && m.control.hard() && m.deadline_cut && m.thinking).then(|| {
                let margin = self.scale.wall(g.answer_margin_s);
                // At least b_min tokens of thought, even when the window is already short.
                let min_think = self.scale.wall(f64::from(m.budget.b_min) / g.v.max(1e-9));
                let planned = MonoTime(action_end.0.saturating_sub(margin.0));
                planned.max(now + min_think)
            });
        let plan = ThinkPlan {
            job: JobId(self.next_job),
            step: next_step,
            reason,
            soft: if plan_next { 0 } else { g.soft },
            hard_cap: if plan_next { 0 } else { m.hard_cap(&g) },
            tier: if plan_next { None } else { m.prompt_tier(&g) },
            think: m.thinking && !plan_next,
            cut_at,
            action_end: window.map(|_| action_end),
            alpha: g.alpha,
            v: g.v,
            answer_margin_s: g.answer_margin_s,
            overhead_s: g.overhead_s,
            tries: self.tries,
            history_job: self.history_job,
            issued: now,
        };
        if window.is_some() {
            self.job_state.copy_from(&self.predicted);
        } else {
            self.job_state.copy_from(&self.actual);
        }
        if let Err(e) = self.io.plan(&plan, &self.job_state) {
            return self.fail(EndReason::Fatal, e);
        }
        self.outstanding = Some(Outstanding { plan });
        self.next_job += 1;
    }

    /// Leaves the robot idle and safe: cancels the running action and waits (bounded)
    /// for the actuator to confirm, so the trace records the cancelled step.
    fn cancel_running(&mut self) -> Option<String> {
        let r = self.running.take()?;
        if let Err(e) = self.act.cancel(r.step) {
            return Some(format!("cancel of step {} failed: {e}", r.step));
        }
        let until = self.clock.now() + CANCEL_CONFIRM_WAIT;
        loop {
            match self.act.poll() {
                Ok(ActuatorStatus::Done {
                    step,
                    outcome,
                    start,
                    end,
                    ..
                }) if step == r.step => {
                    self.record_end(step, (&outcome).into(), start, end);
                    return None;
                }
                Ok(_) => {}
                Err(e) => return Some(format!("step {} cancelled, then: {e}", r.step)),
            }
            let now = self.clock.now();
            if now >= until {
                return Some(format!(
                    "step {} cancelled, but the actuator did not confirm within {} ms",
                    r.step,
                    CANCEL_CONFIRM_WAIT.0 / 1_000_000
                ));
            }
            self.clock.sleep_until(now + Nanos::from_micros(200));
        }
    }

    /// Ends the episode: cancels the running action (waiting for its confirmation),
    /// reports the end, stops the reasoning side; returns the outcome (the core keeps
    /// its io, which has the last events and the stop plan).
    pub fn finish(&mut self, cycle: CycleStats) -> ExecOutcome {
        let mut end = self
            .end
            .take()
            .unwrap_or(Ending::plain(EndReason::Interrupted));
        if end.detail.is_none() && !self.end_text.is_empty() {
            end.detail = Some(self.end_text.as_str().to_string());
        }
        let cancel_error = self.cancel_running();
        if let Some(e) = &cancel_error {
            tracing::warn!("{e}");
        }
        let now = self.clock.now();
        self.io.event(&ExecEvent::End(EpisodeEnd {
            reason: end.reason,
            steps: self.records.len() as u32,
            at: now,
            world: self.actual.fingerprint(),
            detail: fixed_text(end.detail.as_deref().unwrap_or("")),
        }));
        // Stop the reasoning thread (and, through the watchdog, any thought in flight).
        let stop = ThinkPlan::stop(JobId(self.next_job), self.records.len() as u32, now);
        let _ = self.io.plan(&stop, &self.actual);
        ExecOutcome {
            success: self.p.is_goal(&self.actual),
            last_end: self.last_end.unwrap_or(now),
            records: std::mem::take(&mut self.records),
            end,
            t0: self.t0,
            cycle,
            handover: std::mem::replace(&mut self.handover, Box::new(LatencyHistogram::new())),
            mispredictions: self.mispredictions,
            invalid: self.invalid,
            server_errors: self.server_errors,
            publish_failures: 0,
            decode_errors: 0,
            cancel_error,
            unaccepted_think: self.step_think,
            wake_latency: None,
        }
    }
}
