//! Episodes that involve other processes: the executive driving the external
//! `pace actuator` process over iceoryx2, `pace monitor` attached from outside, and
//! `pace run` stopped by Ctrl-C (SIGINT): exit code 130, the running action cancelled,
//! the trace complete up to the interruption.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pace_executive::episode::{self, EpisodeOptions};
use pace_tests::Proc;

/// Set in the child process: the arguments of `pace` (separated by `\x1f`).
const CHILD_ENV: &str = "PACE_TESTS_EPISODE_CHILD";

/// Not a test of its own: the entry point of the child processes started below (runs
/// the `pace` command line exactly as the binary does and exits with its code).
#[test]
#[ignore = "entry point of the child process, started by the tests below"]
fn child_pace() {
    pace_tests::run_pace_child(CHILD_ENV);
}

fn spawn_pace(args: &[&str]) -> Proc {
    Proc(
        Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "child_pace", "--ignored", "--nocapture"])
            .args(["--test-threads", "1", "--quiet"])
            .env(CHILD_ENV, args.join("\x1f"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn the pace child"),
    )
}

/// Reads `from` until a line contains `what` (panics if the stream ends first), then keeps
/// draining it in the background so the child never blocks on a full pipe.
fn wait_for_line(from: impl std::io::Read + Send + 'static, what: &'static str) {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut seen = false;
        for line in BufReader::new(from).lines() {
            let Ok(line) = line else { break };
            if !seen && line.contains(what) {
                seen = true;
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("the child never printed {what:?}"));
}

fn args(time_scale: f64) -> EpisodeOptions {
    EpisodeOptions {
        time_scale,
        actuator_timeout: 10.0,
        ..EpisodeOptions::default()
    }
}

#[test]
fn an_episode_runs_on_the_external_actuator_process() {
    let prefix = format!("pace-tests-ext-{}", std::process::id());
    let scale = "0.02";
    // The actuator process fails step 2: the executive sees the failure over iceoryx2.
    let _actuator = spawn_pace(&[
        "actuator",
        "--prefix",
        &prefix,
        "--time-scale",
        scale,
        "--fail-step",
        "2",
    ]);
    let run_prefix = format!("{prefix}-run");
    let mut monitor = spawn_pace(&[
        "monitor",
        "--prefix",
        &run_prefix,
        "--json",
        "--time-scale",
        scale,
        "--timeout",
        "120",
    ]);
    // The monitor only sees what is published after it subscribed: wait for it to say so.
    wait_for_line(
        monitor.0.stderr.take().unwrap(),
        "pace monitor: subscribed to",
    );
    let mut a = args(0.02);
    a.actuator = "iceoryx2".into();
    a.actuator_prefix = prefix.clone();
    a.prefix = Some(run_prefix.clone());
    let s = episode::run(&a).expect("episode on the external actuator");
    assert!(
        ["goal", "step limit"].contains(&s.end.as_str()),
        "ended with {}: {s:?}",
        s.end
    );
    assert!(s.steps >= 3, "{s:?}");
    assert_eq!(
        s.records[2].outcome.as_str(),
        "failed",
        "{:?}",
        s.records[2]
    );
    // The next thought was about the world after step 2; the failure left the world as it
    // was, so that thought is a misprediction, unless step 2 changes nothing anyway (the
    // synthetic model sometimes picks "Do nothing").
    if s.records[2].action != "Do nothing" {
        assert!(s.mispredictions >= 1, "{s:?}");
    }
    assert!(s.records.iter().all(|r| r.exec_s > 0.0), "{s:?}");

    // The monitor, in its own process, saw every step and the episode end.
    let out = monitor.0.stdout.take().unwrap();
    let mut steps = 0;
    let mut ended = false;
    for line in BufReader::new(out).lines() {
        let line = line.unwrap();
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
            continue;
        };
        steps += usize::from(v["kind"] == "step");
        if v["kind"] == "episode_end" {
            ended = true;
            break;
        }
    }
    assert!(ended, "the monitor did not see the episode end");
    assert_eq!(steps as u32, s.steps);
    let status = monitor.0.wait().unwrap();
    assert!(status.success(), "monitor exit {status:?}");
}

#[test]
fn episodes_back_to_back_on_one_actuator_process_each_start_from_their_initial_world() {
    let prefix = format!("pace-tests-ext-reset-{}", std::process::id());
    let scale = "0.01";
    let mut actuator = spawn_pace(&["actuator", "--prefix", &prefix, "--time-scale", scale]);
    wait_for_line(actuator.0.stdout.take().unwrap(), "ready prefix=");
    // Twice the actuator's own instance (the second starts on the world the first left),
    // then another instance the actuator loads on reset.
    for (i, (task, seed)) in [
        ("synchronous/0_cheese_sandwich", 42),
        ("synchronous/0_cheese_sandwich", 42),
        ("synchronous/1_lettuce_sandwich", 126),
    ]
    .into_iter()
    .enumerate()
    {
        let mut a = args(0.01);
        a.task = task.into();
        a.seed = seed;
        a.actuator = "iceoryx2".into();
        a.actuator_prefix = prefix.clone();
        a.prefix = Some(format!("{prefix}-run{i}"));
        let s = episode::run(&a).unwrap_or_else(|e| panic!("episode {i} ({task}): {e}"));
        assert!(
            ["goal", "step limit"].contains(&s.end.as_str()) && s.steps >= 3,
            "episode {i} ({task}): {s:?}"
        );
    }
}

#[test]
fn an_unreachable_external_actuator_is_a_clear_error() {
    let mut a = args(0.02);
    a.actuator = "iceoryx2".into();
    a.actuator_prefix = format!("pace-tests-nobody-{}", std::process::id());
    a.actuator_timeout = 0.3;
    let e = episode::run(&a).unwrap_err();
    assert!(
        matches!(
            e,
            episode::EpisodeError::Run(pace_executive::run::RunError::Actuator(_))
        ),
        "{e}"
    );
    assert!(e.to_string().contains("external actuator"), "{e}");
}

#[test]
fn ctrl_c_stops_the_episode_with_exit_code_130_and_a_complete_trace() {
    let trace =
        std::env::temp_dir().join(format!("pace-tests-sigint-{}.jsonl", std::process::id()));
    let _ = std::fs::remove_file(&trace);
    let trace_s = trace.display().to_string();
    let mut child = spawn_pace(&[
        "run",
        "--task",
        "synchronous/9_onion_cheese_burger_and_lettuce_tomato_chicken_sandwich",
        "--time-scale",
        "0.25",
        "--trace",
        &trace_s,
        "--json",
    ]);
    // Wait for two executed steps in the trace and then for an action that has at least
    // 2 nominal seconds (0.5 s wall) left to run, and interrupt it.
    let until = Instant::now() + Duration::from_secs(120);
    let running = loop {
        let recs: Vec<serde_json::Value> = std::fs::read_to_string(&trace)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect();
        let steps = recs.iter().filter(|r| r["kind"] == "step").count();
        let last_dispatch = recs.iter().rfind(|r| r["kind"] == "dispatch");
        if steps >= 2
            && let Some(d) = last_dispatch
            && !recs
                .iter()
                .any(|r| r["kind"] == "step" && r["step"] == d["step"])
            && d["expected_end_s"].as_f64().unwrap() - d["t_s"].as_f64().unwrap() >= 2.0
        {
            break d["step"].as_u64().unwrap();
        }
        assert!(Instant::now() < until, "no long action in the trace");
        std::thread::sleep(Duration::from_millis(5));
    };
    // SAFETY: kill(2) on our own child's pid; no memory is involved.
    let rc = unsafe { libc::kill(child.0.id() as i32, libc::SIGINT) };
    assert_eq!(rc, 0);
    let status = child.0.wait().unwrap();
    assert_eq!(status.code(), Some(130), "exit status {status:?}");
    let text = std::fs::read_to_string(&trace).unwrap();
    let recs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let end = recs
        .iter()
        .find(|r| r["kind"] == "episode_end")
        .expect("episode_end record");
    assert_eq!(end["end"], "interrupted");
    let summary = recs.last().unwrap();
    assert_eq!(summary["kind"], "summary");
    assert_eq!(summary["end"], "interrupted");
    let steps: Vec<&serde_json::Value> = recs.iter().filter(|r| r["kind"] == "step").collect();
    // The action running at the interruption was cancelled (not left running) and recorded.
    let last = steps.last().expect("step records");
    assert_eq!(last["step"].as_u64(), Some(running), "{last}");
    assert_eq!(last["outcome"], "cancelled", "{last}");
    assert!(
        steps[..steps.len() - 1]
            .iter()
            .all(|r| r["outcome"] != "cancelled"),
        "only the running action is cancelled"
    );
    assert_eq!(
        summary["cancel_error"],
        serde_json::Value::Null,
        "{summary}"
    );
    assert_eq!(
        summary["steps"].as_u64(),
        Some(steps.len() as u64),
        "{summary}"
    );
    let _ = std::fs::remove_file(&trace);
}

#[test]
fn rejected_answers_are_fed_back_to_the_model() {
    // Over a few seeds the synthetic model gives invalid answers; the retry's prompt
    // carries the feedback, and the step's rejections count against alpha.
    let mut seen = false;
    for seed in [42, 84, 126, 168, 210] {
        let t =
            std::env::temp_dir().join(format!("pace-tests-fb-{}-{seed}.jsonl", std::process::id()));
        let mut a = args(0.01);
        a.seed = seed;
        a.trace = Some(t.clone());
        let s = episode::run(&a).expect("run");
        let text = std::fs::read_to_string(&t).unwrap();
        let _ = std::fs::remove_file(&t);
        if s.invalid == 0 {
            continue;
        }
        let recs: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let rejected: Vec<&serde_json::Value> =
            recs.iter().filter(|r| r["kind"] == "rejected").collect();
        assert_eq!(rejected.len() as u32, s.invalid);
        for r in &rejected {
            assert!(!r["detail"].as_str().unwrap().is_empty(), "{r}");
            // The next grant for the same step (by job id: records of different services
            // may interleave) is a retry, and the answer to it had the feedback in its prompt.
            let job = r["job"].as_u64().unwrap();
            let retry = recs
                .iter()
                .filter(|x| x["kind"] == "grant" && x["step"] == r["step"])
                .filter(|x| x["job"].as_u64().unwrap() > job)
                .min_by_key(|x| x["job"].as_u64().unwrap());
            if let Some(g) = retry
                && g["reason"] == "retry_invalid"
                && let Some(answer) = recs.iter().find(|x| {
                    (x["kind"] == "proposal" || x["kind"] == "rejected") && x["job"] == g["job"]
                })
            {
                assert_eq!(answer["feedback_given"], true, "{answer}");
                seen = true;
            }
        }
        assert!(
            s.records.iter().any(|r| r.rejected > 0),
            "no step records its rejections: {s:?}"
        );
    }
    assert!(seen, "no invalid answer in five seeds");
}
