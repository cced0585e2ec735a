//! No allocation on the cycle: a counting global allocator counts every allocation made by
//! the execution thread after start-up while the cycle runs the simulated actuator
//! (thousands of cycles, several actions, an injected failure, duration noise), and the
//! tests assert the count is zero.
//!
//! Two worlds: a small non-allocating world of this file, which isolates everything this
//! crate runs on the cycle (engine, histogram, timeline, noise, faults, records), and the
//! real `pace-sim` world over a whole Robotouille plan (`Problem::step`, goal test
//! included, runs on fixed-size buffers).
//!
//! The iceoryx2 actuator is checked too: `poll` (drain the state messages, liveness) never
//! allocates; `submit` / `cancel` allocate once per command inside iceoryx2 (ignored test
//! below says where).

use std::ops::ControlFlow;
use std::sync::atomic::Ordering;

use pace_drivers::alloc_count::{self, CountingAllocator};
use pace_drivers::api::{
    ActionCategory, ActionCommand, ActionId, Actuator, ActuatorStatus, WorldFingerprint,
};
use pace_drivers::cycle::CycleEngine;
use pace_drivers::sim::{SimActuator, World, WorldApplyError};
use pace_drivers::time::{Clock, MockClock, MonotonicClock, Nanos};
use pace_drivers::timeline::{DurationNoise, FaultPlan, TimeModel, TimelineConfig};
use pace_drivers::world::{SimWorld, command_for};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

struct Run {
    cycles: u64,
    actions_done: usize,
    failures: usize,
    allocations: u64,
}

/// Runs the plan through the cycle on `clock`, counting allocations between arm and disarm.
fn run_plan<C: Clock + Clone>(clock: C, time_scale: f64, max_cycles: u64) -> Run {
    let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let p = world.problem().clone();
    let model = TimeModel::scaled(time_scale);
    let plan = pace_sim::plan::astar(&p, &p.initial_state(), &Default::default()).unwrap();
    // Step 1 fails once and is retried: the command list is built before start-up.
    let mut commands: Vec<ActionCommand> = Vec::new();
    let mut step = 0u32;
    for (i, a) in plan.actions.iter().enumerate() {
        commands.push(command_for(&p, step, a, &model));
        step += 1;
        if i == 1 {
            commands.push(command_for(&p, step, a, &model));
            step += 1;
        }
    }
    let initial = world.initial_state();
    let mut act = SimActuator::new(
        world,
        initial,
        clock.clone(),
        TimelineConfig {
            model,
            noise: DurationNoise {
                sigma: 0.1,
                min_factor: 0.5,
            },
            faults: FaultPlan::fail_steps(&[1]).unwrap(),
            seed: 7,
        },
    );
    let mut engine = CycleEngine::new(clock, Nanos::from_millis(1)).unwrap();
    let mut next = 0usize;
    let mut failures = 0usize;
    let mut done = 0usize;

    alloc_count::arm();
    engine.run_for(max_cycles, |_tick| {
        let st = act.poll().unwrap();
        if let ActuatorStatus::Done { outcome, .. } = st
            && done < next
        {
            done += 1;
            if !outcome.is_success() {
                failures += 1;
            }
        }
        if st.is_ready() {
            if next == commands.len() {
                return ControlFlow::Break(());
            }
            act.submit(&commands[next]).unwrap();
            next += 1;
        }
        ControlFlow::Continue(())
    });
    let allocations = alloc_count::disarm();
    assert!(p.is_goal(act.world_state()), "the plan reached the goal");
    Run {
        cycles: engine.stats().cycles,
        actions_done: done,
        failures,
        allocations,
    }
}

/// A world of `N` stations on a line: action id `k` moves the robot to station `k`
/// (valid if it is a different station); the category is taken from the command. Its state
/// is a fixed array: nothing allocates.
struct LineWorld;

#[derive(Debug, Clone, Copy, PartialEq)]
struct LineState {
    at: u64,
    visits: [u32; 8],
}

impl World for LineWorld {
    type State = LineState;
    type Action = (u64, ActionCategory);
    fn resolve(&self, s: &LineState, cmd: &ActionCommand) -> Option<Self::Action> {
        (cmd.action.0 < 8 && cmd.action.0 != s.at).then_some((cmd.action.0, cmd.category))
    }
    fn category(&self, a: &Self::Action) -> ActionCategory {
        a.1
    }
    fn apply(&self, s: &mut LineState, a: &Self::Action) -> Result<(), WorldApplyError> {
        s.at = a.0;
        s.visits[a.0 as usize] += 1;
        Ok(())
    }
    fn fingerprint(&self, s: &LineState) -> WorldFingerprint {
        WorldFingerprint(s.at ^ (u64::from(s.visits.iter().sum::<u32>()) << 8))
    }
}

#[test]
fn the_cycle_with_the_simulated_actuator_never_allocates() {
    let (clock, handle) = MockClock::mock();
    handle.set_wake_latency(Nanos::from_micros(20));
    let model = TimeModel::scaled(0.1);
    let cats = ActionCategory::ALL;
    let commands: Vec<ActionCommand> = (0..40u32)
        .map(|i| {
            let c = cats[i as usize % cats.len()];
            ActionCommand::new(
                i,
                ActionId(u64::from(i % 7) + 1),
                "go",
                c,
                model.duration(c),
            )
        })
        .collect();
    let mut act = SimActuator::new(
        LineWorld,
        LineState {
            at: 0,
            visits: [0; 8],
        },
        clock.clone(),
        TimelineConfig {
            model,
            noise: DurationNoise {
                sigma: 0.1,
                min_factor: 0.5,
            },
            faults: FaultPlan {
                fail_probability: 0.2,
                ..FaultPlan::fail_steps(&[3]).unwrap()
            },
            seed: 9,
        },
    );
    let mut engine = CycleEngine::new(clock, Nanos::from_millis(1)).unwrap();
    let (mut next, mut done, mut failures, mut busy) = (0usize, 0usize, 0usize, 0usize);
    alloc_count::arm();
    engine.run_for(10_000_000, |tick| {
        if tick.index % 997 == 0 {
            // An occasional overrun: the body takes 2.5 periods.
            handle.advance(Nanos::from_micros(2_500));
        }
        let st = act.poll().unwrap();
        if let ActuatorStatus::Done { outcome, .. } = st
            && done < next
        {
            done += 1;
            failures += usize::from(!outcome.is_success());
        }
        if st.is_ready() {
            if next == commands.len() {
                return ControlFlow::Break(());
            }
            // Each command is submitted twice: the second is rejected as busy.
            act.submit(&commands[next]).unwrap();
            busy += usize::from(matches!(
                act.submit(&commands[next]),
                Err(pace_drivers::api::SubmitError::Busy { .. })
            ));
            next += 1;
        }
        ControlFlow::Continue(())
    });
    let allocations = alloc_count::disarm();
    let stats = engine.stats();
    assert!(stats.cycles > 10_000, "{} cycles", stats.cycles);
    assert!(stats.missed > 0);
    assert_eq!(done, 40);
    assert!(failures >= 1);
    assert_eq!(act.end_jitter().count() as usize, 40);
    assert_eq!(busy, 40, "every second submit is rejected as busy");
    assert_eq!(allocations, 0, "allocations on the cycle after start-up");
}

#[test]
fn the_cycle_with_the_pace_sim_world_never_allocates() {
    // Mock clock: every sleep jumps to the deadline (+ 20 us), thousands of cycles at once.
    let (clock, handle) = MockClock::mock();
    handle.set_wake_latency(Nanos::from_micros(20));
    let r = run_plan(clock, 0.2, 1_000_000);
    assert!(r.cycles > 5_000, "{} cycles", r.cycles);
    assert_eq!(r.actions_done, 8);
    assert_eq!(r.failures, 1);
    assert_eq!(r.allocations, 0, "allocations on the cycle after start-up");
}

#[test]
fn the_real_clock_cycle_with_the_pace_sim_world_never_allocates() {
    let r = run_plan(MonotonicClock, 0.01, 1_000_000);
    assert!(r.cycles > 100, "{} cycles", r.cycles);
    assert_eq!(r.actions_done, 8);
    assert_eq!(r.allocations, 0, "allocations on the cycle after start-up");
}

#[test]
fn the_counter_does_count() {
    // The instrument itself works: an allocation while armed is seen.
    alloc_count::arm();
    let v: Vec<u8> = Vec::with_capacity(16);
    std::hint::black_box(&v);
    let n = alloc_count::disarm();
    drop(v);
    assert!(n >= 1);
    // Another thread's allocations are not this thread's count.
    alloc_count::arm();
    std::thread::spawn(|| std::hint::black_box(vec![0u8; 64]))
        .join()
        .unwrap();
    // Spawning allocates on this thread too; the child's 64-byte vector must not be
    // among them: count the same spawn with a child that allocates nothing.
    let with_child_alloc = alloc_count::disarm();
    alloc_count::arm();
    std::thread::spawn(|| std::hint::black_box(0u8))
        .join()
        .unwrap();
    let without = alloc_count::disarm();
    assert_eq!(with_child_alloc, without);
}

#[test]
fn polling_the_iceoryx2_actuator_never_allocates() {
    iceoryx2_on_the_cycle(false);
}

/// iceoryx2 0.10 allocates one small `Arc` (`Rc` for `ipc::Service`) per loaned sample
/// (`Publisher::loan_uninit` -> `ChunkMutSharedState::new`), so every command sent costs one
/// allocation. Upstream behaviour, not fixable in this crate short of bypassing the
/// publisher's loan; this test holds it to exactly that (one per command sent, nothing
/// else), so any other allocation on the command path fails it.
#[test]
fn iceoryx2_submit_and_cancel_allocate_only_the_upstream_sample_arc() {
    iceoryx2_on_the_cycle(true);
}

fn iceoryx2_on_the_cycle(with_commands: bool) {
    use pace_drivers::ipc::{ActuatorServer, Iceoryx2Actuator, ServerConfig};
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    let prefix = format!("pace-test-noalloc-{}-{with_commands}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let (st, pf) = (stop.clone(), prefix.clone());
    let server = std::thread::spawn(move || {
        let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
        let initial = world.initial_state();
        let sim = SimActuator::new(world, initial, MonotonicClock, TimelineConfig::default());
        let mut s = ActuatorServer::new(sim, ServerConfig::new(&pf)).unwrap();
        tx.send(()).unwrap();
        s.run(&st).unwrap();
    });
    rx.recv().unwrap();
    let mut a =
        Iceoryx2Actuator::connect(pace_drivers::conformance::relaxed_client_config(&prefix))
            .unwrap();
    let mut engine = CycleEngine::new(MonotonicClock, Nanos::from_millis(1)).unwrap();
    // Warm-up outside the counted window.
    engine.run_for(20, |_| {
        a.poll().unwrap();
        ControlFlow::Continue(())
    });
    alloc_count::arm();
    // 300 cycles: about 30 heartbeats received and drained.
    engine.run_for(300, |_| {
        a.poll().unwrap();
        ControlFlow::Continue(())
    });
    let n = alloc_count::disarm();
    if !with_commands {
        stop.store(true, Ordering::Relaxed);
        server.join().unwrap();
        assert!(
            a.last_message().unwrap().seq > 10,
            "heartbeats were received"
        );
        assert_eq!(n, 0, "allocations while polling the iceoryx2 actuator");
        return;
    }
    // Submit and cancel (a round trip each) from the cycle: commands built beforehand.
    let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let p = world.problem().clone();
    let first = p.valid_actions(&world.initial_state())[0];
    let cmds: Vec<ActionCommand> = (0..50)
        .map(|i| command_for(&p, i, &first, &TimeModel::default()))
        .collect();
    a.submit(&cmds[0]).unwrap();
    a.cancel(0).unwrap();
    alloc_count::arm();
    let mut i = 1;
    let mut sent = 0u64;
    engine.run_for(49, |_| {
        a.submit(&cmds[i]).unwrap();
        a.cancel(i as u32).unwrap();
        sent += 2;
        i += 1;
        ControlFlow::Continue(())
    });
    let n_commands = alloc_count::disarm();
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap();
    assert_eq!(n, 0, "allocations while polling the iceoryx2 actuator");
    assert_eq!(sent, 98);
    assert_eq!(
        n_commands, sent,
        "allocations in iceoryx2 submit / cancel round trips: one upstream Arc per command sent"
    );
}
