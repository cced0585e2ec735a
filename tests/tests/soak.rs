//! `pace soak` end to end: a short soak under a CPU load writes its report, JSON and
//! plot, with episodes and cyclictest both measured and every trace record written.
//! Invariants only: no timing upper bound is asserted (DESIGN.md section 11).

use std::path::PathBuf;
use std::process::{Command, Stdio};

const CHILD_ENV: &str = "PACE_TESTS_SOAK_CHILD";

/// Not a test of its own: the entry point of the child processes started below.
#[test]
#[ignore = "entry point of the child process, started by the tests below"]
fn child_pace() {
    pace_tests::run_pace_child(CHILD_ENV);
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pace-soak-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A `pace` executable for the soak's own child (`pace supervise`): this test binary
/// behind the child harness, its arguments passed as the harness wants them.
fn pace_wrapper(dir: &std::path::Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let exe = std::env::current_exe().unwrap();
    let script = format!(
        "#!/bin/bash\nIFS=$'\\x1f'\nexport {CHILD_ENV}=\"$*\"\nexec {:?} --exact child_pace --ignored --nocapture --test-threads 1 --quiet\n",
        exe
    );
    let p = dir.join("pace");
    std::fs::write(&p, script).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    p
}

/// Runs `pace soak args` as a child process; it must exit 0. Its report and stderr.
fn soak(args: &[&str], out: &std::path::Path) -> (serde_json::Value, String) {
    let o = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_pace", "--ignored", "--nocapture"])
        .args(["--test-threads", "1", "--quiet"])
        .env(CHILD_ENV, args.join("\x1f"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    let report = std::fs::read_to_string(out.join("report.json")).unwrap();
    (serde_json::from_str(&report).unwrap(), stderr)
}

/// Whether cyclictest is there; without it a soak test is skipped, except under CI
/// (`.ci/run` provisions it), where that is a failure.
fn cyclictest_installed() -> bool {
    if tool("cyclictest") {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "cyclictest is not installed: tests/provision-peer.sh"
    );
    eprintln!("skipped: cyclictest is not installed (tests/provision-peer.sh)");
    false
}

fn tool(name: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {name}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn a_short_soak_under_cpu_load_reports_both_sides_and_loses_no_record() {
    if !tool("cyclictest") || !tool("stress-ng") {
        // `pace soak` would install them with apt as root; a test does not. CI
        // provisions them (tests/run-all.sh), so there a missing tool is a failure.
        assert!(
            std::env::var_os("CI").is_none(),
            "cyclictest or stress-ng is not installed: tests/provision-peer.sh"
        );
        eprintln!("skipped: cyclictest or stress-ng is not installed (tests/provision-peer.sh)");
        return;
    }
    let dir = tmp("cpu");
    let out = dir.join("out");
    let wrapper = pace_wrapper(&dir);
    let args = [
        "soak",
        "--duration",
        "20s",
        "--window",
        "5s",
        "--load",
        "cpu",
        "--time-scale",
        "0.02",
        "--tasks",
        "0,3",
        "--out",
        out.to_str().unwrap(),
        "--pace-bin",
        wrapper.to_str().unwrap(),
    ];
    let (r, stderr) = soak(&args, &out);
    let n = |p: &str| {
        r.pointer(p)
            .and_then(|v| v.as_u64())
            .unwrap_or_else(|| panic!("{p} in {r}"))
    };
    assert_eq!(r["interrupted"], false);
    assert!(n("/goals_done") > 0, "{stderr}");
    assert_eq!(n("/lost_records"), 0);
    assert_eq!(n("/trace/expected"), n("/trace/written"));
    assert!(n("/pace/count") > 0);
    assert!(n("/cyclictest/count") > 0);
    assert_eq!(n("/faults_injected"), 0);
    assert_eq!(n("/counts/bad_histograms"), 0);
    // Ratios exist when both sides have samples.
    assert!(r["p99_ratio"].as_f64().is_some_and(|x| x > 0.0));
    assert!(r["p999_ratio"].as_f64().is_some_and(|x| x > 0.0));
    // Four windows, alternating, each with samples.
    let w = r["windows"].as_array().unwrap();
    assert_eq!(w.len(), 4);
    for (i, x) in w.iter().enumerate() {
        let kind = if i % 2 == 0 { "episodes" } else { "cyclictest" };
        assert_eq!(x["kind"], kind);
        assert!(x["samples"].as_u64().unwrap() > 0, "{x}");
    }
    // The pooled count is the sum of the episodes' own.
    let per_goal: u64 = r["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["wake_samples"].as_u64().unwrap())
        .sum();
    assert_eq!(per_goal, n("/pace/count"));
    assert!(n("/rss/samples/0/1") > 0, "RSS sampled");
    assert!(r["machine"]["cores"].as_u64().unwrap() > 0);
    for f in ["report.md", "latency.svg", "latency.png"] {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("ratio pace / cyclictest"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_fault_campaign_is_survived_and_judged_from_the_traces() {
    if !cyclictest_installed() {
        return;
    }
    let dir = tmp("faults");
    let out = dir.join("out");
    let wrapper = pace_wrapper(&dir);
    let args = [
        "soak",
        "--duration",
        "20s",
        "--window",
        "5s",
        "--faults",
        "--out",
        out.to_str().unwrap(),
        "--pace-bin",
        wrapper.to_str().unwrap(),
    ];
    let (r, _) = soak(&args, &out);
    // Two episode windows: the server killed, then HTTP 500; SIGTERM at the end.
    let faults = r["faults"].as_array().unwrap();
    let kinds: Vec<&str> = faults.iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["server_kill", "http500", "supervisor_term"], "{r}");
    for f in faults {
        assert_eq!(f["survived"], true, "{f}");
    }
    assert_eq!(r["faults_injected"], 3);
    assert_eq!(r["faults_survived"], 3);
    assert_eq!(r["unvalidated_dispatches"], 0);
    assert_eq!(r["lost_records"], 0);
    assert!(r["goals_done"].as_u64().unwrap() > 0);
    // The goals are the server's instance.
    for g in r["goals"].as_array().unwrap() {
        assert_eq!(g["task"], "synchronous/0_cheese_sandwich", "{g}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Faults"), "{md}");
    let log = std::fs::read_to_string(out.join("server.log")).unwrap();
    assert_eq!(
        log.matches("listening on").count(),
        2,
        "started and restarted: {log}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_external_actuator_and_the_supervisor_killed_mid_episode_are_survived() {
    if !cyclictest_installed() {
        return;
    }
    let dir = tmp("actuator-faults");
    let out = dir.join("out");
    let wrapper = pace_wrapper(&dir);
    let args = [
        "soak",
        "--duration",
        "30s",
        "--window",
        "5s",
        "--faults",
        "--actuator",
        "iceoryx2",
        "--out",
        out.to_str().unwrap(),
        "--pace-bin",
        wrapper.to_str().unwrap(),
    ];
    let (r, _) = soak(&args, &out);
    assert_eq!(r["actuator"], "iceoryx2", "{r}");
    // With an external actuator its kill comes first, then the server's; the last of
    // three episode windows SIGKILLs the supervisor, which starts again on the stale
    // iceoryx2 resources of the dead one.
    let faults = r["faults"].as_array().unwrap();
    let kinds: Vec<&str> = faults.iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert_eq!(
        kinds,
        [
            "actuator_kill",
            "server_kill",
            "supervisor_kill",
            "supervisor_term"
        ],
        "{r}"
    );
    for f in faults {
        assert_eq!(f["survived"], true, "{f}");
    }
    assert!(
        faults[0]["evidence"]
            .as_str()
            .unwrap()
            .starts_with("actuator_lost at"),
        "{}",
        faults[0]
    );
    assert_eq!(r["unvalidated_dispatches"], 0);
    assert_eq!(r["lost_records"], 0);
    // Goals after the restart ran on the restarted process (each episode resets it).
    assert!(r["goals_succeeded"].as_u64().unwrap() > 0, "{r}");
    assert!(r["handover"]["count"].as_u64().unwrap() > 0, "{r}");
    let log = std::fs::read_to_string(out.join("actuator.log")).unwrap();
    assert_eq!(
        log.matches("ready prefix=").count(),
        2,
        "started and restarted: {log}"
    );
    let again = std::fs::read_to_string(out.join("supervisor-2.log")).unwrap();
    assert!(again.contains("serving goals on"), "{again}");
    assert_eq!(r["supervisor"]["restarts"], "1", "{r}");
    let _ = std::fs::remove_dir_all(&dir);
}
