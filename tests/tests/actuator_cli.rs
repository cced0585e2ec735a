//! `pace actuator` (the executive's command line) as a separate process: the drivers
//! conformance suite over iceoryx2, then SIGKILL and the executive side must report `Lost`.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use pace_drivers::api::{Actuator, ActuatorStatus};
use pace_drivers::conformance::{
    FAIL_STEP, SEED, TASK, TIME_SCALE, conformance, relaxed_client_config,
};
use pace_drivers::ipc::Iceoryx2Actuator;
use pace_tests::Proc;

/// Set in the child process: the arguments of `pace` (separated by `\x1f`).
const CHILD_ENV: &str = "PACE_TESTS_RUN_PACE_CLI";

/// Not a test of its own: in a child process started by the test below (with
/// [`CHILD_ENV`] set) this runs the `pace` command line exactly as the binary does
/// (`pace_executive::cli::run` on the parsed arguments) and never returns while serving.
/// Ignored in normal runs (and a no-op without the variable). Re-running this test binary keeps the process
/// under test in step with the code, without a nested cargo build.
#[test]
#[ignore = "entry point of the child process, started by the test below"]
fn child_pace_cli() {
    pace_tests::run_pace_child(CHILD_ENV);
}

fn spawn_pace(args: &[String]) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_pace_cli", "--ignored", "--nocapture"])
        .args(["--test-threads", "1"])
        .env(CHILD_ENV, args.join("\x1f"))
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn the pace CLI child")
}

#[test]
fn pace_actuator_process_conforms_and_is_lost_when_killed() {
    let prefix = format!("pace-tests-cli-{}", std::process::id());
    let args: Vec<String> = [
        "actuator",
        "--prefix",
        &prefix,
        "--task",
        TASK,
        "--seed",
        &SEED.to_string(),
        "--time-scale",
        &TIME_SCALE.to_string(),
        "--fail-step",
        &FAIL_STEP.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut child = spawn_pace(&args);
    // The child's stdout starts with the test harness's own lines; wait for ours.
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(
            out.read_line(&mut line).unwrap() > 0,
            "child ended before ready"
        );
        // libtest prints "test child_pace_cli ... " without a newline before our line.
        if line.contains("ready prefix=") {
            break;
        }
    }
    let mut proc_ = Proc(child);

    let mut a = Iceoryx2Actuator::connect(relaxed_client_config(&prefix)).expect("connect");
    assert_eq!(a.actuator_pid(), Some(proc_.0.id()));
    conformance(&mut a);

    proc_.0.kill().unwrap();
    proc_.0.wait().unwrap();
    let t = Instant::now();
    loop {
        if let ActuatorStatus::Lost { .. } = a.poll().unwrap() {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(10), "never reported lost");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn pace_actuator_with_an_unknown_task_exits_non_zero_and_says_why() {
    let args: Vec<String> = [
        "actuator",
        "--prefix",
        &format!("pace-tests-cli-bad-{}", std::process::id()),
        "--task",
        "synchronous/no_such_task",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_pace_cli", "--ignored", "--nocapture"])
        .args(["--test-threads", "1"])
        .env(CHILD_ENV, args.join("\x1f"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the pace CLI child");
    let out = child.wait_with_output().expect("child output");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("pace actuator:") && stderr.contains("no_such_task"),
        "{stderr}"
    );
}
