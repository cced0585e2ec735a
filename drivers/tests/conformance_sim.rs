//! The conformance suite against the in-process simulated actuator (real clock).

mod common;

use pace_drivers::sim::SimActuator;
use pace_drivers::time::MonotonicClock;
use pace_drivers::timeline::{FaultPlan, TimeModel, TimelineConfig};

#[test]
fn simulated_actuator_conforms() {
    let w = common::world();
    let initial = w.initial_state();
    let mut a = SimActuator::new(
        w,
        initial,
        MonotonicClock,
        TimelineConfig {
            model: TimeModel::scaled(common::TIME_SCALE),
            faults: FaultPlan::fail_steps(&[common::FAIL_STEP]).unwrap(),
            ..TimelineConfig::default()
        },
    );
    common::conformance(&mut a);
    // Every action that ran to its end has a record with actual >= scheduled end.
    for r in a.records() {
        if r.outcome != pace_drivers::api::Outcome::Cancelled {
            assert!(r.jitter_ns() >= 0, "{r:?}");
        }
    }
    // Steps 0, 2 (failed), 3 (cancelled), 4 and 5.
    assert_eq!(a.records().count(), 5);
}
