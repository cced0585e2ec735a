//! Actuator-death recovery end to end: an episode on an external `pace actuator` child
//! process with `--actuator-recovery`, the child SIGKILLed mid-episode and restarted
//! under the same prefix. From the trace: the running step is `lost`, nothing is
//! dispatched between `actuator_lost` and `actuator_resumed`, and the episode either
//! resumes (the restarted process's initial world is still the model's) or ends `world
//! diverged` (it is not).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pace_executive::episode::{self, EpisodeOptions};
use pace_tests::Proc;
use serde_json::Value;

/// Set in the child process: the arguments of `pace` (separated by `\x1f`).
const CHILD_ENV: &str = "PACE_TESTS_RECOVERY_CHILD";
const TASK: &str = "synchronous/0_cheese_sandwich";
/// A move takes 0.3 s wall: a kill lands while it runs.
const SCALE: &str = "0.1";

/// Not a test of its own: the entry point of the `pace actuator` children.
#[test]
#[ignore = "entry point of the child process, started by the tests below"]
fn child_pace() {
    pace_tests::run_pace_child(CHILD_ENV);
}

/// `pace actuator --prefix P`, returned once it printed its ready line.
fn actuator(prefix: &str) -> Proc {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_pace", "--ignored", "--nocapture"])
        .args(["--test-threads", "1", "--quiet"])
        .env(
            CHILD_ENV,
            ["actuator", "--prefix", prefix, "--time-scale", SCALE].join("\x1f"),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn pace actuator");
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if line.starts_with("ready prefix=") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .expect("pace actuator never said it was ready");
    Proc(child)
}

/// The complete lines of the trace written so far.
fn records(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = text.rfind('\n').map_or("", |i| &text[..i]);
    complete
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn wait_for_trace(path: &Path, what: &str, cond: impl Fn(&[Value]) -> bool) {
    let t = Instant::now();
    while !cond(&records(path)) {
        assert!(t.elapsed() < Duration::from_secs(60), "never saw {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn kind(r: &Value) -> &str {
    r["kind"].as_str().unwrap_or("")
}

/// Runs the episode with the actuator killed once `kill_when` holds on the trace and
/// restarted 0.3 s later; returns the summary's end and the whole trace.
fn episode_with_a_kill(tag: &str, kill_when: impl Fn(&[Value]) -> bool) -> (String, Vec<Value>) {
    let prefix = format!("pace-tests-recovery-{tag}-{}", std::process::id());
    let trace = std::env::temp_dir().join(format!("{prefix}.jsonl"));
    let _ = std::fs::remove_file(&trace);
    let mut first = actuator(&prefix);
    let opts = EpisodeOptions {
        task: TASK.into(),
        time_scale: SCALE.parse().unwrap(),
        actuator: "iceoryx2".into(),
        actuator_prefix: prefix.clone(),
        actuator_timeout: 10.0,
        actuator_recovery_timeout: 10.0,
        trace: Some(trace.clone()),
        prefix: Some(format!("{prefix}-run")),
        ..EpisodeOptions::default()
    };
    let run = std::thread::spawn(move || episode::run(&opts));
    wait_for_trace(&trace, "the moment to kill", &kill_when);
    first.kill();
    wait_for_trace(&trace, "actuator_lost", |r| {
        r.iter().any(|x| kind(x) == "actuator_lost")
    });
    std::thread::sleep(Duration::from_millis(300));
    let _second = actuator(&prefix);
    let s = run
        .join()
        .unwrap()
        .expect("the episode runs to a typed end");
    (s.end.to_string(), pace_tests::take_trace(&trace))
}

/// The kinds of the trace's actuator records, in order.
fn changes(trace: &[Value]) -> Vec<&str> {
    trace
        .iter()
        .map(kind)
        .filter(|k| k.starts_with("actuator_"))
        .collect()
}

/// No `dispatch` between an `actuator_lost` and the next `actuator_resumed`.
fn assert_held_while_down(trace: &[Value]) {
    let mut down = false;
    for r in trace {
        match kind(r) {
            "actuator_lost" => down = true,
            "actuator_resumed" => down = false,
            "dispatch" => assert!(!down, "dispatched while the actuator was down: {r}"),
            _ => {}
        }
    }
}

#[test]
fn a_restarted_actuator_with_the_models_world_resumes_the_episode() {
    // Killed while step 0 runs: nothing has changed the world, so the restarted process's
    // initial world is the model's.
    let (end, trace) = episode_with_a_kill("resume", |r| {
        r.iter().any(|x| kind(x) == "dispatch" && x["step"] == 0)
    });
    assert_eq!(
        changes(&trace),
        ["actuator_lost", "actuator_back", "actuator_resumed"],
        "{trace:#?}"
    );
    assert_held_while_down(&trace);
    let lost_step = trace.iter().find(|r| kind(r) == "step" && r["step"] == 0);
    assert_eq!(lost_step.unwrap()["outcome"], "lost");
    let resumed = trace
        .iter()
        .find(|r| kind(r) == "actuator_resumed")
        .unwrap();
    assert_eq!(resumed["world"], resumed["model_world"]);
    // The episode went on after the resume and ended on its own terms.
    assert!(
        trace
            .iter()
            .any(|r| kind(r) == "dispatch" && r["step"] == 1),
        "nothing dispatched after the resume"
    );
    assert!(
        !["actuator fault", "world diverged"].contains(&end.as_str()),
        "ended {end}"
    );
}

#[test]
fn a_restarted_actuator_at_its_initial_world_after_progress_ends_world_diverged() {
    // Killed once an action has changed the world: the restarted process reports its
    // initial world, which is no longer the model's.
    let initial = pace_sim::Problem::load_instance(TASK, Some(42))
        .unwrap()
        .initial_state()
        .fingerprint();
    let initial = format!("{initial:016x}");
    let (end, trace) = episode_with_a_kill("diverge", move |r| {
        r.iter().any(|x| {
            kind(x) == "step" && x["outcome"] == "succeeded" && x["world"] != initial.as_str()
        })
    });
    assert_eq!(end, "world diverged");
    assert_eq!(
        changes(&trace),
        ["actuator_lost", "actuator_back", "actuator_diverged"],
        "{trace:#?}"
    );
    assert_held_while_down(&trace);
    let d = trace
        .iter()
        .find(|r| kind(r) == "actuator_diverged")
        .unwrap();
    assert_ne!(d["world"], d["model_world"]);
    let last = trace.iter().rfind(|r| kind(r) == "episode_end").unwrap();
    assert_eq!(last["end"], "world diverged");
    assert!(
        last["detail"]
            .as_str()
            .unwrap()
            .contains("came back with world"),
        "{last}"
    );
    // Whatever ran at the kill is recorded lost; nothing ran after it.
    let lost = trace.iter().find(|r| kind(r) == "actuator_lost").unwrap();
    let lost_at = lost["t_s"].as_f64().unwrap();
    assert!(
        trace
            .iter()
            .filter(|r| kind(r) == "dispatch")
            .all(|r| r["t_s"].as_f64().unwrap() <= lost_at)
    );
}
