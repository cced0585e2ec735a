//! `pace sim ...` from the outside: `trace` reproduces the golden traces record for record,
//! `solve --json` has its keys, bad input is a clear error with a non-zero exit.

use std::process::Command;

use serde_json::Value;

fn pace(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pace"))
        .args(args)
        .output()
        .expect("run pace")
}

const TRACES: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../sim/tests/fixtures/traces/synchronous"
);

#[test]
fn trace_output_equals_the_golden_records() {
    for name in [
        "1_lettuce_sandwich_42",
        "4_cheeseburger_84",
        "9_onion_cheese_burger_and_lettuce_tomato_chicken_sandwich_42",
    ] {
        let file = format!("{TRACES}/{name}.json");
        let golden: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let task = golden["task"].as_str().unwrap();
        let seed = golden["seed"].to_string();
        let out = pace(&[
            "sim",
            "trace",
            "--task",
            task,
            "--seed",
            &seed,
            "--actions",
            &file,
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let records: Vec<Value> = String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let mut expected = vec![golden["initial"].clone()];
        expected.extend(golden["steps"].as_array().unwrap().iter().cloned());
        assert_eq!(records.len(), expected.len(), "{name}");
        for (ours, theirs) in records.iter().zip(&expected) {
            // Canonical comparison: same keys, same values.
            assert_eq!(ours, theirs, "{name}: record t={}", theirs["t"]);
            assert_eq!(
                ours.as_object().unwrap().keys().collect::<Vec<_>>(),
                theirs.as_object().unwrap().keys().collect::<Vec<_>>(),
                "{name}: key order"
            );
        }
    }
}

#[test]
fn solve_json_reports_an_optimal_plan() {
    let out = pace(&[
        "sim",
        "solve",
        "--task",
        "synchronous/0_cheese_sandwich",
        "--seed",
        "42",
        "--json",
    ]);
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["length"], 7);
    assert_eq!(v["optimal"], true);
    assert_eq!(v["plan"].as_array().unwrap().len(), 7);
    assert!(v["expanded"].as_u64().unwrap() > 0);
    assert!(v["seconds"].as_f64().unwrap() >= 0.0);

    // The unseeded base task solves in 8.
    let out = pace(&[
        "sim",
        "solve",
        "--task",
        "synchronous/0_cheese_sandwich",
        "--json",
    ]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["length"], 8);
}

#[test]
fn invalid_actions_in_a_trace_consume_no_step() {
    let dir = TempDir::new("pace-sim-cli");
    let actions = dir.0.join("actions.txt");
    std::fs::write(
        &actions,
        "Juggle robot1\nMove robot1 from table1 to board1\n",
    )
    .unwrap();
    let out = pace(&[
        "sim",
        "trace",
        "--task",
        "synchronous/0_cheese_sandwich",
        "--seed",
        "42",
        "--actions",
        actions.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("The action 'Juggle robot1' is not valid."),
        "{stderr}"
    );
    let records: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 2);
    assert_eq!(records[1]["t"], 1);
    assert_eq!(records[1]["action_index"], 0);
}

#[test]
fn bad_input_is_a_clear_error() {
    let out = pace(&[
        "sim",
        "solve",
        "--task",
        "synchronous/42_pizza",
        "--seed",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown instance"));

    let dir = TempDir::new("pace-sim-cli-bad");
    let env = dir.0.join("kitchen.json");
    std::fs::write(
        &env,
        "{\n  \"stations\": [ {\"name\": \"table\", \"x\": \"zero\"} ]\n}\n",
    )
    .unwrap();
    let out = pace(&["sim", "solve", "--instance", env.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("kitchen.json:2:") && stderr.contains("stations[0].x"),
        "{stderr}"
    );
}

/// A folder of its own under the system's temporary folder, removed when dropped (also
/// when the test fails).
struct TempDir(std::path::PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
