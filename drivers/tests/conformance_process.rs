//! The conformance suite against the external `pace-actuator` process over iceoryx2, and
//! the process-level liveness checks: a killed actuator is reported `Lost`, a restarted one
//! under the same prefix works (stale resources are cleaned), and runs with different
//! prefixes never interfere.

mod common;

use std::time::Instant;

use common::ActuatorProcess;
use pace_drivers::api::{Actuator, ActuatorStatus, SubmitError};
use pace_drivers::conformance::relaxed_client_config;
use pace_drivers::ipc::{ClientConfig, Iceoryx2Actuator};
use pace_drivers::time::{Clock, MonotonicClock, Nanos};
use pace_drivers::timeline::TimeModel;
use pace_drivers::world::command_for;

fn connect(prefix: &str) -> Iceoryx2Actuator {
    Iceoryx2Actuator::connect(relaxed_client_config(prefix)).expect("connect")
}

#[test]
fn external_actuator_conforms_and_a_killed_one_is_lost() {
    let prefix = common::unique_prefix("conf");
    let mut proc_ = ActuatorProcess::start_conformance(&prefix);
    let mut a = connect(&prefix);
    assert_eq!(a.actuator_pid(), Some(proc_.child.id()));
    common::conformance(&mut a);

    // Kill -9 while idle; the executive side must report Lost.
    let killed_at = MonotonicClock.now();
    let t = Instant::now();
    proc_.kill();
    let since = loop {
        if let ActuatorStatus::Lost { since } = a.poll().unwrap() {
            break since;
        }
        assert!(
            t.elapsed().as_secs() < 10,
            "a killed actuator was never reported lost"
        );
        std::thread::sleep(std::time::Duration::from_millis(1));
    };
    eprintln!(
        "killed actuator detected as lost after {} (liveness timeout {})",
        since.saturating_since(killed_at),
        a.config().liveness_timeout
    );
    // Lost is sticky and refuses commands.
    let w = common::world();
    let p = w.problem();
    let s = w.initial_state();
    let act = p.valid_actions(&s)[0];
    let cmd = command_for(p, 9, &act, &TimeModel::scaled(common::TIME_SCALE));
    assert_eq!(a.submit(&cmd), Err(SubmitError::Lost));
    assert!(matches!(a.poll().unwrap(), ActuatorStatus::Lost { .. }));
}

#[test]
fn a_killed_running_actuator_is_lost_and_a_restart_under_the_same_prefix_works() {
    let prefix = common::unique_prefix("restart");
    let w = common::world();
    let p = w.problem().clone();
    let s = w.initial_state();
    let act = p.valid_actions(&s)[0];
    // A slow action (3 s at scale 1) so the kill lands while it runs.
    let mut first = ActuatorProcess::start(&prefix, 1.0, &[]);
    let mut a = connect(&prefix);
    let cmd = command_for(&p, 0, &act, &TimeModel::default());
    a.submit(&cmd).unwrap();
    assert!(matches!(a.poll().unwrap(), ActuatorStatus::Running { .. }));
    first.kill();
    let t = Instant::now();
    while !matches!(a.poll().unwrap(), ActuatorStatus::Lost { .. }) {
        assert!(t.elapsed().as_secs() < 10, "never lost");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    drop(a);

    // The crashed process left its node and ports behind; a new run under the same
    // prefix cleans them at start-up and serves normally.
    let _second = ActuatorProcess::start_conformance(&prefix);
    let mut b = connect(&prefix);
    assert!(b.poll().unwrap().is_ready(), "the new actuator starts idle");
    let acc = b
        .submit(&command_for(&p, 0, &act, &TimeModel::scaled(0.01)))
        .unwrap();
    assert_eq!(acc.expected_end - acc.start, Nanos::from_millis(30));
    let done = common::wait_done(&mut b, 0);
    assert!(matches!(
        done,
        ActuatorStatus::Done {
            outcome: pace_drivers::api::Outcome::Succeeded,
            ..
        }
    ));
}

#[test]
fn runs_with_different_prefixes_do_not_interfere() {
    let pa = common::unique_prefix("iso-a");
    let pb = common::unique_prefix("iso-b");
    let _xa = ActuatorProcess::start(&pa, 1.0, &[]);
    let _xb = ActuatorProcess::start(&pb, 1.0, &[]);
    let mut a = connect(&pa);
    let mut b = connect(&pb);
    assert_ne!(a.actuator_pid(), b.actuator_pid());
    let w = common::world();
    let p = w.problem().clone();
    let s = w.initial_state();
    let act = p.valid_actions(&s)[0];
    let cmd = command_for(&p, 0, &act, &TimeModel::default());
    a.submit(&cmd).unwrap();
    for _ in 0..20 {
        assert!(matches!(
            a.poll().unwrap(),
            ActuatorStatus::Running { step: 0, .. }
        ));
        assert_eq!(b.poll().unwrap(), ActuatorStatus::Idle);
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    // b accepts its own step 0 while a is still busy with its own.
    b.submit(&cmd).unwrap();
    a.cancel(0).unwrap();
    assert!(matches!(
        b.poll().unwrap(),
        ActuatorStatus::Running { step: 0, .. }
    ));
}

#[test]
fn connecting_to_a_prefix_nobody_serves_fails() {
    let mut cfg = ClientConfig::new(&common::unique_prefix("nobody"));
    cfg.connect_timeout = Nanos::from_millis(100);
    assert!(matches!(
        Iceoryx2Actuator::connect(cfg),
        Err(pace_drivers::ipc::ConnectError::NoActuator { .. })
    ));
}
