//! Trace loss (executive/TRACE.md): the recorder's subscriber buffers are bounded with
//! safe overflow, so a reader that stalls loses the oldest samples instead of blocking a
//! publisher. A stalled recorder must say so: the sequence gaps counted, a `lost` record
//! before the summary, and `trace_lost` in the summary.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pace_executive::config::MethodConfig;
use pace_executive::episode::synthetic_server;
use pace_executive::run::recorder::Record;
use pace_executive::run::{RunSpec, run_episode};
use pace_sim::Problem;

static STALLED: AtomicBool = AtomicBool::new(false);

/// Stalls the recorder once, for 1.5 s, at the first step record: meanwhile the model
/// streams about 15,000 thinking tokens (a progress sample every 16 of them) into a
/// 64-sample buffer.
fn stall_once(r: &Record) {
    if r.value["kind"] == "step" && !STALLED.swap(true, Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(1500));
    }
}

#[test]
fn a_stalled_recorder_counts_and_reports_what_it_lost() {
    let problem = Problem::load_instance("synchronous/3_burger", Some(84)).unwrap();
    let scale = 0.01;
    let (_server, server_cfg) = synthetic_server(&problem, 84, 150.0, scale).unwrap();
    let mut spec = RunSpec::new(
        Arc::new(problem),
        MethodConfig::preset("react-think").unwrap(),
        server_cfg,
    );
    spec.time_scale = scale;
    let trace = std::env::temp_dir().join(format!("pace-tests-loss-{}.jsonl", std::process::id()));
    spec.trace = Some(trace.clone());
    spec.recorder_hook = Some(stall_once);
    let s = run_episode(&spec).expect("episode");
    let recs = pace_tests::take_trace(&trace);
    assert!(STALLED.load(Ordering::Relaxed), "the stall never happened");
    assert!(s.trace_lost > 0, "nothing lost in a 1.5 s stall: {s:?}");
    // The `lost` record comes right before the summary and carries the same count.
    let n = recs.len();
    assert_eq!(recs[n - 1]["kind"], "summary");
    assert_eq!(recs[n - 1]["trace_lost"], s.trace_lost);
    assert_eq!(recs[n - 2]["kind"], "lost", "{}", recs[n - 2]);
    assert_eq!(recs[n - 2]["count"], s.trace_lost);
    // What was lost is thinking progress (a 64-sample buffer); the step records (256)
    // are all there.
    let steps = recs.iter().filter(|r| r["kind"] == "step").count();
    assert_eq!(steps as u32, s.steps);
}
