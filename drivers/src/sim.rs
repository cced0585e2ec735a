//! The simulated actuator: an in-process timeline that executes actions against a world
//! model and keeps their deadlines.
//!
//! It runs inside the execution cycle: every [`Actuator::poll`] reads the injected clock;
//! once the running action's scheduled end has passed it applies the action to the world
//! (or, for an injected failure, leaves the world unchanged) and reports
//! [`ActuatorStatus::Done`] with the new world fingerprint. Per action it records the
//! scheduled end against the actual end (the deadline jitter) in a fixed ring and a
//! [`LatencyHistogram`]. Nothing allocates after construction, provided the world's
//! `resolve` and `apply` do not (the `pace-sim` world reserves its state's capacity up
//! front).

use crate::api::{
    Accepted, ActionCategory, ActionCommand, Actuator, ActuatorStatus, CancelError, FailureReason,
    InstanceRef, Outcome, PollError, ResetError, Step, SubmitError, WorldFingerprint,
};
use crate::histogram::LatencyHistogram;
use crate::time::{Clock, MonoTime, Nanos};
use crate::timeline::{Timeline, TimelineConfig};

/// The operations the simulated actuator needs from a world model. Implemented for
/// `pace-sim` by [`crate::world::SimWorld`]; tests use small worlds of their own.
pub trait World {
    /// The world state.
    type State;
    /// A decoded action.
    type Action: Copy;

    /// Decodes `cmd` into an action that is valid in `state`; `None` if it cannot be
    /// decoded or is not valid. Must not allocate.
    fn resolve(&self, state: &Self::State, cmd: &ActionCommand) -> Option<Self::Action>;
    /// The action's category (which decides its duration).
    fn category(&self, action: &Self::Action) -> ActionCategory;
    /// Applies the action in place. Must not allocate. An error leaves `state` unchanged.
    fn apply(&self, state: &mut Self::State, action: &Self::Action) -> Result<(), WorldApplyError>;
    /// A stable fingerprint of `state`.
    fn fingerprint(&self, state: &Self::State) -> WorldFingerprint;
    /// Becomes `instance` and returns its initial state ([`Actuator::reset`]); a world
    /// that cannot load instances keeps the default, [`ResetError::Unsupported`].
    fn reset_to(&mut self, instance: InstanceRef<'_>) -> Result<Self::State, ResetError> {
        let _ = instance;
        Err(ResetError::Unsupported)
    }
}

/// The world refused to apply an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the world rejected the action")]
pub struct WorldApplyError;

/// Scheduled end vs actual end of one action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActionRecord {
    /// The step.
    pub step: Step,
    /// When it started.
    pub start: MonoTime,
    /// When it was scheduled to end.
    pub scheduled_end: MonoTime,
    /// When the timeline actually ended it.
    pub actual_end: MonoTime,
    /// How it ended.
    pub outcome: Outcome,
}

impl ActionRecord {
    /// `actual_end - scheduled_end` in nanoseconds (negative for a cancel before the end).
    pub fn jitter_ns(&self) -> i64 {
        self.actual_end.signed_since(self.scheduled_end)
    }
}

/// How many action records the ring keeps (the oldest are dropped).
pub const RECORD_CAPACITY: usize = 256;

#[derive(Debug, Clone, Copy)]
struct Running<A> {
    step: Step,
    action: A,
    start: MonoTime,
    /// When the timeline ends the action: the scheduled end, or the deadline if earlier.
    finish_at: MonoTime,
    scheduled_end: MonoTime,
    exceeds_deadline: bool,
    fails: bool,
}

/// The in-process simulated actuator over world `W`, on clock `C`.
#[derive(Debug)]
pub struct SimActuator<W: World, C: Clock> {
    world: W,
    state: W::State,
    clock: C,
    timeline: Timeline,
    running: Option<Running<W::Action>>,
    status: ActuatorStatus,
    records: heapless::Deque<ActionRecord, RECORD_CAPACITY>,
    end_jitter: LatencyHistogram,
    completed: u64,
}

impl<W: World, C: Clock> SimActuator<W, C> {
    /// A simulated actuator starting from `initial`.
    pub fn new(world: W, initial: W::State, clock: C, cfg: TimelineConfig) -> Self {
        SimActuator {
            world,
            state: initial,
            clock,
            timeline: Timeline::new(cfg),
            running: None,
            status: ActuatorStatus::Idle,
            records: heapless::Deque::new(),
            end_jitter: LatencyHistogram::new(),
            completed: 0,
        }
    }

    /// The current world state (the effect of every succeeded action so far).
    pub fn world_state(&self) -> &W::State {
        &self.state
    }

    /// The world model.
    pub fn world(&self) -> &W {
        &self.world
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The timeline's configuration.
    pub fn timeline_config(&self) -> &TimelineConfig {
        self.timeline.config()
    }

    /// The fingerprint of the current world state.
    pub fn fingerprint(&self) -> WorldFingerprint {
        self.world.fingerprint(&self.state)
    }

    /// The last [`RECORD_CAPACITY`] action records, oldest first.
    pub fn records(&self) -> impl Iterator<Item = &ActionRecord> {
        self.records.iter()
    }

    /// Histogram of `actual_end - scheduled_end` over every action that ran to its end.
    pub fn end_jitter(&self) -> &LatencyHistogram {
        &self.end_jitter
    }

    /// Actions that ended (any outcome).
    pub fn completed(&self) -> u64 {
        self.completed
    }

    fn record(&mut self, rec: ActionRecord) {
        if self.records.is_full() {
            self.records.pop_front();
        }
        // Cannot fail: room was made above.
        let _ = self.records.push_back(rec);
        self.completed += 1;
    }

    fn finish(&mut self, run: Running<W::Action>, now: MonoTime) -> Result<(), PollError> {
        let mut result = Ok(());
        let outcome = if run.exceeds_deadline {
            Outcome::failed(
                FailureReason::DeadlineExceeded,
                "stopped at the command deadline",
            )
        } else if run.fails {
            Outcome::failed(FailureReason::Injected, "injected failure")
        } else {
            match self.world.apply(&mut self.state, &run.action) {
                Ok(()) => Outcome::Succeeded,
                Err(WorldApplyError) => {
                    result = Err(PollError::WorldInconsistent);
                    Outcome::failed(FailureReason::WorldRejected, "world rejected the action")
                }
            }
        };
        if !run.exceeds_deadline {
            self.end_jitter
                .record(now.saturating_since(run.scheduled_end));
        }
        self.record(ActionRecord {
            step: run.step,
            start: run.start,
            scheduled_end: run.finish_at,
            actual_end: now,
            outcome,
        });
        self.status = ActuatorStatus::Done {
            step: run.step,
            outcome,
            start: run.start,
            expected_end: run.finish_at,
            end: now,
            world: self.world.fingerprint(&self.state),
        };
        result
    }
}

impl<W: World, C: Clock> Actuator for SimActuator<W, C> {
    fn submit(&mut self, cmd: &ActionCommand) -> Result<Accepted, SubmitError> {
        if let Some(run) = &self.running {
            return Err(SubmitError::Busy { running: run.step });
        }
        let now = self.clock.now();
        if cmd.deadline.is_some_and(|d| d <= now) {
            return Err(SubmitError::DeadlinePassed);
        }
        let action = self
            .world
            .resolve(&self.state, cmd)
            .ok_or(SubmitError::InvalidAction)?;
        let duration = self.timeline.draw_duration(self.world.category(&action));
        let fails = self.timeline.draw_failure(cmd.step);
        let scheduled_end = now + duration;
        let (finish_at, exceeds_deadline) = match cmd.deadline {
            Some(d) if d < scheduled_end => (d, true),
            _ => (scheduled_end, false),
        };
        self.running = Some(Running {
            step: cmd.step,
            action,
            start: now,
            finish_at,
            scheduled_end,
            exceeds_deadline,
            fails,
        });
        self.status = ActuatorStatus::Running {
            step: cmd.step,
            start: now,
            expected_end: finish_at,
        };
        Ok(Accepted {
            step: cmd.step,
            start: now,
            expected_end: finish_at,
        })
    }

    fn cancel(&mut self, step: Step) -> Result<(), CancelError> {
        let Some(run) = self.running else {
            return Err(CancelError::NotRunning);
        };
        if run.step != step {
            return Err(CancelError::WrongStep { running: run.step });
        }
        self.running = None;
        let now = self.clock.now();
        self.record(ActionRecord {
            step,
            start: run.start,
            scheduled_end: run.finish_at,
            actual_end: now,
            outcome: Outcome::Cancelled,
        });
        self.status = ActuatorStatus::Done {
            step,
            outcome: Outcome::Cancelled,
            start: run.start,
            expected_end: run.finish_at,
            end: now,
            world: self.world.fingerprint(&self.state),
        };
        Ok(())
    }

    fn poll(&mut self) -> Result<ActuatorStatus, PollError> {
        if let Some(run) = self.running {
            let now = self.clock.now();
            if now >= run.finish_at {
                self.running = None;
                self.finish(run, now)?;
            }
        }
        Ok(self.status)
    }

    fn status(&self) -> ActuatorStatus {
        self.status
    }

    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        Some(self.world.fingerprint(&self.state))
    }

    fn reset(&mut self, instance: InstanceRef<'_>) -> Result<(), ResetError> {
        if let Some(run) = &self.running {
            return Err(ResetError::Busy { running: run.step });
        }
        self.state = self.world.reset_to(instance)?;
        self.status = ActuatorStatus::Idle;
        Ok(())
    }
}

/// Time left until the running action's expected end (`None` unless running); sizes waits
/// in tools and tests.
pub fn time_left(status: &ActuatorStatus, now: MonoTime) -> Option<Nanos> {
    match status {
        ActuatorStatus::Running { expected_end, .. } => Some(expected_end.saturating_since(now)),
        _ => None,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::api::ActionId;
    use crate::time::MockClock;
    use crate::timeline::{FaultPlan, TimeModel};

    /// A toy world: a counter; action id `k` adds `k` (valid while the sum stays below
    /// 100); the category is encoded in the command.
    #[derive(Debug)]
    pub(crate) struct CounterWorld;

    impl World for CounterWorld {
        type State = u64;
        type Action = (u64, ActionCategory);
        fn resolve(&self, state: &u64, cmd: &ActionCommand) -> Option<Self::Action> {
            (*state + cmd.action.0 < 100).then_some((cmd.action.0, cmd.category))
        }
        fn category(&self, a: &Self::Action) -> ActionCategory {
            a.1
        }
        fn apply(&self, s: &mut u64, a: &Self::Action) -> Result<(), WorldApplyError> {
            *s += a.0;
            Ok(())
        }
        fn fingerprint(&self, s: &u64) -> WorldFingerprint {
            WorldFingerprint(*s)
        }
    }

    fn cmd(step: Step, add: u64, cat: ActionCategory) -> ActionCommand {
        ActionCommand::new(step, ActionId(add), "add", cat, Nanos::ZERO)
    }

    fn actuator(
        faults: FaultPlan,
    ) -> (
        SimActuator<CounterWorld, MockClock>,
        crate::time::MockClockHandle,
    ) {
        let (clock, handle) = MockClock::mock();
        let cfg = TimelineConfig {
            model: TimeModel::scaled(0.001),
            faults,
            ..TimelineConfig::default()
        };
        (SimActuator::new(CounterWorld, 0, clock, cfg), handle)
    }

    #[test]
    fn action_ends_at_its_scheduled_end_and_applies() {
        let (mut a, h) = actuator(FaultPlan::default());
        let t0 = h.now();
        let acc = a.submit(&cmd(0, 5, ActionCategory::Move)).unwrap();
        assert_eq!(acc.start, t0);
        assert_eq!(acc.expected_end, t0 + Nanos::from_millis(3));
        h.advance(Nanos::from_millis(3) - Nanos(1));
        assert!(matches!(a.poll().unwrap(), ActuatorStatus::Running { .. }));
        assert_eq!(*a.world_state(), 0);
        h.advance(Nanos(251));
        match a.poll().unwrap() {
            ActuatorStatus::Done {
                step,
                outcome,
                end,
                world,
                expected_end,
                ..
            } => {
                assert_eq!(step, 0);
                assert_eq!(outcome, Outcome::Succeeded);
                assert_eq!(end, t0 + Nanos::from_millis(3) + Nanos(250));
                assert_eq!(expected_end, t0 + Nanos::from_millis(3));
                assert_eq!(world, WorldFingerprint(5));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(*a.world_state(), 5);
        let rec = a.records().next().unwrap();
        assert_eq!(rec.jitter_ns(), 250);
        assert_eq!(a.end_jitter().max(), Nanos(250));
    }

    #[test]
    fn busy_invalid_and_past_deadline_are_rejected() {
        let (mut a, h) = actuator(FaultPlan::default());
        a.submit(&cmd(0, 1, ActionCategory::Fill)).unwrap();
        assert_eq!(
            a.submit(&cmd(1, 1, ActionCategory::Move)),
            Err(SubmitError::Busy { running: 0 })
        );
        h.advance(Nanos::from_millis(6));
        a.poll().unwrap();
        assert_eq!(
            a.submit(&cmd(1, 200, ActionCategory::Move)),
            Err(SubmitError::InvalidAction)
        );
        let late = cmd(1, 1, ActionCategory::Move).with_deadline(h.now());
        assert_eq!(a.submit(&late), Err(SubmitError::DeadlinePassed));
        assert!(a.submit(&cmd(1, 1, ActionCategory::Move)).is_ok());
    }

    #[test]
    fn injected_failure_takes_its_time_and_leaves_the_world_unchanged() {
        let (mut a, h) = actuator(FaultPlan::fail_steps(&[1]).unwrap());
        a.submit(&cmd(0, 2, ActionCategory::Manipulate)).unwrap();
        h.advance(Nanos::from_millis(4));
        a.poll().unwrap();
        assert_eq!(*a.world_state(), 2);
        a.submit(&cmd(1, 3, ActionCategory::Process)).unwrap();
        h.advance(Nanos::from_millis(5) - Nanos(1));
        assert!(matches!(a.poll().unwrap(), ActuatorStatus::Running { .. }));
        h.advance(Nanos(1));
        match a.poll().unwrap() {
            ActuatorStatus::Done { outcome, world, .. } => {
                assert!(matches!(
                    outcome,
                    Outcome::Failed {
                        reason: FailureReason::Injected,
                        ..
                    }
                ));
                assert_eq!(world, WorldFingerprint(2));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(*a.world_state(), 2);
    }

    #[test]
    fn deadline_shorter_than_the_action_stops_it() {
        let (mut a, h) = actuator(FaultPlan::default());
        let deadline = h.now() + Nanos::from_millis(1);
        let acc = a
            .submit(&cmd(0, 2, ActionCategory::Fill).with_deadline(deadline))
            .unwrap();
        assert_eq!(acc.expected_end, deadline);
        h.advance(Nanos::from_millis(1));
        match a.poll().unwrap() {
            ActuatorStatus::Done { outcome, .. } => assert!(matches!(
                outcome,
                Outcome::Failed {
                    reason: FailureReason::DeadlineExceeded,
                    ..
                }
            )),
            other => panic!("{other:?}"),
        }
        assert_eq!(*a.world_state(), 0);
    }

    #[test]
    fn cancel_stops_the_running_step_only() {
        let (mut a, h) = actuator(FaultPlan::default());
        assert_eq!(a.cancel(0), Err(CancelError::NotRunning));
        a.submit(&cmd(4, 2, ActionCategory::Move)).unwrap();
        assert_eq!(a.cancel(3), Err(CancelError::WrongStep { running: 4 }));
        h.advance(Nanos::from_millis(1));
        a.cancel(4).unwrap();
        assert!(matches!(
            a.status(),
            ActuatorStatus::Done {
                outcome: Outcome::Cancelled,
                step: 4,
                ..
            }
        ));
        h.advance(Nanos::from_millis(5));
        a.poll().unwrap();
        assert_eq!(*a.world_state(), 0);
        assert_eq!(a.records().next().unwrap().jitter_ns(), -2_000_000);
    }

    #[test]
    fn record_ring_keeps_the_newest() {
        let (mut a, h) = actuator(FaultPlan::default());
        for step in 0..(RECORD_CAPACITY as u32 + 10) {
            a.submit(&cmd(step, 0, ActionCategory::Noop)).unwrap();
            h.advance(Nanos::from_millis(1));
            a.poll().unwrap();
        }
        assert_eq!(a.records().count(), RECORD_CAPACITY);
        assert_eq!(a.records().next().unwrap().step, 10);
        assert_eq!(a.completed(), RECORD_CAPACITY as u64 + 10);
    }
}
