//! Cycle wake-up latency of the `pace-drivers` cycle engine, to compare with `cyclictest`
//! run the same way (`cyclictest -m -p <prio> -i <interval> -a <core> -t 1`).
//!
//! The measured thread is pinned, `SCHED_FIFO` and `mlockall`ed (policy Warn: degraded
//! settings are reported, not fatal). With `--with-actuator` every cycle also polls the
//! simulated actuator running a Robotouille plan on repeat (what the execution thread does).
//!
//! ```text
//! drivers_jitter [--secs 30] [--interval-us 1000] [--prio 80] [--core 0] [--with-actuator]
//!                [--no-dma-latency] [--label idle]
//! ```
//! Prints the machine facts and one JSON line with the figures.

use std::ops::ControlFlow;

use pace_drivers::api::Actuator;
use pace_drivers::cycle::{CycleConfig, spawn_cycle_thread};
use pace_drivers::rt::{MachineFacts, RtConfig, RtPolicy};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{MonotonicClock, Nanos};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::{SimWorld, command_for};

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let secs: f64 = arg(&args, "--secs", 30.0);
    let interval_us: u64 = arg(&args, "--interval-us", 1000);
    let prio: i32 = arg(&args, "--prio", 80);
    let core: usize = arg(&args, "--core", 0);
    let label: String = arg(&args, "--label", "run".to_owned());
    let with_actuator = args.iter().any(|a| a == "--with-actuator");

    let facts = MachineFacts::read();
    println!("machine: {facts}");
    // Like cyclictest: hold /dev/cpu_dma_latency at 0 us while measuring (--no-dma-latency
    // to measure without).
    let _dma = (!args.iter().any(|a| a == "--no-dma-latency"))
        .then(|| pace_drivers::rt::hold_cpu_dma_latency(0))
        .flatten();
    println!("cpu_dma_latency held at 0 us: {}", _dma.is_some());

    let cfg = CycleConfig {
        period: Nanos::from_micros(interval_us),
        rt: RtConfig::all(RtPolicy::Warn, core, prio),
    };
    let cycles_wanted = (secs * 1e6 / interval_us as f64) as u64;

    // Built before the thread starts: the world, the plan's commands.
    let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let p = world.problem().clone();
    let model = TimeModel::scaled(0.01);
    let plan = pace_sim::plan::astar(&p, &p.initial_state(), &Default::default()).unwrap();
    let commands: Vec<_> = plan
        .actions
        .iter()
        .enumerate()
        .map(|(i, a)| command_for(&p, i as u32, a, &model))
        .collect();

    let th = spawn_cycle_thread(
        "drivers-jitter",
        cfg,
        MonotonicClock,
        move || {
            let initial = world.initial_state();
            let sim = SimActuator::new(
                world.clone(),
                initial,
                MonotonicClock,
                TimelineConfig {
                    model,
                    ..TimelineConfig::default()
                },
            );
            (sim, world, 0usize, 0u64)
        },
        move |(sim, world, next, n), _tick| {
            if with_actuator {
                let st = sim.poll().unwrap();
                if st.is_ready() {
                    if *next == commands.len() {
                        // Start the plan over from the initial state (this allocates, in
                        // the body of one cycle every few hundred ms; the wake-up latency
                        // measured is that of the next cycles).
                        *sim = SimActuator::new(
                            world.clone(),
                            world.initial_state(),
                            MonotonicClock,
                            TimelineConfig {
                                model,
                                ..TimelineConfig::default()
                            },
                        );
                        *next = 0;
                    }
                    let _ = sim.submit(&commands[*next]);
                    *next += 1;
                }
            }
            *n += 1;
            if *n >= cycles_wanted {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        },
    )
    .expect("spawn the cycle thread");
    let (state, stats, report) = th.join().expect("cycle thread");
    let l = stats.latency;
    println!("rt: {report:?}");
    println!(
        "pace-drivers cycle [{label}] interval {interval_us} us prio {prio} core {core}{}: {l}, missed {} overruns {}",
        if with_actuator { " +actuator" } else { "" },
        stats.missed,
        stats.overruns
    );
    println!(
        "{{\"bench\":\"drivers_jitter\",\"label\":\"{label}\",\"interval_us\":{interval_us},\"prio\":{prio},\"core\":{core},\"with_actuator\":{with_actuator},\"cycles\":{},\"missed\":{},\"overruns\":{},\"min_us\":{:.1},\"mean_us\":{:.1},\"p50_us\":{:.1},\"p90_us\":{:.1},\"p99_us\":{:.1},\"p999_us\":{:.1},\"max_us\":{:.1},\"actions\":{},\"rt_degraded\":{},\"kernel\":\"{}\",\"preemption\":\"{}\",\"cores\":{}}}",
        stats.cycles,
        stats.missed,
        stats.overruns,
        l.min.as_micros_f64(),
        l.mean.as_micros_f64(),
        l.p50.as_micros_f64(),
        l.p90.as_micros_f64(),
        l.p99.as_micros_f64(),
        l.p999.as_micros_f64(),
        l.max.as_micros_f64(),
        state.0.completed(),
        report.degraded(),
        facts.kernel,
        facts.preemption,
        facts.cores
    );
}
