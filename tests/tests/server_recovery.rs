//! The loop rides out a failing reasoning server: a server that goes down (its socket
//! closed, connections refused) and comes back on the same port, a server that answers
//! HTTP 503 / 429 for a while, and a primary that is down from the start with a fallback
//! behind it. Real servers on loopback (the synthetic server stopped and restarted, its
//! fault injection switched at run time); the checks are read from the trace: the typed
//! errors, the `retry_server` grants, no action dispatched without a valid proposal, and
//! steps that run again after the outage.

use std::collections::HashSet;
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use pace_drivers::time::Nanos;
use pace_executive::config::MethodConfig;
use pace_executive::events::EndReason;
use pace_executive::oracle::RobotouilleOracle;
use pace_executive::run::{RunSpec, Summary, run_episode};
use pace_llm_bridge::synthetic::{Faults, Profile, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{Dialect, ServerConfig};
use pace_sim::Problem;
use pace_tests::take_trace;
use serde_json::Value;

const SCALE: f64 = 0.05;

fn problem() -> Problem {
    Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap()
}

/// The `demo` model on `addr` (port 0: any), at this test's time scale.
fn start_server(addr: &str) -> SyntheticServer {
    let cfg = SyntheticConfig {
        addr: addr.into(),
        ..Profile::Demo.params().config(42, SCALE)
    };
    SyntheticServer::start(cfg, Arc::new(RobotouilleOracle::new(problem()))).unwrap()
}

fn spec(server: ServerConfig, outage_s: f64, trace: &std::path::Path) -> RunSpec {
    let mut spec = RunSpec::new(
        Arc::new(problem()),
        MethodConfig::preset("pace").unwrap(),
        server,
    );
    spec.time_scale = SCALE;
    spec.trace = Some(trace.to_owned());
    spec.server_retry.outage_limit = Nanos::from_secs_f64(outage_s);
    spec
}

fn trace_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("pace-tests-{name}-{}.jsonl", std::process::id()))
}

fn kind<'a>(trace: &'a [Value], k: &str) -> Vec<&'a Value> {
    trace.iter().filter(|r| r["kind"] == k).collect()
}

/// Every dispatched job got a valid proposal first (the safe-state rule, from the trace).
fn assert_only_validated_dispatches(trace: &[Value]) {
    let mut valid = HashSet::new();
    for r in trace {
        match r["kind"].as_str() {
            Some("proposal") => {
                valid.insert(r["job"].as_u64().unwrap());
            }
            Some("dispatch") => {
                let job = r["job"].as_u64().unwrap();
                assert!(
                    valid.contains(&job),
                    "dispatch without a valid proposal: {r}"
                );
            }
            _ => {}
        }
    }
}

/// Runs `spec` on a thread while `fault` runs on this one (given the episode's start).
fn run_during(spec: RunSpec, fault: impl FnOnce(Instant)) -> Summary {
    let started = Instant::now();
    let episode = thread::spawn(move || run_episode(&spec));
    fault(started);
    episode.join().unwrap().expect("the run itself starts")
}

#[test]
fn a_server_that_goes_down_and_comes_back_is_waited_for_and_the_episode_goes_on() {
    let trace = trace_path("server-restart");
    let mut server = start_server("127.0.0.1:0");
    let addr = server.addr();
    let mut sc = ServerConfig::new(server.url(), Dialect::Vllm);
    sc.connect_retries = 0;
    let spec = spec(sc, 30.0, &trace);
    let mut restarted_at = None;
    let s = run_during(spec, |started| {
        // Down after the first steps, for 1.5 s (30 nominal s: several actions' time).
        thread::sleep(Duration::from_millis(400).saturating_sub(started.elapsed()));
        server.stop();
        thread::sleep(Duration::from_millis(1500));
        // The same port (the executive keeps its URL); SO_REUSEADDR lets it rebind.
        let back = start_server(&addr.to_string());
        restarted_at = Some(started.elapsed());
        server = back;
    });
    let t = take_trace(&trace);
    assert_ne!(s.end, EndReason::ServerErrors, "{:?}", s.end_detail);
    assert!(s.server_errors >= 1, "the outage was seen: {s:?}");
    let errors = kind(&t, "server_error");
    assert!(!errors.is_empty());
    let retries: Vec<_> = kind(&t, "grant")
        .into_iter()
        .filter(|g| g["reason"] == "retry_server")
        .collect();
    assert_eq!(retries.len(), errors.len(), "every failure is asked again");
    assert_only_validated_dispatches(&t);
    // Steps were dispatched after the last failure: the episode resumed.
    let last_error_t = errors.last().unwrap()["t_s"].as_f64().unwrap();
    assert!(
        kind(&t, "dispatch")
            .iter()
            .any(|d| d["t_s"].as_f64().unwrap() > last_error_t),
        "no step after the outage"
    );
    assert!(restarted_at.is_some());
    drop(server);
}

#[test]
fn http_503_and_429_for_a_while_are_ridden_out() {
    let trace = trace_path("server-503");
    let server = start_server("127.0.0.1:0");
    let spec = spec(ServerConfig::new(server.url(), Dialect::Vllm), 30.0, &trace);
    let s = run_during(spec, |started| {
        thread::sleep(Duration::from_millis(300).saturating_sub(started.elapsed()));
        for status in [503, 429] {
            server.set_faults(Faults {
                http_status: Some(status),
                ..Faults::default()
            });
            thread::sleep(Duration::from_millis(700));
        }
        server.set_faults(Faults::default());
    });
    let t = take_trace(&trace);
    assert_ne!(s.end, EndReason::ServerErrors, "{:?}", s.end_detail);
    let details: Vec<String> = kind(&t, "server_error")
        .iter()
        .map(|r| r["detail"].as_str().unwrap().to_owned())
        .collect();
    assert!(details.iter().any(|d| d.contains("503")), "{details:?}");
    assert!(details.iter().any(|d| d.contains("429")), "{details:?}");
    assert_only_validated_dispatches(&t);
}

#[test]
fn a_primary_that_is_down_hands_over_to_the_fallback() {
    let trace = trace_path("server-fallback");
    let closed = pace_llm_bridge::real_server::ClosedPort::bind().unwrap();
    let fallback = start_server("127.0.0.1:0");
    let mut primary = ServerConfig::new(closed.url(), Dialect::Vllm);
    primary.connect_retries = 0;
    // Without an outage allowance: the fallback must answer before three failures.
    let mut spec = spec(primary, 0.0, &trace);
    spec.fallbacks = vec![ServerConfig::new(fallback.url(), Dialect::Vllm)];
    let s = run_episode(&spec).expect("the run itself starts");
    let t = take_trace(&trace);
    assert_ne!(s.end, EndReason::ServerErrors, "{:?}", s.end_detail);
    assert!(s.steps > 0);
    assert_eq!(s.server_switches, 1, "{s:?}");
    let first = &kind(&t, "server_error")[0];
    assert_eq!(first["server"], 0);
    let answered = kind(&t, "proposal");
    assert!(!answered.is_empty());
    assert!(
        answered.iter().all(|p| p["server"] == 1),
        "the fallback answered"
    );
    assert_only_validated_dispatches(&t);
}

#[test]
fn a_bad_fallback_is_refused_before_the_episode_starts() {
    let trace = trace_path("server-bad-fallback");
    let server = start_server("127.0.0.1:0");
    let mut spec = spec(ServerConfig::new(server.url(), Dialect::Vllm), 0.0, &trace);
    spec.fallbacks = vec![ServerConfig::new("ftp://nowhere", Dialect::Vllm)];
    let e = run_episode(&spec).unwrap_err().to_string();
    assert!(
        e.contains("fallback server 1") && e.contains("http://"),
        "{e}"
    );
    let _ = std::fs::remove_file(&trace);
}
