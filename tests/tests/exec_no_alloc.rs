//! No allocation on the execution thread after start-up: a counting global allocator
//! counts every allocation the execution thread makes between the end of its start-up
//! and its last cycle, over whole episodes (pipelined thinking, deadline cuts, a failed
//! action and the misprediction it causes, invalid proposals, and open-loop episodes
//! whose plan ends them) against the synthetic server and the simulated actuator, in
//! process and as an external actuator over iceoryx2 (served by a thread of this
//! process: the execution thread's commands, acknowledgement waits and `ppoll` waits
//! for an action's end are counted).
//!
//! The one allocation that remains is upstream: iceoryx2 0.10 allocates a small shared
//! state per loaned sample (`Publisher::loan_uninit` -> `ChunkMutSharedState::new`), so
//! every published grant, step record or actuator command costs exactly one allocation.
//! The test pins that down: allocations == samples published by the cycles. Anything our
//! code allocated would break the equality.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use pace_drivers::alloc_count::{self, CountingAllocator};
use pace_executive::config::MethodConfig;
use pace_executive::episode::synthetic_server;
use pace_executive::run::exec::ExecPhase;
use pace_executive::run::{ActuatorChoice, RunSpec, run_episode};
use pace_sim::Problem;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

static PUBLISHED: AtomicU64 = AtomicU64::new(0);
/// Allocations of the execution threads between their start-up and their last cycle.
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

fn hook(p: ExecPhase) {
    match p {
        ExecPhase::Started => alloc_count::arm(),
        ExecPhase::Ended { published } => {
            ALLOCATIONS.fetch_add(alloc_count::disarm(), Ordering::Relaxed);
            PUBLISHED.fetch_add(published, Ordering::Relaxed);
        }
    }
}

#[test]
fn the_execution_thread_allocates_only_inside_iceoryx2_publication() {
    let mut steps = 0;
    let mut mispredictions = 0;
    let mut open_loop_ends = Vec::new();
    let mut external_steps = 0;
    for (task, seed, method, external) in [
        ("synchronous/0_cheese_sandwich", 42, "pace", false),
        ("synchronous/3_burger", 84, "pace", false),
        // Open loop: the plan lives on the reasoning side; its end (plan invalid, with
        // the action text as detail, or plan exhausted) allocates nothing here either.
        ("synchronous/0_cheese_sandwich", 42, "io-think", false),
        ("synchronous/3_burger", 84, "io", false),
        ("synchronous/0_cheese_sandwich", 42, "pace", true),
    ] {
        let problem = Problem::load_instance(task, Some(seed)).unwrap();
        let scale = 0.01;
        let (_server, server_cfg) = synthetic_server(&problem, seed, 150.0, scale).unwrap();
        let mut spec = RunSpec::new(
            Arc::new(problem),
            MethodConfig::preset(method).unwrap(),
            server_cfg,
        );
        spec.time_scale = scale;
        let faults = pace_drivers::timeline::FaultPlan::fail_steps(&[2]).unwrap();
        let server = external.then(|| ExternalActuator::start(task, seed, scale, faults.clone()));
        spec.actuator = match &server {
            Some(a) => ActuatorChoice::External {
                prefix: a.prefix.clone(),
                connect_timeout: std::time::Duration::from_secs(10),
                recovery: std::time::Duration::ZERO,
            },
            None => ActuatorChoice::Simulated(faults),
        };
        spec.exec_hook = Some(hook);
        let s = run_episode(&spec).expect("episode");
        drop(server);
        if external {
            external_steps += s.steps;
        }
        steps += s.steps;
        mispredictions += s.mispredictions;
        if method != "pace" {
            open_loop_ends.push(s.end);
        }
    }
    use pace_executive::events::EndReason;
    assert!(
        open_loop_ends
            .iter()
            .all(|e| matches!(e, EndReason::PlanInvalid | EndReason::PlanExhausted)),
        "{open_loop_ends:?}"
    );
    assert!(steps >= 10, "too short to mean anything: {steps} steps");
    assert!(
        external_steps >= 3,
        "the external episode ran {external_steps} steps"
    );
    assert!(mispredictions >= 1, "the failed step should mispredict");
    let allocs = ALLOCATIONS.load(Ordering::Relaxed);
    let published = PUBLISHED.load(Ordering::Relaxed);
    assert!(published > 0);
    assert_eq!(
        allocs, published,
        "allocations on the execution thread after start-up ({allocs}) != samples it published ({published}, one upstream iceoryx2 allocation each)"
    );
}

/// A simulated actuator served over iceoryx2 by a thread of this process.
struct ExternalActuator {
    prefix: String,
    stop: Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ExternalActuator {
    fn start(task: &str, seed: u64, scale: f64, faults: pace_drivers::timeline::FaultPlan) -> Self {
        use pace_drivers::ipc::{ActuatorServer, ServerConfig};
        use pace_drivers::timeline::{TimeModel, TimelineConfig};
        let prefix = format!("pace-tests-noalloc-{}", std::process::id());
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let world = pace_drivers::world::SimWorld::load(task, Some(seed)).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let (p, st) = (prefix.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let initial = world.initial_state();
            let sim = pace_drivers::sim::SimActuator::new(
                world,
                initial,
                pace_drivers::time::MonotonicClock,
                TimelineConfig {
                    model: TimeModel::scaled(scale),
                    faults,
                    ..TimelineConfig::default()
                },
            );
            let mut server = ActuatorServer::new(sim, ServerConfig::new(&p)).unwrap();
            tx.send(()).unwrap();
            server.run(&st).unwrap();
        });
        rx.recv().unwrap();
        ExternalActuator {
            prefix,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for ExternalActuator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
