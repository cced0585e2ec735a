//! The watchdog: knows every step's deadline from the plans, cuts the running thought at
//! `cut_at` (the running action's end minus the answer margin), cuts superseded
//! thoughts, and records a gap miss whenever a step's proposal became ready after the
//! action before it had ended, with its cause.
//!
//! Cause, in this order: `misprediction` (the step was re-thought after the speculation
//! check failed), `invalid_action` (a proposal of the step was rejected), `server_error`,
//! `server_stall` (a wait between thinking tokens over the stall limit), `cut_latency`
//! (deadline to stream closed over the limit), else `overrun` (the thought and its
//! answer did not fit the window).
//!
//! The deciding part is [`WatchdogCore`], a state machine fed with plans, proposals and
//! the time, that cuts through a [`CutPort`] and reports [`WatchdogEvent`]s; [`run`] is
//! its real-time shell on the bus.

use std::collections::VecDeque;
use std::time::Duration;

use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::time::{Clock, MonoTime, Nanos};
use pace_llm_bridge::Cutter;

use super::bus::{Bus, BusError};
use crate::events::{
    Cut, CutCause, Gap, GapCause, GrantReason, JobId, Proposal, ProposalKind, ThinkPlan,
    WatchdogEvent,
};

/// The last stretch before a cut is slept with `clock_nanosleep` on the absolute deadline,
/// not in the listener: its timeout has the kernel's tick granularity (4 ms at HZ=250)
/// and overshot by 5-9 ms here.
const PRECISE_WAIT: Duration = Duration::from_millis(12);
/// A due cut whose thought is not streaming yet is tried again this often.
pub const CUT_RETRY: Nanos = Nanos::from_micros(200);
/// A superseded thought that has not started streaming is tried this long (wall): the
/// reasoning thread may have taken its grant just before the newer one arrived.
pub const SUPERSEDED_RETRY_WINDOW: Nanos = Nanos::from_millis(100);
/// The longest the shell sleeps with nothing due.
const IDLE_WAIT: Duration = Duration::from_millis(20);

/// The watchdog's limits (wall time).
#[derive(Debug, Clone, Copy)]
pub struct WatchdogConfig {
    /// A token wait longer than this is a server stall.
    pub stall_limit: Nanos,
    /// Deadline to stream closed longer than this is a late cut.
    pub cut_latency_limit: Nanos,
}

/// What the watchdog measured.
#[derive(Debug, Clone)]
pub struct WatchdogStats {
    /// Deadline cuts.
    pub deadline_cuts: u64,
    /// Cuts of superseded thoughts.
    pub superseded_cuts: u64,
    /// Gap misses recorded.
    pub gap_misses: u64,
    /// Deadline to `cut()` called.
    pub cut_lateness: Box<LatencyHistogram>,
    /// Deadline to stream closed (lateness plus the bridge's cut latency).
    pub cut_total: Box<LatencyHistogram>,
    /// Plans and proposals that did not decode.
    pub decode_errors: u64,
}

/// Where the watchdog's cuts go: the bridge's [`Cutter`] in real time.
pub trait CutPort {
    /// Cuts `job`'s thought if it is the one streaming; `false` if it is not (not started,
    /// over, or already cut).
    fn cut(&mut self, job: JobId) -> bool;
}

impl CutPort for Cutter {
    fn cut(&mut self, job: JobId) -> bool {
        self.cut_tagged(job.0)
    }
}

#[derive(Debug)]
struct JobWatch {
    job: JobId,
    step: u32,
    cut_at: Option<MonoTime>,
    cut_called: Option<MonoTime>,
    /// Superseded at this instant, not cut yet.
    superseded: Option<(MonoTime, CutCause)>,
    answered: bool,
}

#[derive(Debug)]
struct StepWatch {
    step: u32,
    action_end: Option<MonoTime>,
    misprediction: bool,
    invalid: bool,
    error: bool,
}

/// Jobs and steps remembered: a proposal may arrive after the plans of later jobs
/// (the execution thread plans the next job in the cycle that takes the proposal).
const KEPT: usize = 8;

fn keep<T>(q: &mut VecDeque<T>, v: T) {
    if q.len() == KEPT {
        q.pop_front();
    }
    q.push_back(v);
}

/// The watchdog's decisions, fed by [`WatchdogCore::on_plan`],
/// [`WatchdogCore::on_proposal`] and [`WatchdogCore::on_time`].
#[derive(Debug)]
pub struct WatchdogCore {
    cfg: WatchdogConfig,
    jobs: VecDeque<JobWatch>,
    steps: VecDeque<StepWatch>,
    stats: WatchdogStats,
    stopped: bool,
}

impl WatchdogCore {
    /// A watchdog with nothing to watch yet.
    pub fn new(cfg: WatchdogConfig) -> Self {
        WatchdogCore {
            cfg,
            jobs: VecDeque::with_capacity(KEPT),
            steps: VecDeque::with_capacity(KEPT),
            stats: WatchdogStats {
                deadline_cuts: 0,
                superseded_cuts: 0,
                gap_misses: 0,
                cut_lateness: Box::new(LatencyHistogram::new()),
                cut_total: Box::new(LatencyHistogram::new()),
                decode_errors: 0,
            },
            stopped: false,
        }
    }

    /// Whether a stop plan arrived.
    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// The counters so far.
    pub fn stats(&self) -> &WatchdogStats {
        &self.stats
    }

    /// Ends the core, returning its counters.
    pub fn into_stats(self) -> WatchdogStats {
        self.stats
    }

    /// A new plan: it supersedes the unanswered thought before it (cut now if it streams,
    /// else retried for [`SUPERSEDED_RETRY_WINDOW`]); a stop plan stops the watchdog.
    pub fn on_plan(
        &mut self,
        plan: &ThinkPlan,
        now: MonoTime,
        cutter: &mut dyn CutPort,
        out: &mut dyn FnMut(WatchdogEvent),
    ) {
        let cause = if plan.reason == GrantReason::Stop {
            CutCause::Stop
        } else {
            CutCause::Superseded
        };
        if let Some(j) = self.jobs.back_mut()
            && j.job != plan.job
            && !j.answered
            && j.cut_called.is_none()
        {
            j.superseded = Some((now, cause));
        }
        self.retry_superseded(now, cutter, out);
        if plan.reason == GrantReason::Stop {
            self.stopped = true;
            return;
        }
        keep(
            &mut self.jobs,
            JobWatch {
                job: plan.job,
                step: plan.step,
                cut_at: plan.cut_at,
                cut_called: None,
                superseded: None,
                answered: false,
            },
        );
        match self.steps.iter_mut().find(|s| s.step == plan.step) {
            Some(s) => {
                if s.action_end.is_none() {
                    s.action_end = plan.action_end;
                }
                match plan.reason {
                    GrantReason::Misprediction => s.misprediction = true,
                    GrantReason::RetryInvalid => s.invalid = true,
                    _ => {}
                }
            }
            None => keep(
                &mut self.steps,
                StepWatch {
                    step: plan.step,
                    action_end: plan.action_end,
                    misprediction: plan.reason == GrantReason::Misprediction,
                    invalid: plan.reason == GrantReason::RetryInvalid,
                    error: false,
                },
            ),
        }
    }

    /// A proposal: the job is answered; a valid one that was ready after its step's
    /// deadline is a gap miss.
    pub fn on_proposal(&mut self, p: &Proposal, out: &mut dyn FnMut(WatchdogEvent)) {
        let Some(j) = self.jobs.iter_mut().find(|j| j.job == p.job && !j.answered) else {
            return;
        };
        j.answered = true;
        j.superseded = None;
        let cut_total = j
            .cut_called
            .zip(j.cut_at)
            .map(|(c, at)| Nanos(c.saturating_since(at).0 + p.cut_latency.0));
        if let Some(t) = cut_total {
            self.stats.cut_total.record(t);
        }
        let Some(s) = self.steps.iter_mut().find(|s| s.step == p.step) else {
            return;
        };
        match p.kind {
            ProposalKind::Invalid => s.invalid = true,
            ProposalKind::ServerError => s.error = true,
            // Open loop: the episode ends; no step follows to have a gap.
            ProposalKind::PlanInvalid | ProposalKind::PlanExhausted => {}
            ProposalKind::Valid => {
                let Some(deadline) = s.action_end.filter(|d| p.ended > *d) else {
                    return;
                };
                let cause = if s.misprediction {
                    GapCause::Misprediction
                } else if s.invalid {
                    GapCause::InvalidAction
                } else if s.error {
                    GapCause::ServerError
                } else if p.max_token_wait > self.cfg.stall_limit {
                    GapCause::ServerStall
                } else if p.first_token_wait > self.cfg.stall_limit {
                    GapCause::Prefill
                } else if cut_total.is_some_and(|t| t > self.cfg.cut_latency_limit) {
                    GapCause::CutLatency
                } else {
                    GapCause::Overrun
                };
                self.stats.gap_misses += 1;
                out(WatchdogEvent::Gap(Gap {
                    job: p.job,
                    step: p.step,
                    cause,
                    deadline,
                    ready: p.ended,
                }));
            }
        }
    }

    /// The time passed: cuts the newest thought at its deadline and retries pending
    /// superseded cuts. Returns when it wants to be called next (`None`: only on input).
    pub fn on_time(
        &mut self,
        now: MonoTime,
        cutter: &mut dyn CutPort,
        out: &mut dyn FnMut(WatchdogEvent),
    ) -> Option<MonoTime> {
        let mut next = self.retry_superseded(now, cutter, out);
        if let Some(j) = self.jobs.back_mut()
            && !j.answered
            && j.cut_called.is_none()
            && j.superseded.is_none()
            && let Some(cut_at) = j.cut_at
        {
            if now < cut_at {
                next = earliest(next, cut_at);
            } else if cutter.cut(j.job) {
                j.cut_called = Some(now);
                self.stats.deadline_cuts += 1;
                self.stats.cut_lateness.record(now.saturating_since(cut_at));
                out(WatchdogEvent::Cut(Cut {
                    job: j.job,
                    step: j.step,
                    cause: CutCause::Deadline,
                    deadline: cut_at,
                    at: now,
                }));
            } else {
                // Not streaming yet (or between its phases): look again shortly.
                next = earliest(next, now + CUT_RETRY);
            }
        }
        next
    }

    fn retry_superseded(
        &mut self,
        now: MonoTime,
        cutter: &mut dyn CutPort,
        out: &mut dyn FnMut(WatchdogEvent),
    ) -> Option<MonoTime> {
        let mut next = None;
        for j in self.jobs.iter_mut() {
            let Some((since, cause)) = j.superseded else {
                continue;
            };
            if cutter.cut(j.job) {
                j.superseded = None;
                j.cut_called = Some(now);
                self.stats.superseded_cuts += 1;
                out(WatchdogEvent::Cut(Cut {
                    job: j.job,
                    step: j.step,
                    cause,
                    deadline: now,
                    at: now,
                }));
            } else if now.saturating_since(since) >= SUPERSEDED_RETRY_WINDOW {
                j.superseded = None; // never streamed: the reasoner skipped it
            } else {
                next = earliest(next, now + CUT_RETRY);
            }
        }
        next
    }
}

fn earliest(a: Option<MonoTime>, b: MonoTime) -> Option<MonoTime> {
    Some(a.map_or(b, |a| a.min(b)))
}

/// Runs the watchdog on the bus until a stop plan; `ready` is told once its ports exist
/// (so nothing published after that is missed) or why they could not be created.
pub fn run<C: Clock>(
    cfg: WatchdogConfig,
    clock: C,
    bus: &Bus,
    mut cutter: Cutter,
    ready: impl FnOnce(Result<(), BusError>),
) -> Result<WatchdogStats, BusError> {
    let ports = (|| {
        Ok::<_, BusError>((
            bus.grant_sub()?,
            bus.proposal_sub()?,
            bus.gap_pub()?,
            bus.wake_listener()?,
        ))
    })();
    ready(ports.as_ref().map(|_| ()).map_err(Clone::clone));
    let (mut plans, mut proposals, mut out, wake) = ports?;
    let mut core = WatchdogCore::new(cfg);
    let mut publish = |e: WatchdogEvent| {
        out.publish(&e);
    };
    while !core.stopped() {
        while let Some(plan) = plans.take() {
            core.on_plan(&plan, clock.now(), &mut cutter, &mut publish);
        }
        while let Some(p) = proposals.take() {
            core.on_proposal(&p, &mut publish);
        }
        if core.stopped() {
            break;
        }
        let now = clock.now();
        let wait = match core.on_time(now, &mut cutter, &mut publish) {
            Some(at) if at <= now => continue,
            Some(at) => {
                let left = Duration::from_nanos(at.0 - now.0);
                if left <= PRECISE_WAIT {
                    // The listener's timeout is coarse: sleep to the deadline itself.
                    clock.sleep_until(at);
                    continue;
                }
                IDLE_WAIT.min(left - PRECISE_WAIT)
            }
            None => IDLE_WAIT,
        };
        // Never a zero timeout (a socket timeout of 0 means "wait forever").
        let _ = wake.timed_wait(|_| {}, wait.max(Duration::from_micros(100)));
    }
    let mut stats = core.into_stats();
    stats.decode_errors = plans.decode_errors + proposals.decode_errors;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::ThoughtEnd;
    use pace_drivers::time::MockClock;

    /// A cutter whose streaming job the test sets.
    #[derive(Default)]
    struct FakeCutter {
        streaming: Option<JobId>,
        cuts: Vec<JobId>,
    }

    impl CutPort for FakeCutter {
        fn cut(&mut self, job: JobId) -> bool {
            if self.streaming == Some(job) {
                self.streaming = None;
                self.cuts.push(job);
                true
            } else {
                false
            }
        }
    }

    fn cfg() -> WatchdogConfig {
        WatchdogConfig {
            stall_limit: Nanos::from_millis(250),
            cut_latency_limit: Nanos::from_millis(1),
        }
    }

    fn plan(
        job: u64,
        step: u32,
        reason: GrantReason,
        cut_at: Option<u64>,
        end: Option<u64>,
    ) -> ThinkPlan {
        ThinkPlan {
            job: JobId(job),
            step,
            reason,
            soft: 100,
            hard_cap: 120,
            tier: None,
            think: true,
            cut_at: cut_at.map(|ms| MonoTime(ms * 1_000_000)),
            action_end: end.map(|ms| MonoTime(ms * 1_000_000)),
            alpha: 1.0,
            v: 150.0,
            answer_margin_s: 0.4,
            overhead_s: 0.2,
            tries: 0,
            history_job: None,
            issued: MonoTime::ZERO,
        }
    }

    fn proposal(p: &ThinkPlan, kind: ProposalKind, ended_ms: u64) -> Proposal {
        let mut x = Proposal::for_plan(p, kind, MonoTime(1));
        x.ended = MonoTime(ended_ms * 1_000_000);
        x.end = ThoughtEnd::Natural;
        x
    }

    fn ms(t: u64) -> MonoTime {
        MonoTime(t * 1_000_000)
    }

    #[test]
    fn cuts_at_the_deadline_once_the_thought_streams() {
        let (clock, h) = MockClock::new(ms(100));
        let mut core = WatchdogCore::new(cfg());
        let mut cutter = FakeCutter::default();
        let mut events = Vec::new();
        let p = plan(1, 1, GrantReason::Pipelined, Some(3_000), Some(3_400));
        core.on_plan(&p, clock.now(), &mut cutter, &mut |e| events.push(e));
        // Before the deadline: nothing, and it asks to be woken at the deadline.
        let next = core.on_time(clock.now(), &mut cutter, &mut |e| events.push(e));
        assert_eq!(next, Some(ms(3_000)));
        // At the deadline, not streaming yet: retried shortly, no cut.
        h.set(ms(3_000));
        let next = core.on_time(clock.now(), &mut cutter, &mut |e| events.push(e));
        assert_eq!(next, Some(ms(3_000) + CUT_RETRY));
        assert!(events.is_empty());
        // Streaming 0.2 ms later: cut, 200 us late.
        cutter.streaming = Some(JobId(1));
        h.advance(CUT_RETRY);
        assert_eq!(
            core.on_time(clock.now(), &mut cutter, &mut |e| events.push(e)),
            None
        );
        assert_eq!(cutter.cuts, vec![JobId(1)]);
        assert_eq!(
            events,
            vec![WatchdogEvent::Cut(Cut {
                job: JobId(1),
                step: 1,
                cause: CutCause::Deadline,
                deadline: ms(3_000),
                at: ms(3_000) + CUT_RETRY,
            })]
        );
        assert_eq!(core.stats().deadline_cuts, 1);
        assert_eq!(core.stats().cut_lateness.summary().max, CUT_RETRY);
        // Answered before the action's end: no gap.
        core.on_proposal(&proposal(&p, ProposalKind::Valid, 3_300), &mut |e| {
            events.push(e)
        });
        assert_eq!(events.len(), 1);
    }

    #[test]
    fn a_newer_plan_cuts_the_superseded_thought_and_never_the_next() {
        let (clock, h) = MockClock::new(ms(0));
        let mut core = WatchdogCore::new(cfg());
        let mut cutter = FakeCutter::default();
        let mut events = Vec::new();
        core.on_plan(
            &plan(1, 1, GrantReason::Pipelined, Some(900), Some(1_000)),
            clock.now(),
            &mut cutter,
            &mut |e| events.push(e),
        );
        // Job 1 has not started streaming when job 2 replaces it.
        h.set(ms(10));
        core.on_plan(
            &plan(2, 1, GrantReason::Misprediction, None, Some(1_000)),
            clock.now(),
            &mut cutter,
            &mut |e| events.push(e),
        );
        assert!(cutter.cuts.is_empty());
        // Job 1 starts streaming after all: the retry cuts it.
        cutter.streaming = Some(JobId(1));
        h.advance(CUT_RETRY);
        core.on_time(clock.now(), &mut cutter, &mut |e| events.push(e));
        assert_eq!(cutter.cuts, vec![JobId(1)]);
        assert!(matches!(
            events[0],
            WatchdogEvent::Cut(Cut {
                job: JobId(1),
                cause: CutCause::Superseded,
                ..
            })
        ));
        // Job 2 streams; the superseded job's deadline (900 ms) does not cut it.
        cutter.streaming = Some(JobId(2));
        h.set(ms(950));
        assert_eq!(
            core.on_time(clock.now(), &mut cutter, &mut |e| events.push(e)),
            None
        );
        assert_eq!(cutter.cuts.len(), 1);
        // Its proposal is late: a misprediction gap.
        core.on_proposal(
            &proposal(
                &plan(2, 1, GrantReason::Misprediction, None, Some(1_000)),
                ProposalKind::Valid,
                1_250,
            ),
            &mut |e| events.push(e),
        );
        assert!(matches!(
            events[1],
            WatchdogEvent::Gap(Gap {
                cause: GapCause::Misprediction,
                step: 1,
                ..
            })
        ));
        assert_eq!(core.stats().superseded_cuts, 1);
    }

    #[test]
    fn a_superseded_thought_that_never_streams_is_given_up() {
        let (clock, h) = MockClock::new(ms(0));
        let mut core = WatchdogCore::new(cfg());
        let mut cutter = FakeCutter::default();
        let mut sink = |_e: WatchdogEvent| {};
        core.on_plan(
            &plan(1, 0, GrantReason::First, None, None),
            clock.now(),
            &mut cutter,
            &mut sink,
        );
        core.on_plan(
            &plan(2, 0, GrantReason::RetryInvalid, None, None),
            clock.now(),
            &mut cutter,
            &mut sink,
        );
        assert_eq!(
            core.on_time(clock.now(), &mut cutter, &mut sink),
            Some(ms(0) + CUT_RETRY)
        );
        h.advance(SUPERSEDED_RETRY_WINDOW);
        assert_eq!(core.on_time(clock.now(), &mut cutter, &mut sink), None);
    }

    #[test]
    fn gap_causes_in_order() {
        let mut events = Vec::new();
        let mut cutter = FakeCutter::default();
        let now = ms(0);
        // invalid_action: a rejected proposal of the step, then a late valid one.
        let mut core = WatchdogCore::new(cfg());
        let a = plan(1, 2, GrantReason::Pipelined, None, Some(1_000));
        core.on_plan(&a, now, &mut cutter, &mut |e| events.push(e));
        core.on_proposal(&proposal(&a, ProposalKind::Invalid, 500), &mut |e| {
            events.push(e)
        });
        let b = plan(2, 2, GrantReason::RetryInvalid, None, Some(1_000));
        core.on_plan(&b, now, &mut cutter, &mut |e| events.push(e));
        core.on_proposal(&proposal(&b, ProposalKind::Valid, 1_500), &mut |e| {
            events.push(e)
        });
        // server_stall: a long token wait.
        let c = plan(3, 3, GrantReason::Pipelined, None, Some(2_000));
        core.on_plan(&c, now, &mut cutter, &mut |e| events.push(e));
        let mut pc = proposal(&c, ProposalKind::Valid, 2_100);
        pc.max_token_wait = Nanos::from_millis(400);
        core.on_proposal(&pc, &mut |e| events.push(e));
        // overrun: nothing else explains it.
        let d = plan(4, 4, GrantReason::Pipelined, None, Some(3_000));
        core.on_plan(&d, now, &mut cutter, &mut |e| events.push(e));
        core.on_proposal(&proposal(&d, ProposalKind::Valid, 3_001), &mut |e| {
            events.push(e)
        });
        // server_error: an error, then a late answer.
        let e1 = plan(5, 5, GrantReason::Pipelined, None, Some(4_000));
        core.on_plan(&e1, now, &mut cutter, &mut |e| events.push(e));
        core.on_proposal(&proposal(&e1, ProposalKind::ServerError, 3_500), &mut |e| {
            events.push(e)
        });
        let e2 = plan(6, 5, GrantReason::Pipelined, None, Some(4_000));
        core.on_plan(&e2, now, &mut cutter, &mut |e| events.push(e));
        core.on_proposal(&proposal(&e2, ProposalKind::Valid, 4_200), &mut |e| {
            events.push(e)
        });
        // prefill: a long wait for the first token, none between tokens.
        let g1 = plan(8, 7, GrantReason::Pipelined, None, Some(5_000));
        core.on_plan(&g1, now, &mut cutter, &mut |e| events.push(e));
        let mut pg = proposal(&g1, ProposalKind::Valid, 5_300);
        pg.first_token_wait = Nanos::from_millis(4_000);
        core.on_proposal(&pg, &mut |e| events.push(e));
        // A long first-token wait and a stall: the stall is named.
        let h1 = plan(9, 8, GrantReason::Pipelined, None, Some(6_000));
        core.on_plan(&h1, now, &mut cutter, &mut |e| events.push(e));
        let mut ph = proposal(&h1, ProposalKind::Valid, 6_300);
        ph.first_token_wait = Nanos::from_millis(4_000);
        ph.max_token_wait = Nanos::from_millis(400);
        core.on_proposal(&ph, &mut |e| events.push(e));
        // No window (first step): never a gap.
        let f = plan(7, 6, GrantReason::Serial, None, None);
        core.on_plan(&f, now, &mut cutter, &mut |e| events.push(e));
        core.on_proposal(&proposal(&f, ProposalKind::Valid, 9_000), &mut |e| {
            events.push(e)
        });
        let causes: Vec<(u32, GapCause)> = events
            .iter()
            .filter_map(|e| match e {
                WatchdogEvent::Gap(g) => Some((g.step, g.cause)),
                WatchdogEvent::Cut(_) => None,
            })
            .collect();
        assert_eq!(
            causes,
            vec![
                (2, GapCause::InvalidAction),
                (3, GapCause::ServerStall),
                (4, GapCause::Overrun),
                (5, GapCause::ServerError),
                (7, GapCause::Prefill),
                (8, GapCause::ServerStall),
            ]
        );
        assert_eq!(core.stats().gap_misses, 6);
        // The gap is ready minus deadline.
        let WatchdogEvent::Gap(g) = events[0] else {
            unreachable!()
        };
        assert_eq!(g.gap(), Nanos::from_millis(500));
    }

    #[test]
    fn a_late_cut_is_a_cut_latency_gap_and_stop_cuts_the_running_thought() {
        let mut events = Vec::new();
        let mut cutter = FakeCutter::default();
        let mut core = WatchdogCore::new(cfg());
        let p = plan(1, 1, GrantReason::Pipelined, Some(1_000), Some(1_400));
        core.on_plan(&p, ms(0), &mut cutter, &mut |e| events.push(e));
        cutter.streaming = Some(JobId(1));
        core.on_time(ms(1_000), &mut cutter, &mut |e| events.push(e));
        let mut late = proposal(&p, ProposalKind::Valid, 1_500);
        late.cut_latency = Nanos::from_millis(5);
        late.end = ThoughtEnd::DeadlineCut;
        core.on_proposal(&late, &mut |e| events.push(e));
        assert!(matches!(
            events[1],
            WatchdogEvent::Gap(Gap {
                cause: GapCause::CutLatency,
                ..
            })
        ));
        assert_eq!(core.stats().cut_total.summary().max, Nanos::from_millis(5));
        // The next thought streams when the episode ends: the stop plan cuts it.
        let q = plan(2, 2, GrantReason::Pipelined, Some(5_000), Some(5_400));
        core.on_plan(&q, ms(1_500), &mut cutter, &mut |e| events.push(e));
        cutter.streaming = Some(JobId(2));
        core.on_plan(
            &plan(3, 2, GrantReason::Stop, None, None),
            ms(1_600),
            &mut cutter,
            &mut |e| events.push(e),
        );
        assert!(core.stopped());
        assert!(matches!(
            events[2],
            WatchdogEvent::Cut(Cut {
                job: JobId(2),
                cause: CutCause::Stop,
                ..
            })
        ));
    }
}
