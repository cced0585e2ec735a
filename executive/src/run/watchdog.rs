//! The watchdog: knows every step's deadline from the grants, cuts the running thought
//! at `cut_at` (the running action's end minus the answer margin), cuts superseded
//! thoughts, and records a gap miss whenever a step's proposal became ready after the
//! action before it had ended, with its cause.
//!
//! Cause, in this order: `misprediction` (the step was re-thought after the speculation
//! check failed), `invalid_action` (a proposal of the step was rejected), `server_error`,
//! `server_stall` (a wait between thinking tokens over the stall limit), `cut_latency` (deadline to stream
//! closed over the limit), else `overrun` (the thought and its answer did not fit the
//! window).

use std::collections::VecDeque;
use std::time::Duration;

use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos};
use pace_llm_bridge::Cutter;

use super::bus::{self, Bus, BusError, GapCause, GrantReason, WatchdogMsg};

/// The last stretch before a cut is slept with `clock_nanosleep` on the absolute deadline,
/// not in the listener: its timeout has the kernel's tick granularity (4 ms at HZ=250)
/// and overshot by 5-9 ms here.
const PRECISE_WAIT: Duration = Duration::from_millis(12);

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
}

struct JobWatch {
    job: u64,
    step: u32,
    cut_at: MonoTime,
    cut_called: Option<MonoTime>,
    answered: bool,
}

struct StepWatch {
    step: u32,
    action_end: MonoTime,
    misprediction: bool,
    invalid: bool,
    error: bool,
}

/// Jobs and steps remembered: a proposal may arrive after the grants of later jobs
/// (the execution thread grants the next job in the cycle that takes the proposal).
const KEPT: usize = 8;

fn keep<T>(q: &mut VecDeque<T>, v: T) {
    if q.len() == KEPT {
        q.pop_front();
    }
    q.push_back(v);
}

/// Runs until a stop grant; `ready` is told once the watchdog's ports exist (so nothing
/// published after that is missed) or why they could not be created.
pub fn run(
    cfg: WatchdogConfig,
    bus: &Bus,
    cutter: Cutter,
    ready: crossbeam_channel::Sender<Result<(), String>>,
) -> Result<WatchdogStats, BusError> {
    let ports = (|| {
        Ok::<_, BusError>((
            bus.grant_sub()?,
            bus.proposal_sub()?,
            bus.progress_sub()?,
            bus.gap_pub()?,
            bus.wake_listener()?,
        ))
    })();
    let _ = ready.send(ports.as_ref().map(|_| ()).map_err(|e| e.to_string()));
    let (mut grants, mut proposals, mut progress, mut out, wake) = ports?;
    let clock = MonotonicClock;
    let mut stats = WatchdogStats {
        deadline_cuts: 0,
        superseded_cuts: 0,
        gap_misses: 0,
        cut_lateness: Box::new(LatencyHistogram::new()),
        cut_total: Box::new(LatencyHistogram::new()),
    };
    let mut jobs: VecDeque<JobWatch> = VecDeque::with_capacity(KEPT);
    let mut steps: VecDeque<StepWatch> = VecDeque::with_capacity(KEPT);
    let mut running_job = 0u64;
    let mut msg = WatchdogMsg {
        version: bus::BUS_VERSION,
        kind: 0,
        seq: 0,
        job: 0,
        step: 0,
        cause: 0,
        deadline_ns: 0,
        at_ns: 0,
        gap_ns: 0,
    };
    let mut stop = false;
    while !stop {
        while let Some(p) = progress.take() {
            running_job = p.job;
        }
        while let Some(g) = grants.take() {
            let reason = g.grant_reason();
            // A newer grant supersedes the thought in flight.
            if let Some(j) = jobs.back()
                && j.job != g.job
                && !j.answered
                && running_job == j.job
                && cutter.cut()
            {
                stats.superseded_cuts += 1;
                let now = clock.now();
                msg.kind = bus::WD_CUT;
                msg.job = j.job;
                msg.step = j.step;
                msg.cause = if reason == Some(GrantReason::Stop) {
                    3
                } else {
                    2
                };
                msg.deadline_ns = now.0;
                msg.at_ns = now.0;
                msg.gap_ns = 0;
                out.send(&mut msg);
            }
            if reason == Some(GrantReason::Stop) {
                stop = true;
                continue;
            }
            keep(
                &mut jobs,
                JobWatch {
                    job: g.job,
                    step: g.step,
                    cut_at: MonoTime(g.cut_at_ns),
                    cut_called: None,
                    answered: false,
                },
            );
            match steps.iter_mut().find(|s| s.step == g.step) {
                Some(s) => {
                    if s.action_end == MonoTime::ZERO {
                        s.action_end = MonoTime(g.action_end_ns);
                    }
                    match reason {
                        Some(GrantReason::Misprediction) => s.misprediction = true,
                        Some(GrantReason::RetryInvalid) => s.invalid = true,
                        _ => {}
                    }
                }
                None => keep(
                    &mut steps,
                    StepWatch {
                        step: g.step,
                        action_end: MonoTime(g.action_end_ns),
                        misprediction: reason == Some(GrantReason::Misprediction),
                        invalid: reason == Some(GrantReason::RetryInvalid),
                        error: false,
                    },
                ),
            }
        }
        while let Some(p) = proposals.take() {
            let Some(j) = jobs.iter_mut().find(|j| j.job == p.job && !j.answered) else {
                continue;
            };
            j.answered = true;
            if let Some(c) = j.cut_called {
                stats
                    .cut_total
                    .record(Nanos(c.saturating_since(j.cut_at).0 + p.cut_latency_ns));
            }
            let Some(s) = steps.iter_mut().find(|s| s.step == p.step) else {
                continue;
            };
            match p.kind {
                bus::PROPOSAL_INVALID => s.invalid = true,
                bus::PROPOSAL_VALID => {
                    if s.action_end != MonoTime::ZERO && p.ended_ns > s.action_end.0 {
                        let late_cut = j.cut_called.map(|c| {
                            c.saturating_since(j.cut_at).0 + p.cut_latency_ns
                                > cfg.cut_latency_limit.0
                        });
                        let cause = if s.misprediction {
                            GapCause::Misprediction
                        } else if s.invalid {
                            GapCause::InvalidAction
                        } else if s.error {
                            GapCause::ServerError
                        } else if p.max_token_wait_ns > cfg.stall_limit.0 {
                            GapCause::ServerStall
                        } else if late_cut == Some(true) {
                            GapCause::CutLatency
                        } else {
                            GapCause::Overrun
                        };
                        stats.gap_misses += 1;
                        msg.kind = bus::WD_GAP;
                        msg.job = p.job;
                        msg.step = p.step;
                        msg.cause = cause as u32;
                        msg.deadline_ns = s.action_end.0;
                        msg.at_ns = p.ended_ns;
                        msg.gap_ns = p.ended_ns - s.action_end.0;
                        out.send(&mut msg);
                    }
                }
                _ => s.error = true,
            }
        }
        // The deadline cut of the newest job, once its thought is the one streaming.
        let now = clock.now();
        let mut wait = Duration::from_millis(20);
        if let Some(j) = jobs.back_mut()
            && !j.answered
            && j.cut_at != MonoTime::ZERO
            && j.cut_called.is_none()
        {
            if now >= j.cut_at {
                if running_job == j.job && cutter.cut() {
                    j.cut_called = Some(now);
                    stats.deadline_cuts += 1;
                    stats.cut_lateness.record(now.saturating_since(j.cut_at));
                    msg.kind = bus::WD_CUT;
                    msg.job = j.job;
                    msg.step = j.step;
                    msg.cause = 1;
                    msg.deadline_ns = j.cut_at.0;
                    msg.at_ns = now.0;
                    msg.gap_ns = 0;
                    out.send(&mut msg);
                } else {
                    // Not streaming yet (or between its phases): look again shortly.
                    wait = Duration::from_micros(200);
                }
            } else {
                let left = Duration::from_nanos(j.cut_at.0 - now.0);
                if left <= PRECISE_WAIT {
                    // The listener's timeout is coarse: sleep to the deadline itself.
                    clock.sleep_until(j.cut_at);
                    continue;
                }
                wait = wait.min(left - PRECISE_WAIT);
            }
        }
        if !stop {
            // Never a zero timeout (a socket timeout of 0 means "wait forever").
            let _ = wake.timed_wait(|_| {}, wait.max(Duration::from_micros(100)));
        }
    }
    Ok(stats)
}
