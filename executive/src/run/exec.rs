//! The execution thread: a [`CycleEngine`] (absolute deadlines, skip ahead on overrun)
//! driving an [`Actuator`], with the speculation check and the budget allocator.
//!
//! Everything the loop touches is allocated before the first cycle: the states (with
//! room for their effect lists), the step records (capacity = the step limit), the grant
//! buffer, the ports. After that a cycle only copies into that storage; the counting
//! allocator test in `tests/tests/exec_no_alloc.rs` proves it. It never waits for the
//! reasoning thread: proposals and watchdog records are taken with non-blocking
//! receives, grants are published (the readers' buffers overflow safely).

use core::ops::ControlFlow;
use iceoryx2_bb_container::string::String as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pace_drivers::api::{Actuator, ActuatorStatus, Outcome};
use pace_drivers::cycle::{CycleEngine, CycleStats, Tick};
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos};
use pace_drivers::timeline::TimeModel;
use pace_drivers::world::{STATE_RESERVE, action_id, command_for};
use pace_sim::{Action, Problem, State};

use super::bus::{self, Bus, BusError, GrantMsg, GrantReason, ProposalMsg, StepMsg, WatchdogMsg};
use crate::budget::{BudgetAllocator, Grant};
use crate::config::MethodConfig;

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
}

/// Why the episode ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// The goal holds.
    Goal,
    /// The step limit was reached.
    StepLimit,
    /// Too many invalid proposals.
    Exhausted,
    /// Ctrl-C (or another stop request).
    Interrupted,
    /// The wall-time limit passed.
    TimeLimit,
    /// Something failed; the robot was left idle.
    Fatal(String),
}

impl End {
    /// Text for the summary.
    pub fn describe(&self) -> String {
        match self {
            End::Goal => "goal".into(),
            End::StepLimit => "step limit".into(),
            End::Exhausted => "proposals exhausted".into(),
            End::Interrupted => "interrupted".into(),
            End::TimeLimit => "time limit".into(),
            End::Fatal(e) => e.clone(),
        }
    }
    fn code(&self) -> u32 {
        match self {
            End::Goal => bus::END_GOAL,
            End::StepLimit => bus::END_STEP_LIMIT,
            End::Exhausted => bus::END_EXHAUSTED,
            End::Interrupted => bus::END_INTERRUPTED,
            End::TimeLimit => bus::END_TIME_LIMIT,
            End::Fatal(_) => bus::END_FATAL,
        }
    }
}

/// One step as the execution thread recorded it.
#[derive(Debug, Clone, Copy)]
pub struct StepSlot {
    /// The record as published (`kind` = done once the action ended).
    pub msg: StepMsg,
    /// Gap cause reported by the watchdog (`GapCause` code, 0 = none).
    pub cause: u32,
    /// The watchdog's gap (proposal ready minus action end), ns.
    pub watchdog_gap_ns: u64,
}

/// What the execution thread returns.
#[derive(Debug)]
pub struct ExecOutcome {
    /// Step records.
    pub records: Vec<StepSlot>,
    /// Why it ended.
    pub end: End,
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
}

struct Outstanding {
    job: u64,
    grant: Grant,
    reason: GrantReason,
}

struct Running {
    step: u32,
    action: Action,
    nominal_s: f64,
    expected_end: MonoTime,
}

/// Everything the cycle body uses, allocated up front.
struct Exec<'a, A: Actuator> {
    cfg: &'a ExecConfig,
    p: &'a Problem,
    act: A,
    clock: MonotonicClock,
    model: TimeModel,
    alloc: BudgetAllocator,
    stop: &'a AtomicBool,

    grant_pub: bus::Pub<GrantMsg>,
    step_pub: bus::Pub<StepMsg>,
    proposal_sub: bus::Sub<ProposalMsg>,
    gap_sub: bus::Sub<WatchdogMsg>,
    grant_notifier: iceoryx2::port::notifier::Notifier<pace_drivers::ipc::Svc>,
    wake_notifier: iceoryx2::port::notifier::Notifier<pace_drivers::ipc::Svc>,
    grant_buf: Box<GrantMsg>,

    actual: State,
    predicted: State,
    job_state: State,
    ready_state: State,

    records: Vec<StepSlot>,
    handover: Box<LatencyHistogram>,
    outstanding: Option<Outstanding>,
    ready: Option<(ProposalMsg, Grant)>,
    running: Option<Running>,
    pending_reason: Option<GrantReason>,
    pending_cause: Option<(u32, u32, u64)>,
    next_job: u64,
    history_job: u64,
    tries: u32,
    exhausted: u32,
    server_errors_in_row: u32,
    step_think_ns: u64,
    step_rejected: u32,
    last_end: Option<MonoTime>,
    live_v: Option<f64>,
    t0: MonoTime,
    mispredictions: u32,
    invalid: u32,
    server_errors: u32,
    end: Option<End>,
}

/// Opens the execution thread's bus ports and prepares every buffer.
fn prepare<'a, A: Actuator>(
    cfg: &'a ExecConfig,
    act: A,
    stop: &'a AtomicBool,
    bus: &Bus,
) -> Result<Exec<'a, A>, BusError> {
    let p = &*cfg.problem;
    let st = || {
        let mut s = p.initial_state();
        s.reserve(STATE_RESERVE, STATE_RESERVE);
        s
    };
    Ok(Exec {
        cfg,
        p,
        act,
        clock: MonotonicClock,
        model: TimeModel::scaled(cfg.time_scale),
        alloc: BudgetAllocator::new(cfg.method.budget.clone()),
        stop,
        grant_pub: bus.grant_pub()?,
        step_pub: bus.step_pub()?,
        proposal_sub: bus.proposal_sub()?,
        gap_sub: bus.gap_sub()?,
        grant_notifier: bus.grant_notifier()?,
        wake_notifier: bus.wake_notifier()?,
        grant_buf: Box::new(GrantMsg::zeroed()),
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
        pending_cause: None,
        next_job: 1,
        history_job: 0,
        tries: 0,
        exhausted: 0,
        server_errors_in_row: 0,
        step_think_ns: 0,
        step_rejected: 0,
        last_end: None,
        live_v: None,
        t0: MonoTime::ZERO,
        mispredictions: 0,
        invalid: 0,
        server_errors: 0,
        end: None,
    })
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

/// Runs the episode on the calling thread (the execution thread) until it ends.
pub fn run<A: Actuator>(
    cfg: &ExecConfig,
    act: A,
    stop: &AtomicBool,
    bus: &Bus,
    hook: Option<ExecHook>,
) -> Result<ExecOutcome, BusError> {
    let mut ex = prepare(cfg, act, stop, bus)?;
    let mut engine = CycleEngine::new(MonotonicClock, cfg.period)
        .unwrap_or_else(|_| CycleEngine::new(MonotonicClock, Nanos::from_millis(1)).unwrap());
    ex.t0 = ex.clock.now();
    let never = AtomicBool::new(false);
    if let Some(h) = hook {
        h(ExecPhase::Started);
    }
    engine.run(&never, |tick| ex.cycle(tick));
    if let Some(h) = hook {
        h(ExecPhase::Ended {
            published: ex.grant_pub.sent() + ex.step_pub.sent(),
        });
    }
    Ok(ex.finish(engine.stats()))
}

impl<A: Actuator> Exec<'_, A> {
    fn cycle(&mut self, tick: &Tick) -> ControlFlow<()> {
        if self.end.is_none() {
            self.step_cycle(tick.woke);
        }
        // An action ending before the next cycle: wake at its end and hand over then, so
        // the actuator does not idle for the rest of the period.
        let next = tick.deadline + self.cfg.period;
        if self.end.is_none()
            && let Some(r) = &self.running
            && r.expected_end < next
            && r.expected_end > self.clock.now()
        {
            self.clock.sleep_until(r.expected_end);
            self.step_cycle(self.clock.now());
        }
        if self.end.is_some() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }

    fn fatal(&mut self, e: String) {
        if self.end.is_none() {
            self.end = Some(End::Fatal(e));
        }
    }

    fn step_cycle(&mut self, now: MonoTime) {
        if self.stop.load(Ordering::Relaxed) {
            self.end = Some(End::Interrupted);
            return;
        }
        if now.saturating_since(self.t0) > self.cfg.time_limit {
            self.end = Some(End::TimeLimit);
            return;
        }
        let status = match self.act.poll() {
            Ok(s) => s,
            Err(e) => return self.fatal(format!("actuator: {e}")),
        };
        match status {
            ActuatorStatus::Lost { .. } => return self.fatal("actuator lost".into()),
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
        self.dispatch();
        if self.end.is_some() {
            return;
        }
        self.keep_reasoning_busy(now);
    }

    fn action_ended(&mut self, outcome: Outcome, start: MonoTime, end: MonoTime, world: u64) {
        let Some(r) = self.running.take() else { return };
        let ok = outcome.is_success();
        if ok && let Err(e) = self.p.step(&mut self.actual, &r.action) {
            return self.fatal(format!(
                "the world model rejects executed step {}: {e}",
                r.step
            ));
        }
        if world != 0 && world != self.actual.fingerprint() {
            return self.fatal(format!(
                "world fingerprint after step {} is {world:#x}, the model says {:#x}: the robot's world diverged",
                r.step,
                self.actual.fingerprint()
            ));
        }
        let fp = self.actual.fingerprint();
        if let Some(slot) = self.records.get_mut(r.step as usize) {
            slot.msg.kind = bus::STEP_DONE;
            slot.msg.start_ns = start.0;
            slot.msg.end_ns = end.0;
            slot.msg.outcome = match outcome {
                Outcome::Succeeded => 1,
                Outcome::Failed { .. } => 2,
                Outcome::Cancelled => 3,
            };
            slot.msg.world = fp;
            let mut m = slot.msg;
            self.step_pub.send(&mut m);
        }
        self.last_end = Some(end);
        self.alloc.record(ok);
        if self.p.is_goal(&self.actual) {
            self.end = Some(End::Goal);
            return;
        }
        if self.records.len() as u32 >= self.cfg.limit {
            self.end = Some(End::StepLimit);
            return;
        }
        // Speculation check: the thought in flight, or the ready proposal, was about the
        // predicted state.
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

    fn take_proposals(&mut self) {
        while let Some(p) = self.proposal_sub.take() {
            let Some(o) = self.outstanding.take_if(|o| o.job == p.job) else {
                continue; // superseded job
            };
            let think = p.ended_ns.saturating_sub(p.started_ns);
            self.step_think_ns += think;
            if p.live_tokens_per_s > 0.0 {
                self.live_v = Some(p.live_tokens_per_s * self.cfg.time_scale);
            }
            match p.kind {
                bus::PROPOSAL_VALID => {
                    self.server_errors_in_row = 0;
                    self.ready_state.copy_from(&self.job_state);
                    self.ready = Some((p, o.grant));
                }
                bus::PROPOSAL_INVALID => {
                    self.server_errors_in_row = 0;
                    self.invalid += 1;
                    self.step_rejected += 1;
                    self.tries += 1;
                    self.alloc.record(false);
                    self.pending_reason = Some(GrantReason::RetryInvalid);
                    if self.tries >= self.cfg.method.max_tries_per_step {
                        self.exhausted += 1;
                        self.tries = 0;
                        if self.exhausted >= self.cfg.method.max_exhausted {
                            self.end = Some(End::Exhausted);
                            return;
                        }
                    }
                }
                _ => {
                    self.server_errors += 1;
                    self.server_errors_in_row += 1;
                    if self.server_errors_in_row >= self.cfg.max_server_errors {
                        return self.fatal(format!(
                            "server error ({} in a row): {}",
                            self.server_errors_in_row,
                            p.detail.as_str()
                        ));
                    }
                    self.pending_reason = Some(o.reason);
                }
            }
        }
    }

    fn take_watchdog(&mut self) {
        while let Some(w) = self.gap_sub.take() {
            if w.kind != bus::WD_GAP {
                continue;
            }
            match self.records.get_mut(w.step as usize) {
                Some(slot) => {
                    slot.cause = w.cause;
                    slot.watchdog_gap_ns = w.gap_ns;
                }
                None => self.pending_cause = Some((w.step, w.cause, w.gap_ns)),
            }
        }
    }

    fn dispatch(&mut self) {
        if self.running.is_some() || !self.act.status().is_ready() {
            return;
        }
        let Some((prop, grant)) = self.ready.take() else {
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
            Err(e) => return self.fatal(format!("actuator refused step {step}: {e}")),
        };
        if let Err(e) = p.predict_into(&self.actual, &action, &mut self.predicted) {
            return self.fatal(format!("cannot predict step {step}: {e}"));
        }
        let start = acc.start;
        let (gap_ns, handover_ns) = match self.last_end {
            Some(le) => {
                let gap = start.saturating_since(le).0;
                // The proposal was there when the last action ended: pure hand-over.
                let h = if prop.ended_ns <= le.0 {
                    self.clock.now().saturating_since(le).0
                } else {
                    0
                };
                (gap, h)
            }
            None => (0, 0),
        };
        if handover_ns > 0 {
            self.handover.record(Nanos(handover_ns));
        }
        let mut msg = StepMsg::zeroed();
        msg.kind = bus::STEP_STARTED;
        msg.step = step;
        msg.job = prop.job;
        msg.start_ns = start.0;
        msg.expected_end_ns = acc.expected_end.0;
        msg.gap_ns = gap_ns;
        msg.handover_ns = handover_ns;
        msg.tokens = prop.tokens;
        msg.soft = prop.soft;
        msg.hard = prop.hard;
        msg.cut = prop.cut;
        msg.alpha = grant.alpha;
        msg.think_start_ns = prop.started_ns;
        msg.think_end_ns = prop.ended_ns;
        msg.think_ns = self.step_think_ns;
        msg.rejected = self.step_rejected;
        msg.stop = prop.stop;
        msg.action = cmd.text;
        let (cause, wgap) = match self.pending_cause.take() {
            Some((s, c, g)) if s == step => (c, g),
            _ => (0, 0),
        };
        self.records.push(StepSlot {
            msg,
            cause,
            watchdog_gap_ns: wgap,
        });
        self.step_pub.send(&mut msg);
        let nominal_s = cmd.nominal.as_secs_f64() / self.cfg.time_scale;
        self.running = Some(Running {
            step,
            action,
            nominal_s,
            expected_end: acc.expected_end,
        });
        if self.cfg.method.history {
            self.history_job = prop.job;
        }
        self.tries = 0;
        self.exhausted = 0;
        self.step_think_ns = 0;
        self.step_rejected = 0;
        self.pending_reason = None;
    }

    fn keep_reasoning_busy(&mut self, now: MonoTime) {
        if self.outstanding.is_some() || self.ready.is_some() {
            return;
        }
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
        let reason = self.pending_reason.take().unwrap_or(if next_step == 0 {
            GrantReason::First
        } else if m.pipelined() {
            GrantReason::Pipelined
        } else {
            GrantReason::Serial
        });
        let g = match (reason, window) {
            (GrantReason::First, _) => self.alloc.first(self.live_v),
            (_, Some(w)) => self.alloc.next(w, self.live_v),
            (_, None) => match self.records.last() {
                Some(last) => {
                    let exec_s = last.msg.expected_end_ns.saturating_sub(last.msg.start_ns) as f64
                        / 1e9
                        / self.cfg.time_scale;
                    self.alloc.next(exec_s, self.live_v)
                }
                None => self.alloc.first(self.live_v),
            },
        };
        let cut_at = if window.is_some() && m.control.hard() && m.thinking {
            let margin = Nanos::from_secs_f64(g.answer_margin_s * self.cfg.time_scale);
            // At least b_min tokens of thought, even when the window is already short.
            let min_think = Nanos::from_secs_f64(
                f64::from(m.budget.b_min) / g.v.max(1e-9) * self.cfg.time_scale,
            );
            let planned = MonoTime(action_end.0.saturating_sub(margin.0));
            if planned < now + min_think {
                now + min_think
            } else {
                planned
            }
        } else {
            MonoTime::ZERO
        };
        let (state_src, job) = (window.is_some(), self.next_job);
        if state_src {
            self.job_state.copy_from(&self.predicted);
        } else {
            self.job_state.copy_from(&self.actual);
        }
        let gm = &mut *self.grant_buf;
        gm.reason = reason as u32;
        gm.job = job;
        gm.step = next_step;
        gm.soft = g.soft;
        gm.hard = g.hard;
        gm.tries = self.tries;
        gm.alpha = g.alpha;
        gm.v = g.v;
        gm.answer_margin_s = g.answer_margin_s;
        gm.cut_at_ns = cut_at.0;
        gm.action_end_ns = action_end.0;
        gm.issued_ns = now.0;
        gm.history_job = self.history_job;
        match self.job_state.encode(&mut gm.state) {
            Ok(n) => gm.state_len = n as u32,
            Err(e) => return self.fatal(format!("state does not fit the grant message: {e}")),
        }
        self.grant_pub.send(gm);
        let _ = self.grant_notifier.notify();
        let _ = self.wake_notifier.notify();
        self.outstanding = Some(Outstanding {
            job,
            grant: g,
            reason,
        });
        self.next_job += 1;
    }

    fn finish(mut self, cycle: CycleStats) -> ExecOutcome {
        let end = self.end.take().unwrap_or(End::Interrupted);
        // Leave the robot idle and safe: nothing runs after the episode.
        if let Some(r) = self.running.take() {
            let _ = self.act.cancel(r.step);
            let _ = self.act.poll();
        }
        let now = self.clock.now();
        let mut msg = StepMsg::zeroed();
        msg.kind = bus::EPISODE_END;
        msg.step = self.records.len() as u32;
        msg.outcome = end.code();
        msg.end_ns = now.0;
        msg.world = self.actual.fingerprint();
        if let End::Fatal(e) = &end {
            msg.action = bus::text(e);
        }
        self.step_pub.send(&mut msg);
        // Stop the reasoning thread (and, through the watchdog, any thought in flight).
        let gm = &mut *self.grant_buf;
        gm.reason = GrantReason::Stop as u32;
        gm.job = self.next_job;
        gm.issued_ns = now.0;
        gm.state_len = 0;
        self.grant_pub.send(gm);
        let _ = self.grant_notifier.notify();
        let _ = self.wake_notifier.notify();
        ExecOutcome {
            success: self.p.is_goal(&self.actual),
            last_end: self.last_end.unwrap_or(now),
            records: self.records,
            end,
            t0: self.t0,
            cycle,
            handover: self.handover,
            mispredictions: self.mispredictions,
            invalid: self.invalid,
            server_errors: self.server_errors,
            publish_failures: self.grant_pub.failed + self.step_pub.failed,
        }
    }
}
