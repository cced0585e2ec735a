//! End-to-end: `pace run`'s loop against the in-process synthetic server and the
//! simulated actuator. No test asserts an upper bound on time.

use pace_executive::episode::{self, EpisodeOptions};
use pace_executive::events::{GapCause, ThoughtEnd};

fn args(method: &str, time_scale: f64) -> EpisodeOptions {
    EpisodeOptions {
        method: method.into(),
        time_scale,
        ..EpisodeOptions::default()
    }
}

#[test]
fn pace_hides_thinking_behind_execution() {
    let s = episode::run(&args("pace", 0.02)).expect("run");
    assert!(s.steps > 0, "{s:?}");
    assert!(s.hiding_rate > 0.0, "hiding {}", s.hiding_rate);
    assert!(
        s.pipeline_measured_s < s.serial_model_s,
        "measured {} serial {}",
        s.pipeline_measured_s,
        s.serial_model_s
    );
    assert!(s.think_s > 0.0 && s.exec_s > 0.0);
    let v = serde_json::to_value(&s).unwrap();
    for k in [
        "success",
        "steps",
        "think_s",
        "exec_s",
        "gap_s",
        "pipeline_measured_s",
        "pipeline_model_s",
        "serial_model_s",
        "hiding_rate",
        "cuts",
        "gap_misses",
        "jitter_us",
        "time_scale",
        "method",
        "instance",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
}

#[test]
fn serial_methods_hide_nothing() {
    let s = episode::run(&args("react-think-hb512", 0.01)).expect("run");
    assert!(s.steps > 0);
    assert_eq!(s.hiding_rate, 0.0);
}

#[test]
fn every_preset_runs() {
    for &m in pace_executive::config::PRESETS {
        let m = if m == "fixed-N" { "fixed-50" } else { m };
        let s = episode::run(&args(m, 0.005)).unwrap_or_else(|e| panic!("{m}: {e}"));
        assert!(s.steps > 0, "{m}: {s:?}");
        assert_eq!(s.method, m);
    }
}

#[test]
fn a_failed_action_is_a_misprediction_and_raises_alpha() {
    let mut a = args("pace", 0.02);
    a.fail_steps = vec![1, 2, 3, 4];
    let s = episode::run(&a).expect("run");
    assert!(s.mispredictions >= 1, "{s:?}");
    // The thought granted after the failure carries a higher alpha than the one before.
    let alphas: Vec<f64> = s.records.iter().map(|r| r.alpha).collect();
    assert!(
        alphas.windows(2).any(|w| w[1] > w[0]),
        "alpha never rose: {alphas:?}"
    );
}

#[test]
fn trace_and_gantt_are_written() {
    let dir = std::env::temp_dir();
    let t = dir.join(format!("pace-e2e-{}.jsonl", std::process::id()));
    let g = dir.join(format!("pace-e2e-{}.svg", std::process::id()));
    let mut a = args("pace", 0.01);
    a.trace = Some(t.clone());
    a.gantt = Some(g.clone());
    let s = episode::run(&a).expect("run");
    let text = std::fs::read_to_string(&t).unwrap();
    let recs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let steps = recs.iter().filter(|r| r["kind"] == "step").count();
    assert_eq!(steps as u32, s.steps);
    assert_eq!(recs.last().unwrap()["kind"], "summary");
    let svg = std::fs::read_to_string(&g).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    // One titled bar per step.
    assert!(svg.matches("<title>").count() as u32 >= s.steps, "{svg}");
    let _ = std::fs::remove_file(t);
    let _ = std::fs::remove_file(g);
}

#[test]
fn a_slow_model_overruns_and_is_cut_at_the_deadline() {
    // 10 tokens/s: the deadline cut comes after the minimum thought (b_min / v = 3 s)
    // and the 30-token answer takes 3 s more, longer than any action, and a fixed budget
    // does not shrink with the speed, so thoughts run into the deadline. (At 5 tokens/s
    // a token took 0.2 nominal s, so close to the 0.25 s stall limit that a loaded
    // machine turned the gaps into `server_stall`.)
    let mut a = args("fixed-600", 0.02);
    a.synthetic_tokens_per_s = 10.0;
    let s = episode::run(&a).expect("run");
    assert!(
        s.records
            .iter()
            .any(|r| r.gap_cause == Some(GapCause::Overrun)),
        "no overrun gap: {s:?}"
    );
    assert!(
        s.records
            .iter()
            .any(|r| r.stop_reason == ThoughtEnd::DeadlineCut),
        "no deadline cut: {s:?}"
    );
    assert!(s.gap_misses > 0);
}

#[test]
fn a_toml_method_file_is_used() {
    let path = std::env::temp_dir().join(format!("pace-e2e-{}.toml", std::process::id()));
    std::fs::write(&path, "base = \"fixed-100\"\nname = \"mine\"\n").unwrap();
    let mut a = args("pace", 0.005);
    a.config = Some(path.clone());
    let s = episode::run(&a).expect("run");
    assert_eq!(s.method, "mine");
    assert!(s.records.iter().all(|r| r.soft == 100), "{s:?}");
    let _ = std::fs::remove_file(path);
}

#[test]
fn pace_run_over_the_chat_endpoint() {
    // `pace run --server URL --dialect vllm --endpoint chat` against a synthetic server
    // with the planner as its oracle: every request goes to /v1/chat/completions.
    use pace_llm_bridge::synthetic::SyntheticServer;
    let scale = 0.02;
    let oracle =
        pace_executive::oracle::RobotouilleOracle::load("synchronous/0_cheese_sandwich", 42)
            .expect("oracle");
    let cfg = episode::synthetic_config(42, 150.0, scale);
    let server = SyntheticServer::start(cfg, std::sync::Arc::new(oracle)).expect("server");
    let mut a = args("pace", scale);
    a.server = Some(server.url());
    a.dialect = "vllm".into();
    a.endpoint = "chat".into();
    let s = episode::run(&a).expect("run");
    assert!(s.steps > 0 && s.think_s > 0.0, "{s:?}");
    let log = server.stats().log;
    assert!(log.len() >= 2, "{log:?}");
    assert!(log.iter().all(|r| r.endpoint == "chat"), "{log:?}");
    assert!(log.iter().any(|r| r.mode == "think"));
    // The executive's system and user messages, not a templated prompt.
    assert_eq!(log[0].body["messages"][0]["role"], "system");
    assert!(log[0].body.get("prompt").is_none());
    // A wrong endpoint is an option error; virtual time has no endpoint.
    a.endpoint = "x".into();
    assert!(episode::run(&a).is_err());
    let mut v = args("pace", scale);
    v.clock = "virtual".into();
    v.endpoint = "chat".into();
    assert!(episode::run(&v).is_err());
}

#[test]
fn the_threads_run_on_the_configured_cores() {
    // The execution thread and the watchdog on the last core, the reasoning thread on
    // core 0 (the reverse of the defaults on a two-core machine); pinning under `warn`
    // needs no privilege. Each thread reports sched_getcpu when it ends.
    let last = pace_drivers::rt::online_cores() - 1;
    let a = EpisodeOptions {
        rt: "warn".into(),
        exec_core: last,
        reason_core: 0,
        ..args("pace", 0.01)
    };
    let s = episode::run(&a).expect("run");
    let c = &s.cores;
    assert_eq!((c.exec_core, c.reason_core), (last, 0));
    assert_eq!(c.exec_ran_on, Some(last), "{c:?}");
    assert_eq!(c.watchdog_ran_on, Some(last), "{c:?}");
    assert_eq!(c.reason_ran_on, Some(0), "{c:?}");
    let v = serde_json::to_value(&s).unwrap();
    assert_eq!(v["cores"]["exec_ran_on"], serde_json::json!(last));
}

#[test]
fn a_core_that_does_not_exist_is_refused_before_the_run_naming_the_cores() {
    let n = pace_drivers::rt::online_cores();
    for (a, option) in [
        (
            EpisodeOptions {
                exec_core: n,
                ..args("pace", 0.01)
            },
            "--exec-core",
        ),
        (
            EpisodeOptions {
                reason_core: n + 7,
                ..args("pace", 0.01)
            },
            "--reason-core",
        ),
    ] {
        let e = episode::check(&a).unwrap_err().to_string();
        assert!(e.contains(option), "{e}");
        assert!(e.contains(&format!("{n} online cores")), "{e}");
        let e = episode::run(&a).unwrap_err().to_string();
        assert!(e.contains(option), "{e}");
    }
}

#[test]
fn a_reasoning_thread_that_panics_is_restarted_and_the_episode_goes_on() {
    let dir = std::env::temp_dir().join(format!("pace-stage-restart-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("trace.jsonl");
    let a = EpisodeOptions {
        inject_reasoner_panics: 2,
        trace: Some(trace.clone()),
        ..args("pace", 0.02)
    };
    let s = episode::run(&a).expect("the episode survives two panics");
    assert_eq!(s.stage_restarts, 2, "{s:?}");
    assert!(["goal", "step limit"].contains(&s.end.as_str()), "{s:?}");
    assert!(s.steps >= 3, "{s:?}");
    // Every dispatch still followed a valid proposal of its job.
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut valid = std::collections::BTreeSet::new();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        match v["kind"].as_str() {
            Some("proposal") => {
                valid.insert(v["job"].as_u64());
            }
            Some("dispatch") => assert!(valid.contains(&v["job"].as_u64()), "{v}"),
            _ => {}
        }
    }
    assert!(
        text.contains("\"stage_restarts\":2"),
        "the summary record counts them"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn past_its_restart_limit_a_dying_stage_stops_the_episode_with_a_typed_error() {
    use pace_executive::episode::EpisodeError;
    use pace_executive::run::RunError;
    let a = EpisodeOptions {
        inject_reasoner_panics: 10,
        stage_restarts: 1,
        ..args("pace", 0.02)
    };
    match episode::run(&a) {
        Err(EpisodeError::Run(RunError::StageFailed { stage, restarts })) => {
            assert_eq!((stage, restarts), ("reasoning", 1));
        }
        other => panic!("expected a stage failure, got {other:?}"),
    }
}
