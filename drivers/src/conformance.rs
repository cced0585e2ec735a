//! The actuator conformance suite: the same checks for every [`Actuator`] implementation
//! (the in-process simulated actuator, the external process over iceoryx2, and a real robot
//! driver wrapped in a copy of `pace actuator`).
//!
//! Test support: [`conformance`] panics on the first violation, so call it from a test.
//! The actuator under test must start in the initial state of [`TASK`] / [`SEED`], run at
//! [`TIME_SCALE`] without duration noise, and fail exactly step [`FAIL_STEP`] by fault
//! injection (`pace actuator --time-scale 0.01 --fail-step 2`). Timing is checked with lower
//! bounds only (an action never ends before its scheduled end); there is no upper bound.

use std::sync::Arc;
use std::time::{Duration, Instant};

use pace_sim::{Action, Problem};

use crate::api::{
    ActionCategory, ActionCommand, ActionId, Actuator, ActuatorStatus, CancelError, FailureReason,
    Outcome, SubmitError, WorldFingerprint, fixed_text,
};
use crate::time::{MonoTime, Nanos};
use crate::timeline::TimeModel;
use crate::world::{SimWorld, command_for};

/// The task every conformance run uses.
pub const TASK: &str = "synchronous/0_cheese_sandwich";
/// Its seed.
pub const SEED: u64 = 42;
/// Durations are 1/100 of the paper's (move = 30 ms).
pub const TIME_SCALE: f64 = 0.01;
/// The step that fault injection always fails.
pub const FAIL_STEP: u32 = 2;

/// A client configuration for tests on a loaded machine: the same protocol, but a 2 s ack
/// timeout and a 1 s liveness timeout, so that a starved test process (2 cores, parallel
/// test binaries) is not mistaken for a dead actuator. The defaults (50 ms / 50 ms) are
/// what a robot uses; the kill-detection time under them is measured in `bench/`.
pub fn relaxed_client_config(prefix: &str) -> crate::ipc::ClientConfig {
    let mut cfg = crate::ipc::ClientConfig::new(prefix);
    cfg.ack_timeout = Nanos::from_secs(2);
    cfg.liveness_timeout = Nanos::from_secs(1);
    cfg
}

/// The world model the suite checks against.
pub fn world() -> SimWorld {
    SimWorld::load(TASK, Some(SEED)).expect("the conformance task loads")
}

/// Polls until the actuator reports `Done` for `step` (or `Lost`); the guard only stops a
/// broken implementation from hanging the test, it is not a timing assertion.
pub fn wait_done<A: Actuator>(a: &mut A, step: u32) -> ActuatorStatus {
    let guard = Instant::now() + Duration::from_secs(20);
    loop {
        let s = a.poll().expect("poll");
        match s {
            ActuatorStatus::Done { step: s2, .. } if s2 == step => return s,
            ActuatorStatus::Lost { .. } => return s,
            _ => {}
        }
        assert!(Instant::now() < guard, "step {step} never finished: {s:?}");
        std::thread::sleep(Duration::from_micros(500));
    }
}

fn fp(_p: &Problem, s: &pace_sim::State) -> WorldFingerprint {
    WorldFingerprint(s.fingerprint())
}

/// The conformance suite: the same checks for every `Actuator` implementation. The
/// actuator must start in the initial state of [`TASK`]/[`SEED`], run at [`TIME_SCALE`]
/// without noise, and fail exactly step [`FAIL_STEP`].
pub fn conformance<A: Actuator>(a: &mut A) {
    let w = world();
    let p: Arc<Problem> = w.problem().clone();
    let model = TimeModel::scaled(TIME_SCALE);
    let plan = pace_sim::plan::astar(&p, &p.initial_state(), &Default::default()).unwrap();
    let acts: Vec<Action> = plan.actions.clone();
    let mut expected = p.initial_state();

    assert!(a.poll().unwrap().is_ready(), "a fresh actuator is ready");

    // Step 0: accepted, busy while running, completes not before its expected end,
    // succeeds, and the world moves on exactly as the model says.
    let c0 = command_for(&p, 0, &acts[0], &model);
    let acc = a.submit(&c0).expect("step 0 accepted");
    assert_eq!(acc.step, 0);
    assert_eq!(
        acc.expected_end - acc.start,
        model.duration(c0.category),
        "expected end = start + the time model's duration"
    );
    assert!(matches!(
        a.status(),
        ActuatorStatus::Running { step: 0, .. }
    ));
    let c1 = command_for(&p, 1, &acts[1], &model);
    assert_eq!(a.submit(&c1), Err(SubmitError::Busy { running: 0 }));
    let done = wait_done(a, 0);
    p.step(&mut expected, &acts[0]).unwrap();
    match done {
        ActuatorStatus::Done {
            outcome,
            end,
            expected_end,
            start,
            world,
            ..
        } => {
            assert_eq!(outcome, Outcome::Succeeded);
            assert_eq!(start, acc.start);
            assert_eq!(expected_end, acc.expected_end);
            assert!(end >= expected_end, "ended before its scheduled end");
            assert_eq!(world, fp(&p, &expected));
        }
        other => panic!("step 0: {other:?}"),
    }

    // Step 1: an action that is not valid any more is rejected; so is nonsense.
    let stale = command_for(&p, 1, &acts[0], &model);
    assert!(
        !p.is_valid(&expected, &acts[0]),
        "the suite's task must make its first action stale"
    );
    assert_eq!(a.submit(&stale), Err(SubmitError::InvalidAction));
    let nonsense = ActionCommand::new(
        1,
        ActionId(0),
        "teleport robot1 to the moon",
        ActionCategory::Move,
        Nanos::from_millis(30),
    );
    assert_eq!(a.submit(&nonsense), Err(SubmitError::InvalidAction));
    assert!(a.poll().unwrap().is_ready());

    // Step 2 (fault injection): takes its time, reports failure, world unchanged.
    let c2 = command_for(&p, FAIL_STEP, &acts[1], &model);
    let acc2 = a.submit(&c2).expect("step 2 accepted");
    match wait_done(a, FAIL_STEP) {
        ActuatorStatus::Done {
            outcome,
            world,
            end,
            ..
        } => {
            assert!(
                matches!(
                    outcome,
                    Outcome::Failed {
                        reason: FailureReason::Injected,
                        ..
                    }
                ),
                "{outcome:?}"
            );
            assert!(end >= acc2.expected_end, "a failed action takes its time");
            assert_eq!(
                world,
                fp(&p, &expected),
                "failure leaves the world unchanged"
            );
        }
        other => panic!("step 2: {other:?}"),
    }

    // Step 3: cancel the wrong step, then the right one; the world is unchanged.
    let c3 = command_for(&p, 3, &acts[1], &model);
    a.submit(&c3).expect("step 3 accepted");
    assert_eq!(a.cancel(99), Err(CancelError::WrongStep { running: 3 }));
    a.cancel(3).expect("cancel step 3");
    match a.poll().unwrap() {
        ActuatorStatus::Done {
            step: 3,
            outcome: Outcome::Cancelled,
            world,
            ..
        } => assert_eq!(world, fp(&p, &expected)),
        other => panic!("after cancel: {other:?}"),
    }
    assert_eq!(a.cancel(3), Err(CancelError::NotRunning));

    // Step 4: the action that failed and was cancelled now succeeds.
    let c4 = command_for(&p, 4, &acts[1], &model);
    a.submit(&c4).expect("step 4 accepted");
    p.step(&mut expected, &acts[1]).unwrap();
    match wait_done(a, 4) {
        ActuatorStatus::Done { outcome, world, .. } => {
            assert_eq!(outcome, Outcome::Succeeded);
            assert_eq!(world, fp(&p, &expected));
        }
        other => panic!("step 4: {other:?}"),
    }

    // The text travels intact: the actuator resolves a command by its text alone (id 0)
    // to exactly the action the text names ...
    let mut by_text = command_for(&p, 5, &acts[2], &model);
    by_text.action = ActionId(0);
    a.submit(&by_text)
        .expect("a command by its text alone is accepted");
    p.step(&mut expected, &acts[2]).unwrap();
    match wait_done(a, 5) {
        ActuatorStatus::Done { outcome, world, .. } => {
            assert_eq!(outcome, Outcome::Succeeded);
            assert_eq!(
                world,
                fp(&p, &expected),
                "the actuator ran another action than the text names"
            );
        }
        other => panic!("step 5: {other:?}"),
    }
    // ... and refuses an id that comes with another valid action's text.
    let other = p
        .valid_actions(&expected)
        .into_iter()
        .find(|x| *x != acts[3])
        .expect("a second valid action");
    let mut mismatched = command_for(&p, 6, &acts[3], &model);
    mismatched.text = fixed_text(&p.action_text(&other));
    assert_eq!(a.submit(&mismatched), Err(SubmitError::InvalidAction));

    // A command with a deadline in the past is refused.
    let mut late = command_for(&p, 6, &acts[3], &model);
    late = late.with_deadline(MonoTime(1));
    assert_eq!(a.submit(&late), Err(SubmitError::DeadlinePassed));
}
