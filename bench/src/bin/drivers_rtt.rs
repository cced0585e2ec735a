//! iceoryx2 command -> state round trip of the actuator protocol: `submit` (execute,
//! acknowledged by the state that says "running") and `cancel` (acknowledged by "done /
//! cancelled"), between two pinned threads of one process and between two processes.
//!
//! ```text
//! drivers_rtt [--iters 5000] [--prio 80] [--mode threads|processes|lost|all] [--kills 20]
//! drivers_rtt --serve PREFIX [--prio 80]      # the actuator side (started by the above)
//! ```
//! Client on core 0, actuator on core 1, both `SCHED_FIFO` (policy Warn). Mode `lost`
//! measures how long the executive side (default liveness timeout) takes to report `Lost`
//! after the actuator process is killed with SIGKILL. Prints the machine facts and one JSON
//! line per mode.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use pace_drivers::api::Actuator;
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::ipc::{ActuatorServer, ClientConfig, Iceoryx2Actuator, ServerConfig};
use pace_drivers::rt::{self, MachineFacts, RtConfig, RtPolicy};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MonotonicClock};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::{SimWorld, command_for};

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn server(prefix: &str, prio: i32, stop: &AtomicBool, ready: impl FnOnce()) {
    let report = rt::apply(&RtConfig::all(RtPolicy::Warn, 1, prio)).unwrap();
    if report.degraded() {
        eprintln!("actuator side degraded: {report:?}");
    }
    let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let initial = world.initial_state();
    let sim = SimActuator::new(world, initial, MonotonicClock, TimelineConfig::default());
    let mut s = ActuatorServer::new(sim, ServerConfig::new(prefix)).unwrap();
    ready();
    s.run(stop).unwrap();
}

fn client(prefix: &str, iters: u32, prio: i32) -> (LatencyHistogram, LatencyHistogram) {
    let report = rt::apply(&RtConfig::all(RtPolicy::Warn, 0, prio)).unwrap();
    if report.degraded() {
        eprintln!("client side degraded: {report:?}");
    }
    let mut a = Iceoryx2Actuator::connect(ClientConfig::new(prefix)).unwrap();
    let world = SimWorld::load("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let p = world.problem().clone();
    let first = p.valid_actions(&world.initial_state())[0];
    let clock = MonotonicClock;
    let mut submit = LatencyHistogram::new();
    let mut cancel = LatencyHistogram::new();
    for i in 0..(iters + 100) {
        let cmd = command_for(&p, i, &first, &TimeModel::default());
        let t0 = clock.now();
        a.submit(&cmd).expect("submit");
        let t1 = clock.now();
        a.cancel(i).expect("cancel");
        let t2 = clock.now();
        if i >= 100 {
            // The first 100 round trips warm up caches and connections.
            submit.record(t1 - t0);
            cancel.record(t2 - t1);
        }
    }
    (submit, cancel)
}

fn report(mode: &str, facts: &MachineFacts, submit: &LatencyHistogram, cancel: &LatencyHistogram) {
    let mut all = submit.clone();
    all.merge(cancel);
    let s = all.summary();
    println!("iceoryx2 round trip [{mode}] submit: {}", submit.summary());
    println!("iceoryx2 round trip [{mode}] cancel: {}", cancel.summary());
    println!(
        "{{\"bench\":\"drivers_rtt\",\"mode\":\"{mode}\",\"n\":{},\"p50_us\":{:.1},\"p90_us\":{:.1},\"p99_us\":{:.1},\"p999_us\":{:.1},\"max_us\":{:.1},\"submit_p50_us\":{:.1},\"submit_p99_us\":{:.1},\"cancel_p50_us\":{:.1},\"cancel_p99_us\":{:.1},\"kernel\":\"{}\",\"preemption\":\"{}\",\"cores\":{}}}",
        s.count,
        s.p50.as_micros_f64(),
        s.p90.as_micros_f64(),
        s.p99.as_micros_f64(),
        s.p999.as_micros_f64(),
        s.max.as_micros_f64(),
        submit.percentile(0.5).as_micros_f64(),
        submit.percentile(0.99).as_micros_f64(),
        cancel.percentile(0.5).as_micros_f64(),
        cancel.percentile(0.99).as_micros_f64(),
        facts.kernel,
        facts.preemption,
        facts.cores
    );
}

fn main() {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let args: Vec<String> = std::env::args().collect();
    let prio: i32 = arg(&args, "--prio", 80);
    if let Some(prefix) = args
        .iter()
        .position(|a| a == "--serve")
        .and_then(|i| args.get(i + 1))
    {
        let stop = AtomicBool::new(false);
        server(prefix, prio, &stop, || println!("ready"));
        return;
    }
    let iters: u32 = arg(&args, "--iters", 5000);
    let mode: String = arg(&args, "--mode", "all".to_owned());
    let kills: u32 = arg(&args, "--kills", 20);
    let facts = MachineFacts::read();
    println!("machine: {facts}");

    if mode == "threads" || mode == "all" {
        let prefix = format!("pace-bench-rtt-threads-{}", std::process::id());
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = std::sync::mpsc::channel();
        let st = stop.clone();
        let pf = prefix.clone();
        let h = std::thread::spawn(move || server(&pf, prio, &st, || tx.send(()).unwrap()));
        rx.recv().unwrap();
        let pf = prefix.clone();
        let (submit, cancel) = std::thread::spawn(move || client(&pf, iters, prio))
            .join()
            .unwrap();
        stop.store(true, Ordering::Relaxed);
        h.join().unwrap();
        report("threads", &facts, &submit, &cancel);
    }
    if mode == "processes" || mode == "all" {
        let prefix = format!("pace-bench-rtt-procs-{}", std::process::id());
        let mut child = spawn_server(&prefix, prio);
        let pf = prefix.clone();
        let (submit, cancel) = std::thread::spawn(move || client(&pf, iters, prio))
            .join()
            .unwrap();
        let _ = child.kill();
        let _ = child.wait();
        report("processes", &facts, &submit, &cancel);
    }
    if mode == "lost" || mode == "all" {
        lost(&facts, kills, prio);
    }
}

fn spawn_server(prefix: &str, prio: i32) -> std::process::Child {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--serve", prefix, "--prio", &prio.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.starts_with("ready"), "{line:?}");
    child
}

/// SIGKILL -> `Lost` detection time under the default client configuration.
fn lost(facts: &MachineFacts, kills: u32, prio: i32) {
    let clock = MonotonicClock;
    let mut h = LatencyHistogram::new();
    let mut timeout = pace_drivers::time::Nanos::ZERO;
    for k in 0..kills {
        let prefix = format!("pace-bench-lost-{}-{k}", std::process::id());
        let mut child = spawn_server(&prefix, prio);
        let detection = std::thread::spawn(move || {
            let _ = rt::apply(&RtConfig::all(RtPolicy::Warn, 0, prio));
            let cfg = ClientConfig::new(&prefix);
            let t = cfg.liveness_timeout;
            let mut a = Iceoryx2Actuator::connect(cfg).unwrap();
            // Poll at 1 kHz like the execution cycle, for a while, then kill.
            for _ in 0..50 {
                assert!(a.poll().unwrap().is_ready());
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let killed = clock.now();
            child.kill().unwrap();
            let since = loop {
                if let pace_drivers::api::ActuatorStatus::Lost { since } = a.poll().unwrap() {
                    break since;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            };
            let _ = child.wait();
            (since - killed, t)
        })
        .join()
        .unwrap();
        h.record(detection.0);
        timeout = detection.1;
    }
    let s = h.summary();
    println!("kill -9 -> Lost detection (liveness timeout {timeout}, 1 kHz polling): {s}");
    println!(
        "{{\"bench\":\"drivers_lost\",\"n\":{},\"liveness_timeout_ms\":{:.1},\"min_ms\":{:.2},\"p50_ms\":{:.2},\"max_ms\":{:.2},\"kernel\":\"{}\",\"preemption\":\"{}\",\"cores\":{}}}",
        s.count,
        timeout.as_micros_f64() / 1e3,
        s.min.as_micros_f64() / 1e3,
        s.p50.as_micros_f64() / 1e3,
        s.max.as_micros_f64() / 1e3,
        facts.kernel,
        facts.preemption,
        facts.cores
    );
}
