//! `pace run --clock virtual`: deterministic, and in step with real time wherever no
//! decision hinges on sub-millisecond timing.

use pace_executive::episode::{self, EpisodeOptions};
use pace_executive::events::{EndReason, GrantReason, StepOutcome};
use pace_executive::run::Summary;

fn virtual_run(method: &str) -> EpisodeOptions {
    EpisodeOptions {
        method: method.into(),
        clock: "virtual".into(),
        ..EpisodeOptions::default()
    }
}

fn actions(s: &Summary) -> Vec<&str> {
    s.records.iter().map(|r| r.action.as_str()).collect()
}

#[test]
fn two_virtual_runs_of_a_seed_are_identical_to_the_bit() {
    let dir = std::env::temp_dir();
    let mut jsons = Vec::new();
    let mut traces = Vec::new();
    for i in 0..2 {
        let trace = dir.join(format!("pace-virtual-{}-{i}.jsonl", std::process::id()));
        let mut a = virtual_run("pace");
        a.fail_steps = vec![3];
        a.trace = Some(trace.clone());
        let s = episode::run(&a).expect("virtual run");
        jsons.push(serde_json::to_string(&s).unwrap());
        traces.push(std::fs::read_to_string(&trace).unwrap());
        let _ = std::fs::remove_file(trace);
    }
    assert_eq!(jsons[0], jsons[1]);
    assert_eq!(traces[0], traces[1]);
    // And it is a real episode: steps, a failed action and its misprediction re-plan.
    let s: serde_json::Value = serde_json::from_str(&jsons[0]).unwrap();
    assert!(s["steps"].as_u64().unwrap() > 3, "{s}");
    assert_eq!(s["records"][3]["outcome"], "failed");
    assert!(traces[0].contains(r#""reason":"misprediction""#));
    assert_eq!(s["prefix"], "virtual");
}

#[test]
fn a_virtual_trace_has_the_summary_s_steps() {
    let trace = std::env::temp_dir().join(format!("pace-virtual-t-{}.jsonl", std::process::id()));
    let mut a = virtual_run("pace");
    a.task = "synchronous/3_burger".into();
    a.seed = 84;
    a.trace = Some(trace.clone());
    let s = episode::run(&a).expect("virtual run");
    let recs = pace_tests::take_trace(&trace);
    let kind = |k: &str| recs.iter().filter(|r| r["kind"] == k).count();
    assert_eq!(kind("episode_start"), 1);
    assert_eq!(kind("step"), s.records.len());
    assert_eq!(kind("dispatch"), s.records.len());
    assert_eq!(kind("episode_end"), 1);
    assert_eq!(recs.last().unwrap()["kind"], "summary");
    // The trace's step records are the summary's.
    let first = recs.iter().find(|r| r["kind"] == "step").unwrap();
    assert_eq!(first["action"], s.records[0].action.as_str());
    assert_eq!(first["end_s"], s.records[0].end_s);
    assert_eq!(kind("cut") as u64, s.deadline_cuts + s.superseded_cuts);
    assert!(
        s.records
            .iter()
            .all(|r| r.outcome == StepOutcome::Succeeded)
    );
    assert!(matches!(
        s.end,
        EndReason::Goal | EndReason::StepLimit | EndReason::Exhausted
    ));
    assert!(
        recs.iter()
            .any(|r| r["kind"] == "grant" && r["reason"] == GrantReason::Pipelined.as_str())
    );
}

/// Where every thought ends well inside its window (a fixed budget of 100 tokens on a
/// model 4x the paper's speed) and for a serial baseline, the virtual run takes the
/// real run's actions step for step and their pipeline times agree within 2%. Real
/// time at time scale 0.2 (the per-request overheads the analytic model leaves out are
/// a small share there).
#[test]
fn virtual_and_real_time_take_the_same_steps_where_timing_decides_nothing() {
    for (method, tokens_per_s) in [("fixed-100", 600.0), ("react", 150.0)] {
        let mut real = EpisodeOptions {
            method: method.into(),
            time_scale: 0.2,
            synthetic_tokens_per_s: tokens_per_s,
            ..EpisodeOptions::default()
        };
        let r = episode::run(&real).expect("real-time run");
        real.clock = "virtual".into();
        let v = episode::run(&real).expect("virtual run");
        assert_eq!(
            r.deadline_cuts, 0,
            "{method}: a real thought ran into its deadline"
        );
        assert_eq!(actions(&r), actions(&v), "{method}");
        assert_eq!((r.invalid, r.end), (v.invalid, v.end), "{method}");
        let diff = (v.pipeline_measured_s - r.pipeline_measured_s).abs() / r.pipeline_measured_s;
        assert!(
            diff < 0.02,
            "{method}: pipeline real {} s, virtual {} s",
            r.pipeline_measured_s,
            v.pipeline_measured_s
        );
    }
}

#[test]
fn virtual_time_refuses_what_it_cannot_simulate() {
    let mut a = virtual_run("pace");
    a.server = Some("http://127.0.0.1:9".into());
    let e = episode::run(&a).unwrap_err();
    assert!(e.to_string().contains("--clock virtual"), "{e}");
    let mut a = virtual_run("pace");
    a.clock = "sundial".into();
    assert!(
        episode::run(&a)
            .unwrap_err()
            .to_string()
            .contains("unknown --clock")
    );
}

/// DESIGN section 5, read from the trace: a failed action makes the thought about its
/// predicted outcome a misprediction; that proposal is dropped and never dispatched, the
/// step is re-thought (`misprediction` grant) and its gap carries the `misprediction` cause.
#[test]
fn a_misprediction_is_dropped_re_planned_and_attributed_in_the_trace() {
    let trace = std::env::temp_dir().join(format!("pace-virtual-mp-{}.jsonl", std::process::id()));
    let mut a = virtual_run("pace");
    a.fail_steps = vec![3];
    a.trace = Some(trace.clone());
    let s = episode::run(&a).expect("virtual run");
    let recs = pace_tests::take_trace(&trace);
    let of = |kind: &str, step: u64| -> Vec<&serde_json::Value> {
        recs.iter()
            .filter(|r| r["kind"] == kind && r["step"] == step)
            .collect()
    };
    assert_eq!(of("step", 3)[0]["outcome"], "failed");
    assert_eq!(s.mispredictions, 1);
    // Step 4 was first thought about while step 3 ran (pipelined, on the predicted state)...
    let grants = of("grant", 4);
    let speculated = grants
        .iter()
        .find(|g| g["reason"] == "pipelined")
        .expect("a pipelined grant for step 4");
    let replanned = grants
        .iter()
        .find(|g| g["reason"] == "misprediction")
        .expect("a misprediction grant for step 4");
    assert!(replanned["job"].as_u64() > speculated["job"].as_u64());
    // ... and the one dispatch of step 4 runs the re-planned job, never the speculated one.
    let dispatches = of("dispatch", 4);
    assert_eq!(dispatches.len(), 1, "{dispatches:?}");
    assert_eq!(dispatches[0]["job"], replanned["job"]);
    assert!(
        !recs
            .iter()
            .any(|r| r["kind"] == "dispatch" && r["job"] == speculated["job"]),
        "the mispredicted proposal was dispatched"
    );
    // The idle time before step 4 is attributed to the misprediction.
    let gaps = of("gap", 4);
    assert_eq!(gaps.len(), 1, "{gaps:?}");
    assert_eq!(gaps[0]["cause"], "misprediction");
    assert_eq!(of("step", 4)[0]["gap_cause"], "misprediction");
    assert_eq!(
        s.records[4].gap_cause.map(|c| c.as_str()),
        Some("misprediction")
    );
}

/// A few instances of each of the 10 synchronous tasks' kinds (first, middle, last).
fn open_loop_instances() -> Vec<(String, u64)> {
    let tasks: Vec<String> = pace_sim::tasks()
        .into_iter()
        .filter(|t| t.category == "synchronous")
        .map(|t| t.task)
        .collect();
    [(0, 42), (3, 84), (6, 126), (9, 168)]
        .into_iter()
        .map(|(i, seed)| (tasks[i].clone(), seed))
        .collect()
}

/// The paper's IO baselines are open loop (METHODS.md): one request returns the whole
/// plan, its actions run in order without another request, only step 0 thinks, and the
/// episode ends at the goal, the step limit, the plan's end or its first invalid action.
/// Read from the virtual-time trace of `io` and `io-think` over a few instances.
#[test]
fn open_loop_io_runs_the_one_plan_in_virtual_time() {
    let mut ends = Vec::new();
    for method in ["io", "io-think"] {
        for (task, seed) in open_loop_instances() {
            let what = format!("{method} {task} {seed}");
            let trace = std::env::temp_dir().join(format!(
                "pace-virtual-io-{}-{method}-{seed}.jsonl",
                std::process::id()
            ));
            let mut a = virtual_run(method);
            a.task = task.clone();
            a.seed = seed;
            a.trace = Some(trace.clone());
            let s = episode::run(&a).unwrap_or_else(|e| panic!("{what}: {e}"));
            let recs = pace_tests::take_trace(&trace);
            let of = |kind: &str| -> Vec<&serde_json::Value> {
                recs.iter().filter(|r| r["kind"] == kind).collect()
            };
            // One request: the first grant; every later one is the plan's next action.
            let grants: Vec<_> = of("grant")
                .into_iter()
                .filter(|g| g["reason"] != "stop")
                .collect();
            assert_eq!(grants[0]["reason"], "first", "{what}");
            assert_eq!(grants[0]["think"], method == "io-think", "{what}");
            assert!(
                grants[1..]
                    .iter()
                    .all(|g| g["reason"] == GrantReason::PlanNext.as_str() && g["think"] == false),
                "{what}: {grants:?}"
            );
            // The steps are the plan's actions in order, each the answer of its job.
            let answers: Vec<_> = recs
                .iter()
                .filter(|r| r["kind"] == "proposal")
                .map(|r| (r["job"].clone(), r["answer"].clone()))
                .collect();
            let dispatched: Vec<_> = of("dispatch")
                .iter()
                .map(|d| (d["job"].clone(), d["action"].clone()))
                .collect();
            assert_eq!(dispatched, answers, "{what}");
            assert_eq!(dispatched.len(), s.records.len(), "{what}");
            // Thinking only on step 0 (the one request); the summary's thinking is it.
            for (i, r) in s.records.iter().enumerate() {
                if i == 0 {
                    assert!(r.think_s > 0.0, "{what}: {r:?}");
                } else {
                    assert_eq!((r.think_s, r.tokens), (0.0, 0), "{what} step {i}");
                }
            }
            let request_think = of("proposal")
                .first()
                .or(of("plan_invalid").first())
                .map(|p| p["think_s"].as_f64().unwrap())
                .unwrap();
            assert!((s.think_s - request_think).abs() < 1e-6, "{what}");
            if method == "io-think" {
                assert!(s.records.first().is_none_or(|r| r.tokens > 0), "{what}");
            }
            // A typed open-loop end, with the record that explains it.
            match s.end {
                EndReason::PlanInvalid => {
                    let bad = of("plan_invalid");
                    assert_eq!(bad.len(), 1, "{what}");
                    assert_eq!(s.end_detail.as_deref(), bad[0]["detail"].as_str(), "{what}");
                    assert!(!s.end_detail.as_deref().unwrap_or("").is_empty());
                }
                EndReason::PlanExhausted => assert_eq!(of("plan_exhausted").len(), 1, "{what}"),
                EndReason::Goal | EndReason::StepLimit => {}
                other => panic!("{what}: end {other}"),
            }
            assert_eq!(of("episode_end")[0]["end"], s.end.as_str(), "{what}");
            ends.push((what, s.end, s.steps));
        }
    }
    // With the uncalibrated model most plans go wrong early.
    assert!(
        ends.iter()
            .any(|(_, e, _)| matches!(e, EndReason::PlanInvalid | EndReason::PlanExhausted)),
        "{ends:?}"
    );
}

/// With a perfect model (p = 1) the one plan is the oracle's, and it reaches the goal.
#[test]
fn a_perfect_open_loop_plan_reaches_the_goal_in_virtual_time() {
    use pace_executive::config::MethodConfig;
    use pace_executive::oracle::RobotouilleOracle;
    use pace_executive::run::RunSpec;
    use pace_executive::run::virtual_time::{VirtualSetup, run_virtual};
    use std::sync::Arc;
    for (task, seed) in open_loop_instances() {
        let problem = pace_sim::Problem::load_instance(&task, Some(seed)).unwrap();
        let mut spec = RunSpec::new(
            Arc::new(problem.clone()),
            MethodConfig::preset("io").unwrap(),
            pace_llm_bridge::ServerConfig::new(
                "http://virtual.invalid",
                pace_llm_bridge::Dialect::Vllm,
            ),
        );
        spec.time_scale = 1.0;
        let model = pace_llm_bridge::synthetic::SyntheticConfig {
            p_floor: 1.0,
            p_ceil: 1.0,
            ..episode::synthetic_config(seed, 150.0, 1.0)
        };
        let setup = VirtualSetup {
            model,
            oracle: Arc::new(RobotouilleOracle::new(problem.clone())),
            faults: Default::default(),
        };
        let s = run_virtual(&spec, setup).expect("virtual run");
        let plan =
            pace_sim::plan::fast_plan(&problem, &problem.initial_state(), &Default::default())
                .unwrap();
        let want: Vec<String> = plan
            .actions
            .iter()
            .map(|a| problem.action_text(a))
            .collect();
        assert_eq!(actions(&s), want, "{task} {seed}");
        assert_eq!((s.end, s.success), (EndReason::Goal, true), "{task} {seed}");
        assert!(s.records[1..].iter().all(|r| r.think_s == 0.0));
    }
}

/// `io` in real time (threads, iceoryx2, the synthetic server over loopback) reaches a
/// typed open-loop end and takes the virtual run's steps (no decision hinges on timing:
/// one request, no deadline).
#[test]
fn open_loop_io_in_real_time_takes_the_virtual_run_s_steps() {
    for (task, seed) in open_loop_instances().into_iter().take(2) {
        let mut a = EpisodeOptions {
            method: "io".into(),
            task: task.clone(),
            seed,
            time_scale: 0.01,
            ..EpisodeOptions::default()
        };
        let r = episode::run(&a).expect("real-time run");
        a.clock = "virtual".into();
        let v = episode::run(&a).expect("virtual run");
        assert!(
            matches!(
                r.end,
                EndReason::PlanInvalid
                    | EndReason::PlanExhausted
                    | EndReason::Goal
                    | EndReason::StepLimit
            ),
            "{task} {seed}: {:?} {:?}",
            r.end,
            r.end_detail
        );
        assert_eq!(actions(&r), actions(&v), "{task} {seed}");
        assert_eq!(
            (r.end, &r.end_detail),
            (v.end, &v.end_detail),
            "{task} {seed}"
        );
        assert_eq!(r.decode_errors, 0);
        assert!(r.records.iter().skip(1).all(|x| x.think_s == 0.0), "{r:?}");
        assert!(r.records.first().is_none_or(|x| x.think_s > 0.0));
    }
}

/// `constrain_answers`: the paper profile names invalid actions, fed back as rejections;
/// with the answers constrained to the valid actions (virtual time: the in-process model
/// honours the choices as the server does) there is not one, on the same instances.
#[test]
fn constrained_answers_leave_no_invalid_proposal() {
    let method = std::env::temp_dir().join(format!("pace-constrained-{}.toml", std::process::id()));
    std::fs::write(
        &method,
        "base = \"pace\"\nname = \"pace-constrained\"\nconstrain_answers = true\n",
    )
    .unwrap();
    let (mut free, mut constrained, mut steps) = (0, 0, 0);
    for seed in [42, 84, 126] {
        let mut a = virtual_run("pace");
        a.profile = "paper".into();
        a.task = "synchronous/3_burger".into();
        a.seed = seed;
        free += episode::run(&a).expect("free run").invalid;
        a.config = Some(method.clone());
        let s = episode::run(&a).expect("constrained run");
        assert_eq!(s.method, "pace-constrained");
        constrained += s.invalid;
        steps += s.steps;
    }
    let _ = std::fs::remove_file(&method);
    assert!(
        free > 0,
        "the paper profile gave no invalid answer to constrain"
    );
    assert_eq!(constrained, 0, "{steps} steps");
    assert!(steps > 10);
}
