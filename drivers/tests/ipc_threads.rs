//! The iceoryx2 transport between two threads of one process: the conformance suite, and
//! the liveness timeout driven by a mock clock (deterministic, no sleeping on the
//! executive's side).

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pace_drivers::api::{Actuator, ActuatorStatus};
use pace_drivers::ipc::{ActuatorServer, ClientConfig, Iceoryx2Actuator, ServerConfig};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{MockClock, MonotonicClock, Nanos};
use pace_drivers::timeline::{FaultPlan, TimeModel, TimelineConfig};

fn spawn_server(prefix: &str, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    let faults = FaultPlan::fail_steps(&[common::FAIL_STEP]).unwrap();
    spawn_server_with(prefix, stop, faults, || {})
}

/// The conformance actuator served on a thread of its own, after `setup` ran there.
fn spawn_server_with(
    prefix: &str,
    stop: Arc<AtomicBool>,
    faults: FaultPlan,
    setup: impl FnOnce() + Send + 'static,
) -> std::thread::JoinHandle<u64> {
    let prefix = prefix.to_owned();
    let (tx, rx) = std::sync::mpsc::channel();
    let h = std::thread::spawn(move || {
        setup();
        let w = common::world();
        let initial = w.initial_state();
        let sim = SimActuator::new(
            w,
            initial,
            MonotonicClock,
            TimelineConfig {
                model: TimeModel::scaled(common::TIME_SCALE),
                faults,
                ..TimelineConfig::default()
            },
        );
        let mut server = ActuatorServer::new(sim, ServerConfig::new(&prefix)).unwrap();
        tx.send(()).unwrap();
        server.run(&stop).unwrap().commands
    });
    rx.recv().unwrap();
    h
}

#[test]
fn iceoryx2_actuator_between_threads_conforms() {
    let prefix = common::unique_prefix("threads");
    let stop = Arc::new(AtomicBool::new(false));
    let server = spawn_server(&prefix, stop.clone());
    let mut a =
        Iceoryx2Actuator::connect(pace_drivers::conformance::relaxed_client_config(&prefix))
            .unwrap();
    common::conformance(&mut a);
    stop.store(true, Ordering::Relaxed);
    let commands = server.join().unwrap();
    // Submits and cancels that reached the server (local Busy checks never do).
    assert!(commands >= 7, "{commands}");
}

#[test]
fn silence_longer_than_the_liveness_timeout_is_lost() {
    let prefix = common::unique_prefix("liveness");
    let stop = Arc::new(AtomicBool::new(false));
    let server = spawn_server(&prefix, stop.clone());
    let (clock, handle) = MockClock::mock();
    let mut cfg = ClientConfig::new(&prefix);
    cfg.liveness_timeout = Nanos::from_millis(50);
    let mut a = Iceoryx2Actuator::connect_with_clock(cfg, clock).unwrap();
    assert_eq!(a.poll().unwrap(), ActuatorStatus::Idle);
    // Stop the actuator; nothing is heard after this.
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
    a.poll().unwrap(); // drains whatever was still queued, at mock time t
    handle.advance(Nanos::from_millis(50));
    assert_eq!(
        a.poll().unwrap(),
        ActuatorStatus::Idle,
        "exactly the timeout: alive"
    );
    handle.advance(Nanos(1));
    let now = handle.now();
    assert_eq!(a.poll().unwrap(), ActuatorStatus::Lost { since: now });
    handle.advance(Nanos::from_secs(1));
    assert_eq!(
        a.poll().unwrap(),
        ActuatorStatus::Lost { since: now },
        "sticky"
    );
}

#[test]
fn nowait_submission_is_acknowledged_in_a_later_poll() {
    use pace_drivers::api::SubmitError;
    use pace_drivers::timeline::TimeModel;
    use pace_drivers::world::command_for;
    let prefix = common::unique_prefix("nowait");
    let stop = Arc::new(AtomicBool::new(false));
    let server = spawn_server(&prefix, stop.clone());
    let mut a =
        Iceoryx2Actuator::connect(pace_drivers::conformance::relaxed_client_config(&prefix))
            .unwrap();
    let w = common::world();
    let p = w.problem().clone();
    let s = w.initial_state();
    let acts = p.valid_actions(&s);
    let model = TimeModel::scaled(common::TIME_SCALE);
    let seq = a
        .submit_nowait(&command_for(&p, 0, &acts[0], &model))
        .unwrap();
    // A second one before the first is acknowledged is refused without a round trip.
    assert_eq!(
        a.submit_nowait(&command_for(&p, 1, &acts[0], &model)),
        Err(SubmitError::Busy { running: 0 })
    );
    let guard = std::time::Instant::now();
    let acc = loop {
        if let Some(r) = a.submit_result(seq) {
            break r.unwrap();
        }
        assert!(guard.elapsed().as_secs() < 10, "never acknowledged");
        std::thread::sleep(std::time::Duration::from_micros(200));
    };
    assert_eq!(acc.step, 0);
    assert_eq!(acc.expected_end - acc.start, Nanos::from_millis(30));
    assert!(matches!(
        a.poll().unwrap(),
        ActuatorStatus::Running { step: 0, .. }
    ));
    // An invalid action is acknowledged as such.
    let done = common::wait_done(&mut a, 0);
    assert!(matches!(done, ActuatorStatus::Done { .. }));
    let seq = a
        .submit_nowait(&command_for(&p, 1, &acts[0], &model))
        .unwrap();
    let guard = std::time::Instant::now();
    let r = loop {
        if let Some(r) = a.submit_result(seq) {
            break r;
        }
        assert!(guard.elapsed().as_secs() < 10, "never acknowledged");
        std::thread::sleep(std::time::Duration::from_micros(200));
    };
    assert_eq!(r, Err(SubmitError::InvalidAction));
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
}

#[test]
fn a_lost_actuator_is_heard_again_through_reconnect_and_reports_its_world() {
    use pace_drivers::sim::World as _;
    let prefix = common::unique_prefix("reconnect");
    let w = common::world();
    let initial = w.fingerprint(&w.initial_state());
    let stop = Arc::new(AtomicBool::new(false));
    let server = spawn_server(&prefix, stop.clone());
    let (clock, handle) = MockClock::mock();
    let mut a = Iceoryx2Actuator::connect_with_clock(ClientConfig::new(&prefix), clock).unwrap();
    assert_eq!(a.poll().unwrap(), ActuatorStatus::Idle);
    // The server publishes the world it starts with, idle as it is.
    assert_eq!(a.world_fingerprint().map(|f| f.0), Some(initial.0));
    assert_eq!(
        a.reconnect().unwrap(),
        Some(ActuatorStatus::Idle),
        "not lost"
    );
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
    a.poll().unwrap();
    handle.advance(Nanos::from_millis(51));
    assert!(matches!(a.poll().unwrap(), ActuatorStatus::Lost { .. }));
    assert_eq!(a.reconnect().unwrap(), None, "nobody publishes");
    // Another server under the same prefix: heard again, the loss is over.
    let stop2 = Arc::new(AtomicBool::new(false));
    let server2 = spawn_server(&prefix, stop2.clone());
    let t = std::time::Instant::now();
    let status = loop {
        if let Some(s) = a.reconnect().unwrap() {
            break s;
        }
        assert!(t.elapsed().as_secs() < 10, "never heard again");
        std::thread::sleep(std::time::Duration::from_millis(1));
    };
    assert_eq!(status, ActuatorStatus::Idle);
    assert_eq!(a.poll().unwrap(), ActuatorStatus::Idle, "no longer lost");
    assert_eq!(a.world_fingerprint().map(|f| f.0), Some(initial.0));
    // Commands work again.
    let p = w.problem().clone();
    let act = p.valid_actions(&w.initial_state())[0];
    let cmd = pace_drivers::world::command_for(&p, 0, &act, &TimeModel::scaled(common::TIME_SCALE));
    a.submit(&cmd).unwrap();
    stop2.store(true, Ordering::Relaxed);
    server2.join().unwrap();
}

#[test]
fn a_reset_over_iceoryx2_restores_the_initial_world_and_refuses_what_it_cannot() {
    use pace_drivers::api::{InstanceRef, ResetError, WorldFingerprint};
    let prefix = common::unique_prefix("reset");
    let stop = Arc::new(AtomicBool::new(false));
    let server = spawn_server(&prefix, stop.clone());
    let mut a =
        Iceoryx2Actuator::connect(pace_drivers::conformance::relaxed_client_config(&prefix))
            .unwrap();
    let initial = WorldFingerprint(common::world().initial_state().fingerprint());
    assert_eq!(a.world_fingerprint(), Some(initial));
    // The conformance suite moves the world on.
    common::conformance(&mut a);
    a.poll().unwrap();
    assert_ne!(a.world_fingerprint(), Some(initial));
    let here = InstanceRef {
        task: common::TASK,
        seed: Some(common::SEED),
    };
    a.reset(here).unwrap();
    // The acknowledging message carries the new world and an idle status.
    assert_eq!(a.world_fingerprint(), Some(initial));
    assert!(a.poll().unwrap().is_ready());
    assert_eq!(
        a.reset(InstanceRef {
            task: "synchronous/no_such_task",
            seed: Some(1),
        }),
        Err(ResetError::UnknownInstance)
    );
    // The world is still the reset one.
    assert_eq!(a.world_fingerprint(), Some(initial));
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
}

/// A real-time client and the actuator on one core: the client's waits poll for a
/// bounded time and then sleep, so the actuator (a normal thread there) runs and answers.
/// Before the bound, a `SCHED_FIFO` client polled on through its whole acknowledgement
/// timeout and the actuator it waited for never ran: every submit timed out, or the
/// actuator was declared lost (the soak's "no state for 50 ms" under `pace supervise`).
#[test]
fn a_real_time_client_does_not_starve_an_actuator_on_its_own_core() {
    use pace_drivers::rt::{RtConfig, RtItem, RtPolicy, apply};
    use pace_drivers::timeline::TimeModel;
    use pace_drivers::world::command_for;
    let prefix = common::unique_prefix("samecore");
    let stop = Arc::new(AtomicBool::new(false));
    let on_core_0 = |fifo: RtPolicy| RtConfig {
        core: 0,
        pin: RtPolicy::Warn,
        fifo_priority: 80,
        fifo,
        mlockall: RtPolicy::Off,
    };
    let server = spawn_server_with(&prefix, stop.clone(), FaultPlan::default(), move || {
        let _ = apply(&on_core_0(RtPolicy::Off));
    });
    let client = {
        let prefix = prefix.clone();
        std::thread::spawn(move || -> Result<u32, String> {
            let report = apply(&on_core_0(RtPolicy::Warn)).map_err(|e| e.to_string())?;
            if report.fifo != RtItem::Applied || report.pin != RtItem::Applied {
                return Err(format!(
                    "skip: SCHED_FIFO or pinning not applied ({report:?})"
                ));
            }
            // Bounds well above a scheduling delay on a loaded machine, well below the
            // real-time throttling period (1 s) that would let a starved thread run.
            let mut cfg = ClientConfig::new(&prefix);
            cfg.ack_timeout = Nanos::from_millis(300);
            cfg.liveness_timeout = Nanos::from_millis(400);
            let mut a = Iceoryx2Actuator::connect(cfg).map_err(|e| format!("{e:?}"))?;
            let w = common::world();
            let p = w.problem().clone();
            let mut s = w.initial_state();
            let model = TimeModel::scaled(common::TIME_SCALE);
            let mut done = 0;
            for step in 0..5u32 {
                let action = p.valid_actions(&s)[0];
                a.submit(&command_for(&p, step, &action, &model))
                    .map_err(|e| format!("submit {step}: {e:?}"))?;
                // As the execution cycle waits for an end: news first, then a poll.
                let guard = std::time::Instant::now();
                loop {
                    match a.poll().map_err(|e| format!("poll: {e:?}"))? {
                        ActuatorStatus::Done { step: d, .. } if d == step => break,
                        ActuatorStatus::Lost { .. } => return Err(format!("lost at {step}")),
                        _ => {}
                    }
                    if guard.elapsed().as_secs() > 10 {
                        return Err(format!("step {step} never ended"));
                    }
                    a.wait_for_news(
                        pace_drivers::time::Clock::now(&MonotonicClock) + Nanos::from_millis(1),
                    );
                }
                p.step(&mut s, &action).map_err(|e| e.to_string())?;
                done += 1;
            }
            Ok(done)
        })
    };
    let result = client.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
    match result {
        Err(e) if e.starts_with("skip:") => eprintln!("{e}"),
        other => assert_eq!(other, Ok(5)),
    }
}
