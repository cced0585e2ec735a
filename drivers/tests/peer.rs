//! The peer measurements against the real tools: cyclictest and stress-ng (installed with
//! apt by `tests/provision-peer.sh` or on first use).

use pace_drivers::peer::{CyclictestSpec, Load, LoadGenerator, run_cyclictest};
use std::time::Duration;

#[test]
fn cyclictest_runs_and_its_histogram_is_pooled() {
    let spec = CyclictestSpec {
        priority: None,
        core: Some(0),
        interval: Duration::from_micros(1000),
        duration: Duration::from_secs(1),
    };
    let run = run_cyclictest(&spec).expect("cyclictest");
    assert_eq!(run.command, spec.command_line());
    let h = &run.histogram;
    // About one wake-up per millisecond for a second; a loaded machine loses some.
    assert!(h.count() > 100, "{h:?}");
    assert!(h.min() <= h.percentile(0.5));
    assert!(h.percentile(0.5) <= h.percentile(0.99));
    assert!(h.percentile(0.99) <= h.max());
}

#[test]
fn a_load_generator_runs_until_dropped() {
    let mut load = LoadGenerator::start(Load::Cpu).expect("stress-ng");
    let pid = load.pid().expect("a process");
    std::thread::sleep(Duration::from_millis(300));
    assert!(load.is_running(), "stress-ng exited early");
    drop(load);
    // Reaped: no such process (or, after pid reuse, not stress-ng).
    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default();
    assert!(!comm.starts_with("stress-ng"), "still running: {comm}");

    let mut none = LoadGenerator::start(Load::None).unwrap();
    assert_eq!(none.pid(), None);
    assert!(none.is_running());
}
