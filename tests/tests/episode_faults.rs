//! The loop against a misbehaving reasoning server (the synthetic server's fault
//! injection, and a port nobody listens on): a stalling server produces gaps with cause
//! `server_stall`; persistent HTTP 500s, malformed SSE or a server that is down end the
//! episode with a clear error after the retries, and no action is ever dispatched that
//! was not validated (here: none at all).

use std::sync::Arc;
use std::time::Duration;

use pace_executive::config::MethodConfig;
use pace_executive::events::{EndReason, GapCause};
use pace_executive::oracle::RobotouilleOracle;
use pace_executive::run::{RunSpec, Summary, run_episode};
use pace_llm_bridge::synthetic::{Faults, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{Dialect, ServerConfig};
use pace_sim::Problem;

const SCALE: f64 = 0.02;

fn run_with(faults: Faults) -> Summary {
    run_traced(faults, None)
}

fn run_traced(faults: Faults, trace: Option<std::path::PathBuf>) -> Summary {
    let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let cfg = SyntheticConfig {
        tokens_per_s: 150.0 / SCALE,
        ttft_base: Duration::from_secs_f64(0.06 * SCALE),
        prefill_tokens_per_s: 20_000.0 / SCALE,
        faults,
        ..SyntheticConfig::default()
    };
    let oracle = Arc::new(RobotouilleOracle::new(problem.clone()));
    let server = SyntheticServer::start(cfg, oracle).unwrap();
    let mut sc = ServerConfig::new(server.url(), Dialect::Vllm);
    sc.stall_timeout = Duration::from_secs(5);
    let mut spec = RunSpec::new(Arc::new(problem), MethodConfig::preset("pace").unwrap(), sc);
    spec.time_scale = SCALE;
    spec.trace = trace;
    run_episode(&spec).expect("the run itself starts")
}

#[test]
fn a_slow_prefill_is_a_prefill_gap_and_the_budget_leaves_room_for_it() {
    // Every request waits 1.5 nominal s for its first token (a CPU server's prefill):
    // over the stall limit, but not a wait between tokens.
    let trace =
        std::env::temp_dir().join(format!("pace-tests-prefill-{}.jsonl", std::process::id()));
    let s = run_traced(
        Faults {
            slow_first_token: Some(Duration::from_secs_f64(1.5 * SCALE)),
            ..Faults::default()
        },
        Some(trace.clone()),
    );
    let recs = pace_tests::take_trace(&trace);
    let causes: Vec<_> = s.records.iter().map(|r| (r.gap_cause, r.gap_s)).collect();
    assert!(s.steps >= 3, "{s:?}");
    assert!(
        s.records
            .iter()
            .any(|r| r.gap_cause == Some(GapCause::Prefill)),
        "no prefill gap: {causes:?}"
    );
    assert!(
        s.records
            .iter()
            .all(|r| r.gap_cause != Some(GapCause::ServerStall)),
        "a prefill taken for a stall: {causes:?}"
    );
    // After the first thought the grants leave room for the measured overhead: at least
    // the 1.5 s wait, never less than the paper's 0.2 s floor.
    let grants: Vec<&serde_json::Value> = recs
        .iter()
        .filter(|r| r["kind"] == "grant" && r["reason"] != "stop")
        .collect();
    assert_eq!(grants[0]["overhead_s"], 0.2, "{}", grants[0]);
    assert!(
        grants[2..]
            .iter()
            .all(|g| g["overhead_s"].as_f64().unwrap() >= 1.5),
        "{grants:?}"
    );
}

#[test]
fn a_stalling_server_makes_gaps_with_cause_server_stall() {
    // Every thought stalls for 2 nominal s after 20 tokens: over the 1 s stall limit.
    let s = run_with(Faults {
        stall: Some((20, Duration::from_secs_f64(2.0 * SCALE))),
        ..Faults::default()
    });
    assert!(s.steps >= 2, "{s:?}");
    assert!(
        s.records
            .iter()
            .any(|r| r.gap_cause == Some(GapCause::ServerStall)),
        "no server_stall gap: {:?}",
        s.records
            .iter()
            .map(|r| (&r.gap_cause, r.gap_s))
            .collect::<Vec<_>>()
    );
}

#[test]
fn persistent_http_500_ends_the_episode_with_a_clear_error_and_nothing_dispatched() {
    let s = run_with(Faults {
        http_status: Some(500),
        ..Faults::default()
    });
    assert_eq!(s.steps, 0, "{s:?}");
    assert!(!s.success);
    assert_eq!(s.end, EndReason::ServerErrors);
    let detail = s.end_detail.as_deref().unwrap_or_default();
    assert!(detail.contains("server error (3 in a row"), "{detail}");
    assert!(detail.contains("500"), "{detail}");
    assert_eq!(s.server_errors, 3);
}

#[test]
fn malformed_sse_is_reported_with_its_line() {
    let s = run_with(Faults {
        malformed_after: Some(5),
        ..Faults::default()
    });
    assert_eq!(s.steps, 0, "{s:?}");
    assert_eq!(s.end, EndReason::ServerErrors);
    let detail = s.end_detail.as_deref().unwrap_or_default();
    assert!(detail.to_lowercase().contains("malformed"), "{detail}");
}

#[test]
fn a_server_that_is_down_is_a_clear_error() {
    let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let closed = pace_llm_bridge::real_server::ClosedPort::bind().unwrap();
    let mut sc = ServerConfig::new(closed.url(), Dialect::OpenAi);
    sc.connect_retries = 1;
    sc.retry_backoff = Duration::from_millis(10);
    let mut spec = RunSpec::new(Arc::new(problem), MethodConfig::preset("pace").unwrap(), sc);
    spec.time_scale = SCALE;
    let s = run_episode(&spec).expect("the run itself starts");
    assert_eq!(s.steps, 0);
    assert_eq!(s.end, EndReason::ServerErrors);
    let detail = s.end_detail.as_deref().unwrap_or_default().to_lowercase();
    assert!(
        detail.contains("connect") || detail.contains("refused"),
        "{detail}"
    );
    // Nothing ran: the episode's time is its (failed) thinking, measured and analytic.
    assert_eq!(s.pipeline_measured_s, s.pipeline_model_s);
}
