//! One serializer for what the trace and the summary say about a step: both turn a
//! [`StepEvent`] into a [`StepRecord`] here, with the same times and the same gap rule.

use iceoryx2_bb_container::string::String as _;
use pace_drivers::time::{MonoTime, Nanos, TimeScale};
use serde::Serialize;

use crate::events::{GapCause, JobId, StepEvent, StepOutcome, ThoughtEnd};

/// Idle time below this (nominal s) is hand-over latency, not a gap miss.
pub const GAP_EPS_S: f64 = 0.01;
/// Idle time below this much wall time (two execution periods) is hand-over latency too.
pub const GAP_EPS_WALL: Nanos = Nanos::from_millis(2);

/// Wall instants and durations to nominal seconds since an origin.
#[derive(Debug, Clone, Copy)]
pub struct TimeBase {
    /// The origin (`MonoTime::ZERO`: the first instant seen).
    pub t0: MonoTime,
    /// Wall seconds per nominal second.
    pub scale: f64,
}

impl TimeBase {
    /// Nominal seconds since the origin, rounded to the microsecond (`None` for an unset
    /// instant). An unset origin becomes `t`.
    pub fn at(&mut self, t: MonoTime) -> Option<f64> {
        if t == MonoTime::ZERO {
            return None;
        }
        if self.t0 == MonoTime::ZERO {
            self.t0 = t;
        }
        let since = if t >= self.t0 {
            TimeScale(self.scale).nominal(t.saturating_since(self.t0))
        } else {
            -TimeScale(self.scale).nominal(self.t0.saturating_since(t))
        };
        Some(round6(since))
    }

    /// A wall duration in nominal seconds, rounded to the microsecond.
    pub fn dur(&self, d: Nanos) -> f64 {
        round6(TimeScale(self.scale).nominal(d))
    }

    /// Whether an idle time is a gap miss rather than hand-over latency.
    pub fn is_gap(&self, idle: Nanos) -> bool {
        self.dur(idle) > GAP_EPS_S && idle > GAP_EPS_WALL
    }
}

fn round6(x: f64) -> f64 {
    // `+ 0.0` turns a negative zero into zero (no `-0.00 s` in the output).
    (x * 1e6).round() / 1e6 + 0.0
}

/// One executed step (a `step` trace record; `records` of the summary).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StepRecord {
    /// Step index.
    pub step: u32,
    /// The job whose proposal ran.
    pub job: u64,
    /// Action text.
    pub action: String,
    /// How the action ended (`running` if the episode ended while it ran and the
    /// actuator never confirmed the cancel).
    pub outcome: StepOutcome,
    /// Thinking time of all tries of the step, nominal s.
    pub think_s: f64,
    /// Execution time, nominal s (0 while running).
    pub exec_s: f64,
    /// Idle time of the actuator before this step started, nominal s.
    pub gap_s: f64,
    /// Cause of the gap, if the idle time was a gap miss.
    pub gap_cause: Option<GapCause>,
    /// Thinking tokens of the accepted thought.
    pub tokens: u32,
    /// Soft budget of its plan.
    pub soft: u32,
    /// Hard cap of its plan.
    pub hard: u32,
    /// Alpha of its plan.
    pub alpha: f64,
    /// Whether the thought was truncated (hard budget or deadline).
    pub cut: bool,
    /// How the accepted thought ended.
    pub stop_reason: ThoughtEnd,
    /// Rejected proposals before this one.
    pub rejected: u32,
    /// Start of the accepted thought, nominal s since the run's start.
    pub think_start_s: f64,
    /// End of the accepted thought (answer parsed).
    pub think_end_s: f64,
    /// Start of execution.
    pub start_s: f64,
    /// End of execution (0 while running).
    pub end_s: f64,
    /// Action end to this dispatch when the proposal was ready at that end, us (0: it
    /// was not ready).
    pub handover_us: f64,
    /// Fingerprint of the world state after the step (hex).
    pub world: String,
}

impl StepRecord {
    /// The record of `e`: the watchdog's `cause` names a gap miss; idle time with no
    /// cause is `serial` for serial methods and `unattributed` otherwise.
    pub fn new(e: &StepEvent, cause: Option<GapCause>, pipelined: bool, tb: &mut TimeBase) -> Self {
        let gap_cause = (e.step > 0 && tb.is_gap(e.gap)).then(|| {
            cause.unwrap_or(if pipelined {
                GapCause::Unattributed
            } else {
                GapCause::Serial
            })
        });
        StepRecord {
            step: e.step,
            job: e.job.0,
            action: e.action.as_str().to_string(),
            outcome: e.outcome,
            think_s: tb.dur(e.think),
            exec_s: e
                .end
                .map_or(0.0, |end| tb.dur(end.saturating_since(e.start))),
            gap_s: tb.dur(e.gap),
            gap_cause,
            tokens: e.tokens,
            soft: e.soft,
            hard: e.hard,
            alpha: e.alpha,
            cut: e.cut(),
            stop_reason: e.thought_end,
            rejected: e.rejected,
            think_start_s: tb.at(e.think_start).unwrap_or(0.0),
            think_end_s: tb.at(e.think_end).unwrap_or(0.0),
            start_s: tb.at(e.start).unwrap_or(0.0),
            end_s: e.end.and_then(|t| tb.at(t)).unwrap_or(0.0),
            handover_us: e.handover.0 as f64 / 1e3,
            world: format!("{:016x}", e.world),
        }
    }

    /// The job as a [`JobId`].
    pub fn job_id(&self) -> JobId {
        JobId(self.job)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_negative_zero_and_gap_thresholds() {
        let mut tb = TimeBase {
            t0: MonoTime(1_000_000),
            scale: 0.5,
        };
        assert_eq!(tb.at(MonoTime(1_000_000)), Some(0.0));
        assert!(tb.at(MonoTime(1_000_000)).unwrap().is_sign_positive());
        assert_eq!(tb.at(MonoTime::ZERO), None);
        assert_eq!(tb.dur(Nanos::from_secs_f64(1.0)), 2.0);
        // 3 ms wall at scale 0.5 is 6 ms nominal: under GAP_EPS_S.
        assert!(!tb.is_gap(Nanos::from_millis(3)));
        assert!(tb.is_gap(Nanos::from_millis(6)));
        let fast = TimeBase {
            t0: MonoTime(1),
            scale: 0.001,
        };
        // 1 ms wall is a nominal second, but under two cycles: hand-over latency.
        assert!(!fast.is_gap(Nanos::from_millis(1)));
        assert!(round6(-1e-9).is_sign_positive());
    }

    fn step_after_idle(step: u32, gap: Nanos) -> StepEvent {
        StepEvent {
            step,
            job: JobId(7),
            action: pace_drivers::api::fixed_text("Move robot1 from table1 to board1"),
            outcome: StepOutcome::Succeeded,
            start: MonoTime(2_000_000_000),
            expected_end: MonoTime(2_030_000_000),
            end: Some(MonoTime(2_030_000_000)),
            gap,
            handover: Nanos::ZERO,
            tokens: 10,
            soft: 50,
            hard: 60,
            alpha: 1.0,
            thought_end: ThoughtEnd::Natural,
            think_start: MonoTime(1_000_000_000),
            think_end: MonoTime(1_990_000_000),
            think: Nanos::from_millis(990),
            rejected: 0,
            world: 1,
        }
    }

    /// Every gap cause (all codes of the wire enum) is attributed as the watchdog or the
    /// method says, and every one is documented in TRACE.md.
    #[test]
    fn every_gap_cause_is_attributed_and_documented() {
        let trace_md = include_str!("../../TRACE.md");
        let causes: Vec<GapCause> = (0..64).filter_map(|c| GapCause::try_from(c).ok()).collect();
        assert_eq!(causes.len(), 9, "{causes:?}");
        let mut tb = TimeBase {
            t0: MonoTime(1),
            scale: 0.01,
        };
        let idle = step_after_idle(3, Nanos::from_millis(50)); // 5 nominal s
        for &c in &causes {
            assert!(
                trace_md.contains(&format!("`{}`", c.as_str())),
                "TRACE.md does not document gap cause {}",
                c.as_str()
            );
            // The watchdog's cause wins, for pipelined and serial methods alike.
            for pipelined in [true, false] {
                let r = StepRecord::new(&idle, Some(c), pipelined, &mut tb);
                assert_eq!(r.gap_cause, Some(c));
            }
        }
        // Idle time the watchdog did not attribute: `serial` for serial methods,
        // `unattributed` for pipelined ones.
        assert_eq!(
            StepRecord::new(&idle, None, true, &mut tb).gap_cause,
            Some(GapCause::Unattributed)
        );
        assert_eq!(
            StepRecord::new(&idle, None, false, &mut tb).gap_cause,
            Some(GapCause::Serial)
        );
        // Hand-over latency (under the thresholds) and the first step carry no cause.
        let handover = step_after_idle(3, Nanos::from_micros(500));
        let first = step_after_idle(0, Nanos::from_millis(50));
        for c in [None, Some(GapCause::Overrun)] {
            assert_eq!(StepRecord::new(&handover, c, true, &mut tb).gap_cause, None);
            assert_eq!(StepRecord::new(&first, c, true, &mut tb).gap_cause, None);
        }
    }
}
