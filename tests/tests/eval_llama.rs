//! `pace eval` against a real `llama-server` (SmolLM2-135M on CPU, provisioned by the
//! README's test command): real streaming, cuts and timings flow into the same episode
//! records and tables as the synthetic model's. The tiny model is no planner, and a full
//! suite on one CPU takes hours, so the methods here are two short TOML variants of the
//! paper's (two steps each); success is not asserted.

use clap::Parser as _;
use pace_llm_bridge::real_server::LlamaServer;

#[test]
fn an_eval_of_two_methods_runs_against_llama_server() {
    let server = LlamaServer::start(2, 4096, &[])
        .unwrap_or_else(|e| panic!("real llama-server unavailable: {e}"));
    let dir = std::env::temp_dir().join(format!("pace-eval-llama-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut methods = Vec::new();
    for (base, name) in [("pace", "pace-short"), ("react", "react-short")] {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(
            &p,
            format!(
                "base = \"{base}\"\nname = \"{name}\"\nstep_limit_factor = 0.2\nmax_exhausted = 20\n{}",
                // ReAct's visible thought, short: the tiny model on one CPU writes about
                // 30 tokens a second, and 1024 per try would take minutes.
                if base == "react" { "max_thought_tokens = 48\n" } else { "" }
            ),
        )
        .unwrap();
        methods.push(p.display().to_string());
    }
    let out = dir.join("out");
    let argv = [
        "pace",
        "eval",
        "--server",
        &server.url(),
        "--dialect",
        "llamacpp",
        "--budgets",
        "executive",
        "--time-scale",
        "0.25",
        "--methods",
        &methods.join(","),
        "--tasks",
        "0_cheese_sandwich",
        "--seeds",
        "42",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    let code = pace_executive::cli::run(pace_executive::cli::Cli::parse_from(argv));
    assert_eq!(
        pace_tests::exit_code_number(code),
        0,
        "{}",
        server.log_tail(20)
    );
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(out.join("episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r["run"]["clock"], "real");
        assert_eq!(r["run"]["server"]["dialect"], "llamacpp");
        assert!(r["run"]["model"].is_null(), "no synthetic model: {r}");
        let m = &r["metrics"];
        assert!(
            m["steps"].as_u64().unwrap() > 0 || m["end"] != "goal",
            "{r}"
        );
        assert!(
            m["think_s"].as_f64().unwrap() > 0.0,
            "real thinking took time: {r}"
        );
    }
    let pace = rows.iter().find(|r| r["method"] == "pace-short").unwrap();
    assert!(
        pace["metrics"]["think_tokens"].as_u64().unwrap() > 0,
        "{pace}"
    );
    let md = std::fs::read_to_string(out.join("table-main.md")).unwrap();
    assert!(
        md.contains("real server") && md.contains("pace-short"),
        "{md}"
    );
    assert!(
        !md.contains("property of the"),
        "no simulation label on a real model: {md}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
