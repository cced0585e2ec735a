//! No allocation on the execution thread after start-up: a counting global allocator
//! counts every allocation the execution thread makes between the end of its start-up
//! and its last cycle, over whole episodes (pipelined thinking, deadline cuts, a failed
//! action and the misprediction it causes, invalid proposals, and open-loop episodes
//! whose plan ends them) against the synthetic server and the simulated actuator.
//!
//! The one allocation that remains is upstream: iceoryx2 0.10 allocates a small shared
//! state per loaned sample (`Publisher::loan_uninit` -> `ChunkMutSharedState::new`), so
//! every published grant or step record costs exactly one allocation. The test pins that
//! down: allocations == samples published by the cycles. Anything our code allocated
//! would break the equality.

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
    for (task, seed, method) in [
        ("synchronous/0_cheese_sandwich", 42, "pace"),
        ("synchronous/3_burger", 84, "pace"),
        // Open loop: the plan lives on the reasoning side; its end (plan invalid, with
        // the action text as detail, or plan exhausted) allocates nothing here either.
        ("synchronous/0_cheese_sandwich", 42, "io-think"),
        ("synchronous/3_burger", 84, "io"),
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
        spec.actuator =
            ActuatorChoice::Simulated(pace_drivers::timeline::FaultPlan::fail_steps(&[2]).unwrap());
        spec.exec_hook = Some(hook);
        let s = run_episode(&spec).expect("episode");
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
    assert!(mispredictions >= 1, "the failed step should mispredict");
    let allocs = ALLOCATIONS.load(Ordering::Relaxed);
    let published = PUBLISHED.load(Ordering::Relaxed);
    assert!(published > 0);
    assert_eq!(
        allocs, published,
        "allocations on the execution thread after start-up ({allocs}) != samples it published ({published}, one upstream iceoryx2 allocation each)"
    );
}
