//! The actuator protocol (`drivers/PROTOCOL.md`) message by message over real iceoryx2
//! services: a hand-made executive or actuator on one side, the crate's own on the other.
//! Each test is one promise of the protocol document.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use pace_drivers::api::{Actuator, ActuatorStatus, FailureReason, Outcome, WorldFingerprint};
use pace_drivers::ipc::{
    ActuatorServer, ClientConfig, Iceoryx2Actuator, ServeStats, ServerConfig, Svc, open_endpoints,
};
use pace_drivers::protocol::{
    ACK_ACCEPTED, ACK_MALFORMED, ACK_NOT_RUNNING, CMD_EXECUTE, CommandMsg, ST_RUNNING, StateMsg,
};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MockClock, MonotonicClock, Nanos};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::command_for;

/// An `ActuatorServer` over the simulated actuator in a thread, at `scale`.
struct ServerThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<ServeStats>>,
}

impl ServerThread {
    fn start(prefix: &str, scale: f64) -> Self {
        let prefix = prefix.to_owned();
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = std::sync::mpsc::channel();
        let st = stop.clone();
        let handle = std::thread::spawn(move || {
            let w = common::world();
            let initial = w.initial_state();
            let sim = SimActuator::new(
                w,
                initial,
                MonotonicClock,
                TimelineConfig {
                    model: TimeModel::scaled(scale),
                    ..TimelineConfig::default()
                },
            );
            let mut server = ActuatorServer::new(sim, ServerConfig::new(&prefix)).unwrap();
            tx.send(()).unwrap();
            server.run(&st).unwrap()
        });
        rx.recv().unwrap();
        ServerThread {
            stop,
            handle: Some(handle),
        }
    }

    /// Stops the server and returns its counters.
    fn stop(mut self) -> ServeStats {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

impl Drop for ServerThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// A hand-made executive: publishes raw `CommandMsg`s and reads raw `StateMsg`s.
struct RawExecutive {
    commands: Publisher<Svc, CommandMsg, ()>,
    wake: Notifier<Svc>,
    states: Subscriber<Svc, StateMsg, ()>,
}

impl RawExecutive {
    fn open(prefix: &str) -> Self {
        let ep = open_endpoints(prefix, "raw-executive").unwrap();
        RawExecutive {
            commands: ep.command.publisher_builder().create().unwrap(),
            wake: ep.command_event.notifier_builder().create().unwrap(),
            states: ep.state.subscriber_builder().create().unwrap(),
        }
    }

    fn send(&self, msg: CommandMsg) {
        self.commands.send_copy(msg).unwrap();
        self.wake.notify().unwrap();
    }

    /// The first state message that acknowledges `seq` (a hang guard of 10 s only).
    fn ack_of(&self, seq: u64) -> StateMsg {
        let guard = Instant::now() + Duration::from_secs(10);
        loop {
            while let Some(sample) = self.states.receive().unwrap() {
                if sample.ack_seq == seq {
                    return *sample;
                }
            }
            assert!(Instant::now() < guard, "command {seq} never acknowledged");
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

fn a_valid_command(step: u32) -> pace_drivers::api::ActionCommand {
    let w = common::world();
    let p = w.problem();
    let act = p.valid_actions(&w.initial_state())[0];
    command_for(p, step, &act, &TimeModel::scaled(common::TIME_SCALE))
}

#[test]
fn a_malformed_command_is_acknowledged_as_malformed_and_the_actuator_goes_on() {
    let prefix = common::unique_prefix("wire-malformed");
    let server = ServerThread::start(&prefix, common::TIME_SCALE);
    let exec = RawExecutive::open(&prefix);

    // An unknown kind.
    let mut unknown = CommandMsg::cancel(1, 0);
    unknown.kind = 9;
    exec.send(unknown);
    assert_eq!(exec.ack_of(1).ack, ACK_MALFORMED);
    // An execute and a cancel of another protocol version.
    let mut v2 = CommandMsg::execute(2, &a_valid_command(0));
    v2.version = 2;
    exec.send(v2);
    assert_eq!(exec.ack_of(2).ack, ACK_MALFORMED);
    let mut v2_cancel = CommandMsg::cancel(3, 0);
    v2_cancel.version = 2;
    exec.send(v2_cancel);
    assert_eq!(exec.ack_of(3).ack, ACK_MALFORMED);
    // An unknown action category.
    let mut category = CommandMsg::execute(4, &a_valid_command(0));
    category.category = 77;
    exec.send(category);
    assert_eq!(exec.ack_of(4).ack, ACK_MALFORMED);
    // Nothing of that ran; a well-formed command is accepted afterwards.
    let ok = CommandMsg::execute(5, &a_valid_command(0));
    assert_eq!(ok.kind, CMD_EXECUTE);
    exec.send(ok);
    let ack = exec.ack_of(5);
    assert_eq!(ack.ack, ACK_ACCEPTED);
    assert_eq!((ack.status, ack.step), (ST_RUNNING, 0));
    let stats = server.stop();
    assert_eq!(stats.malformed, 4);
    assert_eq!(stats.commands, 5);
}

#[test]
fn deadline_ns_stops_a_running_action_as_deadline_exceeded() {
    let prefix = common::unique_prefix("wire-deadline");
    // At scale 1 the first action (a move) takes 3 s.
    let server = ServerThread::start(&prefix, 1.0);
    let mut cfg = ClientConfig::new(&prefix);
    cfg.ack_timeout = Nanos::from_secs(2);
    cfg.liveness_timeout = Nanos::from_secs(2);
    let mut a = Iceoryx2Actuator::connect(cfg).unwrap();
    let w = common::world();
    let before = WorldFingerprint(w.initial_state().fingerprint());
    let p = w.problem();
    let act = p.valid_actions(&w.initial_state())[0];
    let deadline = MonotonicClock.now() + Nanos::from_millis(100);
    let cmd = command_for(p, 0, &act, &TimeModel::default()).with_deadline(deadline);
    let acc = a.submit(&cmd).expect("accepted: the deadline is ahead");
    // The 3 s action is scheduled to stop at the deadline, 100 ms away.
    assert_eq!(acc.expected_end, deadline);
    match common::wait_done(&mut a, 0) {
        ActuatorStatus::Done {
            outcome,
            end,
            world,
            ..
        } => {
            assert!(
                matches!(
                    outcome,
                    Outcome::Failed {
                        reason: FailureReason::DeadlineExceeded,
                        ..
                    }
                ),
                "{outcome:?}"
            );
            // Stopped at (never before) the deadline; the world is unchanged.
            assert!(end >= deadline, "{end:?} before {deadline:?}");
            assert_eq!(world, before);
        }
        other => panic!("{other:?}"),
    }
    drop(server);
}

#[test]
fn state_messages_of_another_version_are_dropped_and_do_not_count_as_alive() {
    let prefix = common::unique_prefix("wire-version");
    // A hand-made actuator in a thread: good (version 1) idle states until the client has
    // connected, then, one per request, states of version 2 that claim a running step.
    let (send_v2, v2_requests) = std::sync::mpsc::channel::<()>();
    let (sent, v2_sent) = std::sync::mpsc::channel::<()>();
    let connected = Arc::new(AtomicBool::new(false));
    let (ready, actuator_ready) = std::sync::mpsc::channel::<()>();
    let c2 = connected.clone();
    let pf = prefix.clone();
    let actuator = std::thread::spawn(move || {
        let ep = open_endpoints(&pf, "raw-actuator").unwrap();
        let states: Publisher<Svc, StateMsg, ()> = ep.state.publisher_builder().create().unwrap();
        let wake = ep.state_event.notifier_builder().create().unwrap();
        let mut msg = StateMsg::idle(std::process::id(), Nanos::from_millis(10));
        ready.send(()).unwrap();
        while !c2.load(Ordering::Relaxed) {
            msg.seq += 1;
            states.send_copy(msg).unwrap();
            let _ = wake.notify();
            std::thread::sleep(Duration::from_millis(2));
        }
        sent.send(()).unwrap(); // no version-1 state after this one
        msg.version = 2;
        msg.status = ST_RUNNING;
        msg.start_ns = 1;
        msg.expected_end_ns = u64::MAX;
        while v2_requests.recv().is_ok() {
            msg.seq += 1;
            states.send_copy(msg).unwrap();
            let _ = wake.notify();
            sent.send(()).unwrap();
        }
    });
    actuator_ready.recv().unwrap();
    let (clock, handle) = MockClock::mock();
    let mut cfg = ClientConfig::new(&prefix);
    cfg.liveness_timeout = Nanos::from_millis(50);
    let mut a = Iceoryx2Actuator::connect_with_clock(cfg, clock).unwrap();
    connected.store(true, Ordering::Relaxed);
    v2_sent.recv().unwrap();
    // Drains the last version-1 states, at mock time 0.
    assert_eq!(a.poll().unwrap(), ActuatorStatus::Idle);
    for _ in 0..5 {
        send_v2.send(()).unwrap();
        v2_sent.recv().unwrap();
        handle.advance(Nanos::from_millis(10));
        assert_eq!(
            a.poll().unwrap(),
            ActuatorStatus::Idle,
            "a v2 message was read"
        );
    }
    assert_eq!(a.last_message().unwrap().version, 1);
    // 50 ms of mock time with only v2 messages: the actuator is silent, hence lost.
    handle.advance(Nanos(1));
    assert!(matches!(a.poll().unwrap(), ActuatorStatus::Lost { .. }));
    drop(send_v2);
    actuator.join().unwrap();
}

#[test]
fn a_restarted_actuator_never_replays_old_commands() {
    let prefix = common::unique_prefix("wire-replay");
    let exec = RawExecutive::open(&prefix);
    let first = ServerThread::start(&prefix, common::TIME_SCALE);
    exec.send(CommandMsg::execute(1, &a_valid_command(0)));
    assert_eq!(exec.ack_of(1).ack, ACK_ACCEPTED);
    assert_eq!(first.stop().commands, 1);
    // Commands published while no actuator runs, and before that one, must never reach the
    // next actuator (history 0 on the command service).
    exec.send(CommandMsg::execute(2, &a_valid_command(0)));
    exec.send(CommandMsg::cancel(3, 0));
    let second = ServerThread::start(&prefix, common::TIME_SCALE);
    // A marker: iceoryx2 delivers in order, so anything replayed would be handled first.
    exec.send(CommandMsg::cancel(4, 0));
    let ack = exec.ack_of(4);
    assert_eq!(
        ack.ack, ACK_NOT_RUNNING,
        "an old command ran on the new actuator"
    );
    let stats = second.stop();
    assert_eq!(stats.commands, 1, "{stats:?}");
}
