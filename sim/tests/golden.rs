//! Every golden trace recorded from Robotouille's Python environment replays identically:
//! observation, valid actions, true predicates, special effects and `done` at every step.

use pace_sim::Problem;
use serde_json::Value;

fn fixtures() -> Vec<(String, Value)> {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/traces/synchronous"
    );
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let text = std::fs::read_to_string(&path).unwrap();
            out.push((
                path.display().to_string(),
                serde_json::from_str(&text).unwrap(),
            ));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(out.len(), 20, "expected the 20 golden traces");
    out
}

fn compare(file: &str, t: u64, field: &str, ours: &Value, golden: &Value) {
    assert_eq!(
        ours, golden,
        "{file}: step {t}: field `{field}` differs\nours:   {ours}\ngolden: {golden}"
    );
}

#[test]
fn golden_traces_replay_identically() {
    for (file, trace) in fixtures() {
        let task = trace["task"].as_str().unwrap();
        let seed = trace["seed"].as_u64().unwrap();
        let problem = Problem::load_instance(task, Some(seed)).unwrap();
        assert_eq!(
            problem.step_limit(),
            trace["max_steps_effective"].as_u64().map(|v| v as u32)
        );
        let mut state = problem.initial_state();
        let initial = serde_json::to_value(problem.trace_record(&state, 0, None)).unwrap();
        for field in [
            "observation",
            "valid_actions",
            "true_predicates",
            "special_effects",
            "done",
        ] {
            compare(&file, 0, field, &initial[field], &trace["initial"][field]);
        }
        let mut prev_valid = problem.valid_action_texts(&state);
        for step in trace["steps"].as_array().unwrap() {
            let t = step["t"].as_u64().unwrap();
            let text = step["action"].as_str().unwrap();
            let index = prev_valid.iter().position(|a| a == text).unwrap();
            assert_eq!(
                Some(index as u64),
                step["action_index"].as_u64(),
                "{file}: step {t}"
            );
            let action = problem.parse_action(&state, text).unwrap();
            let outcome = problem.step(&mut state, &action).unwrap();
            let ours = serde_json::to_value(problem.trace_record(
                &state,
                t as u32,
                Some((text.to_owned(), index)),
            ))
            .unwrap();
            for field in [
                "action",
                "action_index",
                "observation",
                "valid_actions",
                "true_predicates",
                "special_effects",
                "done",
            ] {
                compare(&file, t, field, &ours[field], &step[field]);
            }
            assert_eq!(outcome.done, step["done"].as_bool().unwrap());
            prev_valid = problem.valid_action_texts(&state);
        }
        assert!(
            problem.is_goal(&state),
            "{file}: plan does not reach the goal"
        );
    }
}
