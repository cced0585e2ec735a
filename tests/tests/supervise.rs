//! `pace supervise` as a process with real iceoryx2 services, driven by `pace goal` and
//! `pace status` processes: goals run and report their summary, bad goals (unknown
//! task, seed, method, dataset; a malformed message) are rejected with the reason while
//! the supervisor goes on, a full queue is a rejection, SIGTERM cancels the running
//! action and the queued goals and exits 0 with the traces complete, SIGINT exits 130,
//! and a client with no supervisor gets a clear error within its timeout.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pace_executive::supervise::proto::{Goal, GoalRequest, Services, Verdict};
use pace_tests::Proc;

const CHILD_ENV: &str = "PACE_TESTS_SUPERVISE_CHILD";

/// Not a test of its own: the entry point of the child processes started below.
#[test]
#[ignore = "entry point of the child process, started by the tests below"]
fn child_pace() {
    pace_tests::run_pace_child(CHILD_ENV);
}

fn command(args: &[&str]) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["--exact", "child_pace", "--ignored", "--nocapture"])
        .args(["--test-threads", "1", "--quiet"])
        .env(CHILD_ENV, args.join("\x1f"));
    c
}

/// Runs `pace args` to its end: exit code, stdout (with the child harness's own lines),
/// stderr.
fn pace(args: &[&str]) -> (i32, String, String) {
    let out = command(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .expect("run the pace child");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (
        out.status.code().unwrap_or(-1),
        stdout,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The first JSON object line of `stdout`.
fn json(stdout: &str) -> serde_json::Value {
    let line = stdout
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON line in {stdout:?}"));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"))
}

struct Supervisor {
    proc_: Proc,
    prefix: String,
    run_dir: PathBuf,
    /// `host:port` of the metrics endpoint, when the configuration turned it on.
    metrics: Option<String>,
}

/// Starts `pace supervise` with `config` (TOML) under a fresh prefix and waits for its
/// readiness line; the rest of its stderr is drained in the background.
fn supervise(name: &str, config: &str) -> Supervisor {
    let prefix = format!("pace-tests-sup-{name}-{}", std::process::id());
    let dir = std::env::temp_dir().join(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("supervise.toml");
    let text = format!("trace_dir = {:?}\n{config}", dir.join("traces"));
    std::fs::write(&cfg, text).unwrap();
    let mut child = command(&[
        "supervise",
        "--prefix",
        &prefix,
        "--config",
        cfg.to_str().unwrap(),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .expect("spawn pace supervise");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let (mtx, mrx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if let Some(rest) = line.strip_prefix("pace supervise: metrics on http://") {
                let _ = mtx.send(rest.trim_end_matches("/metrics").to_owned());
            }
            if let Some(rest) = line.strip_prefix("pace supervise: serving goals on ") {
                let dir = rest
                    .split_once("(traces in ")
                    .map(|(_, d)| d.split_once("; ").map_or(d, |(d, _)| d).to_owned());
                let _ = tx.send(dir);
            }
        }
    });
    let run_dir = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("pace supervise never became ready")
        .expect("readiness line names the trace folder");
    Supervisor {
        proc_: Proc(child),
        prefix,
        run_dir: PathBuf::from(run_dir),
        metrics: mrx.try_recv().ok(),
    }
}

/// `GET /metrics` from `addr` (the body).
fn scrape(addr: &str) -> String {
    use std::io::Write as _;
    let mut c = std::net::TcpStream::connect(addr).expect("connect to the metrics endpoint");
    c.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let mut out = String::new();
    c.read_to_string(&mut out).unwrap();
    assert!(out.starts_with("HTTP/1.1 200"), "{out}");
    out.split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default()
}

fn records(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

fn status(prefix: &str) -> serde_json::Value {
    let (code, out, err) = pace(&["status", "--prefix", prefix, "--json"]);
    assert_eq!(code, 0, "pace status: {err}");
    json(&out)
}

/// Polls `pace status` until `pred` holds (bounded: a hang guard, not a timing check).
fn status_until(
    prefix: &str,
    what: &str,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let until = Instant::now() + Duration::from_secs(120);
    loop {
        let s = status(prefix);
        if pred(&s) {
            return s;
        }
        assert!(
            Instant::now() < until,
            "status never showed {what}: last {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn goals_run_and_bad_goals_are_rejected_while_the_supervisor_goes_on() {
    let sup = supervise(
        "goals",
        "metrics = \"127.0.0.1:0\"\n[episode]\ntime_scale = 0.02\n",
    );
    let p = sup.prefix.as_str();
    let idle = status(p);
    assert_eq!(idle["state"], "idle", "{idle}");
    assert_eq!(idle["queue_capacity"], 8);

    // Unknown task, seed, method and dataset: rejected with the reason, exit code 3.
    for (args, verdict) in [
        (
            vec!["--task", "no_such_task", "--seed", "42"],
            "unknown_task",
        ),
        (
            vec!["--task", "0_cheese_sandwich", "--seed", "43"],
            "unknown_seed",
        ),
        (
            vec!["--task", "0", "--seed", "42", "--method", "no-such-method"],
            "unknown_method",
        ),
        (
            vec!["--task", "0", "--seed", "42", "--dataset", "weekly"],
            "unknown_dataset",
        ),
    ] {
        let mut a = vec!["goal", "--prefix", p, "--json"];
        a.extend(args);
        let (code, out, err) = pace(&a);
        assert_eq!(code, 3, "{a:?}: {err}");
        let v = json(&out);
        assert_eq!(v["verdict"], verdict, "{v}");
        assert!(!v["detail"].as_str().unwrap().is_empty(), "{v}");
        assert!(err.contains("rejected"), "{err}");
    }

    // A malformed message (another protocol version) from a client of our own.
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let svc = Services::open(p, "pace-tests-sup-client").unwrap();
    let client = svc.goal.client_builder().create().unwrap();
    let mut req = GoalRequest::encode(&Goal {
        task: "0".into(),
        seed: 42,
        method: None,
        dataset: None,
        client_ref: 99,
    })
    .unwrap();
    req.version = 77;
    let pending = client.send_copy(req).unwrap();
    let until = Instant::now() + Duration::from_secs(30);
    let answer = loop {
        if let Some(r) = pending.receive().unwrap() {
            break r.payload().decode().unwrap();
        }
        assert!(Instant::now() < until, "no answer to the malformed goal");
        std::thread::sleep(Duration::from_millis(2));
    };
    assert_eq!(answer.verdict, Verdict::Malformed);
    assert_eq!(answer.client_ref, 99);
    assert!(answer.detail.contains("version 77"), "{}", answer.detail);
    drop(pending);

    // The next valid goal runs, and its result is the episode summary.
    let (code, out, err) = pace(&[
        "goal",
        "--prefix",
        p,
        "--task",
        "0_cheese_sandwich",
        "--seed",
        "42",
        "--wait",
        "--json",
    ]);
    let v = json(&out);
    assert!(code == 0 || code == 2, "exit {code}: {err}");
    assert_eq!(v["goal_id"], 1, "{v}");
    assert_eq!(v["outcome"], if code == 0 { "succeeded" } else { "failed" });
    assert_eq!(v["success"], code == 0);
    assert_eq!(v["instance"], "synchronous/0_cheese_sandwich seed 42");
    assert_eq!(v["method"], "pace");
    assert_eq!(v["time_scale"], 0.02);
    assert_eq!(v["prefix"], format!("{p}/episode/1"));
    let steps = v["steps"].as_u64().unwrap();
    assert!(steps > 0, "{v}");
    assert_eq!(v["records"].as_array().unwrap().len() as u64, steps);
    let trace = records(Path::new(v["trace"].as_str().unwrap()));
    assert_eq!(trace.last().unwrap()["kind"], "summary");
    assert_eq!(trace.last().unwrap()["steps"].as_u64(), Some(steps));

    let after = status(p);
    assert_eq!(after["state"], "idle", "{after}");
    assert_eq!(
        (
            after["done"].as_u64().unwrap() + after["failed"].as_u64().unwrap(),
            after["rejected"].as_u64()
        ),
        (1, Some(5)),
        "{after}"
    );

    // The Prometheus endpoint counts the same.
    let metrics = scrape(sup.metrics.as_deref().expect("metrics line"));
    let value = |name: &str| -> f64 {
        metrics
            .lines()
            .filter(|l| l.starts_with(name))
            .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
            .sum()
    };
    assert_eq!(value("pace_goals_total{"), 1.0, "{metrics}");
    assert_eq!(value("pace_goals_rejected_total{"), 5.0, "{metrics}");
    assert_eq!(
        value("pace_goals_rejected_total{verdict=\"malformed\"}"),
        1.0,
        "{metrics}"
    );
    assert_eq!(value("pace_steps_total"), steps as f64, "{metrics}");
    assert!(
        value("pace_wake_up_latency_seconds_count") > 0.0,
        "{metrics}"
    );
    assert_eq!(value("pace_state{state=\"idle\"}"), 1.0, "{metrics}");

    // SIGINT: as `pace run`, exit 130.
    sup.proc_.signal(libc::SIGINT);
    let mut proc_ = sup.proc_;
    let st = proc_.0.wait().unwrap();
    assert_eq!(st.code(), Some(130), "{st:?}");
    let log = records(&sup.run_dir.join("supervisor.jsonl"));
    let kinds: Vec<&str> = log.iter().map(|r| r["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds.first(), Some(&"start"));
    assert_eq!(kinds.iter().filter(|k| **k == "goal_rejected").count(), 5);
    assert!(
        log.iter()
            .any(|r| r["kind"] == "goal_rejected" && r["verdict"] == "malformed"),
        "{log:?}"
    );
    for k in ["goal_accepted", "goal_started", "goal_finished", "shutdown"] {
        assert!(kinds.contains(&k), "no {k} in {kinds:?}");
    }
    assert_eq!(kinds.last(), Some(&"stop"));
}

#[test]
fn a_full_queue_is_rejected_and_sigterm_cancels_safely_and_exits_0() {
    let sup = supervise("term", "queue_capacity = 1\n[episode]\ntime_scale = 0.05\n");
    let p = sup.prefix.as_str();
    // A long task (44 optimal steps): it still runs when the next goals arrive.
    let long = [
        "goal", "--prefix", p, "--task", "7", "--seed", "42", "--json",
    ];
    let (code, out, err) = pace(&long);
    assert_eq!(code, 0, "{err}");
    let first = json(&out);
    assert_eq!(
        (first["verdict"].as_str(), first["goal_id"].as_u64()),
        (Some("accepted"), Some(1))
    );
    let running = status_until(p, "goal 1 running", |s| {
        s["state"] == "running" && s["goal_id"] == 1
    });
    assert_eq!(running["episode_prefix"], format!("{p}/episode/1"));
    assert!(
        running["task"].as_str().unwrap().contains("7_"),
        "{running}"
    );

    // The second waits in the queue (a client waiting for its result)...
    let mut waiting = command(&[
        "goal", "--prefix", p, "--task", "0", "--seed", "84", "--wait", "--json",
    ]);
    let waiting = Proc(
        waiting
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    status_until(p, "one goal queued", |s| s["queue_len"] == 1);
    // ... and the third finds the queue full.
    let (code, out, err) = pace(&[
        "goal", "--prefix", p, "--task", "0", "--seed", "126", "--json",
    ]);
    assert_eq!(code, 3, "{err}");
    assert_eq!(json(&out)["verdict"], "queue_full");

    // The first episode has dispatched a step; then SIGTERM.
    status_until(p, "a dispatched step", |s| s["step"].as_u64() >= Some(1));
    sup.proc_.signal(libc::SIGTERM);
    let mut proc_ = sup.proc_;
    let st = proc_.0.wait().unwrap();
    assert_eq!(st.code(), Some(0), "{st:?}");

    // The queued goal was answered: cancelled, exit 5.
    let mut waiting = waiting;
    let mut out = String::new();
    waiting
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    let wst = waiting.0.wait().unwrap();
    assert_eq!(wst.code(), Some(5), "{out}");
    let v = json(&out);
    assert_eq!(
        (v["goal_id"].as_u64(), v["outcome"].as_str()),
        (Some(2), Some("cancelled"))
    );
    assert!(
        v["detail"].as_str().unwrap().contains("shutting down"),
        "{v}"
    );

    // The running episode was stopped safely: the trace is complete, the action that ran
    // at the signal cancelled (not left running).
    let trace = records(&sup.run_dir.join("goal-1.jsonl"));
    let end = trace
        .iter()
        .find(|r| r["kind"] == "episode_end")
        .expect("episode_end record");
    assert_eq!(end["end"], "interrupted", "{end}");
    let summary = trace.last().unwrap();
    assert_eq!(summary["kind"], "summary");
    assert_eq!(
        summary["cancel_error"],
        serde_json::Value::Null,
        "{summary}"
    );
    let dispatched = trace.iter().filter(|r| r["kind"] == "dispatch").count();
    let ended = trace.iter().filter(|r| r["kind"] == "step").count();
    assert_eq!(
        dispatched, ended,
        "every dispatched action has its end record"
    );
    assert!(ended >= 1);

    let log = records(&sup.run_dir.join("supervisor.jsonl"));
    let finished: Vec<&serde_json::Value> = log
        .iter()
        .filter(|r| r["kind"] == "goal_finished")
        .collect();
    assert_eq!(finished.len(), 2, "{log:?}");
    assert!(
        finished
            .iter()
            .any(|r| r["goal"] == 2 && r["outcome"] == "cancelled")
    );
    assert!(
        finished
            .iter()
            .any(|r| r["goal"] == 1 && r["end"] == "interrupted")
    );
    assert!(
        log.iter()
            .any(|r| r["kind"] == "goal_rejected" && r["verdict"] == "queue_full")
    );
    let shutdown = log.iter().find(|r| r["kind"] == "shutdown").unwrap();
    assert_eq!(shutdown["signal"], "SIGTERM");
    assert_eq!(log.last().unwrap()["kind"], "stop");
}

#[test]
fn without_a_supervisor_clients_fail_clearly_within_their_timeout() {
    let prefix = format!("pace-tests-sup-none-{}", std::process::id());
    let (code, _, err) = pace(&[
        "goal",
        "--prefix",
        &prefix,
        "--task",
        "0",
        "--seed",
        "42",
        "--wait",
        "--timeout",
        "1",
    ]);
    assert_eq!(code, 4, "{err}");
    assert!(
        err.contains("no supervisor is running under prefix"),
        "{err}"
    );
    let (code, _, err) = pace(&["status", "--prefix", &prefix, "--timeout", "1"]);
    assert_eq!(code, 4, "{err}");
    assert!(
        err.contains("no supervisor is running under prefix"),
        "{err}"
    );
}

#[test]
fn a_server_outage_pauses_the_goal_in_status_and_the_goal_resumes_when_it_returns() {
    use pace_llm_bridge::synthetic::{Faults, Profile, SyntheticServer};
    let problem =
        pace_sim::Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let oracle = std::sync::Arc::new(pace_executive::oracle::RobotouilleOracle::new(problem));
    let server = SyntheticServer::start(Profile::Demo.params().config(42, 0.05), oracle).unwrap();
    let sup = supervise(
        "outage",
        &format!(
            "[episode]\ntime_scale = 0.05\nserver = {:?}\ndialect = \"vllm\"\n",
            server.url()
        ),
    );
    let p = sup.prefix.clone();
    let waiter = {
        let p = p.clone();
        std::thread::spawn(move || {
            pace(&[
                "goal", "--prefix", &p, "--task", "0", "--seed", "42", "--wait", "--json",
            ])
        })
    };
    status_until(&p, "goal 1 at step 1", |s| {
        s["state"] == "running" && s["step"].as_u64() >= Some(1)
    });
    server.set_faults(Faults {
        http_status: Some(503),
        ..Faults::default()
    });
    let paused = status_until(&p, "the goal paused", |s| s["state"] == "degraded");
    let detail = paused["detail"].as_str().unwrap();
    assert_eq!(paused["goal_id"], 1, "{paused}");
    assert!(
        detail.contains("paused")
            && detail.contains("503")
            && detail.contains("nothing dispatched"),
        "{detail}"
    );
    server.set_faults(Faults::default());
    let (code, out, err) = waiter.join().unwrap();
    assert!(code == 0 || code == 2, "exit {code}: {err}");
    let v = json(&out);
    assert!(v["end"].is_string(), "{v}");
    assert_ne!(v["end"], "server errors", "{v}");
    assert_ne!(v["end"], "server_errors", "{v}");
    assert!(v["server_errors"].as_u64().unwrap() >= 1, "{v}");
    let log = records(&sup.run_dir.join("supervisor.jsonl"));
    let outage = log.iter().position(|r| r["kind"] == "server_outage");
    let back = log.iter().position(|r| r["kind"] == "server_recovered");
    assert!(
        matches!((outage, back), (Some(a), Some(b)) if a < b),
        "{log:?}"
    );
    let b = &log[back.unwrap()];
    assert!(
        b["errors"].as_u64() >= Some(1) && b["outage_s"].as_f64() > Some(0.0),
        "{b}"
    );
    let trace = records(Path::new(v["trace"].as_str().unwrap()));
    let mut valid = std::collections::HashSet::new();
    for r in &trace {
        match r["kind"].as_str() {
            Some("proposal") => {
                valid.insert(r["job"].as_u64());
            }
            Some("dispatch") => assert!(valid.contains(&r["job"].as_u64()), "{r}"),
            _ => {}
        }
    }
}
