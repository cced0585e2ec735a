//! One short episode against a real `llama-server` (SmolLM2-135M on CPU, provisioned by
//! `llm-bridge/tests/real-server/provision.sh`, which the README's test command runs):
//! real streaming, real budget truncation and deadline cuts by the watchdog, real
//! (mostly poor) answers fed back when invalid, and the episode ends by a rule of the
//! loop, not by a crash. The tiny model is no planner: success is not asserted.

use pace_executive::episode::{self, EpisodeOptions};
use pace_llm_bridge::real_server::LlamaServer;

#[test]
fn a_short_episode_runs_against_llama_server() {
    let server = LlamaServer::start(2, 4096, &[])
        .unwrap_or_else(|e| panic!("real llama-server unavailable: {e}"));
    // Two steps (cheese sandwich: 10 x 0.2), and patience with a tiny model's answers (about
    // one in ten names a valid action) so the episode reaches its step limit rather than
    // exhausting its proposals. Each thought re-reads a ~1,500-token prompt on 2 CPU cores,
    // so this takes minutes.
    let method = std::env::temp_dir().join(format!("pace-llama-{}.toml", std::process::id()));
    std::fs::write(
        &method,
        "base = \"pace\"\nname = \"pace-llama-test\"\nstep_limit_factor = 0.2\nmax_tries_per_step = 5\nmax_exhausted = 20\n",
    )
    .unwrap();
    let trace = std::env::temp_dir().join(format!("pace-llama-{}.jsonl", std::process::id()));
    let a = EpisodeOptions {
        config: Some(method.clone()),
        // A 3 s move takes 0.75 s: short windows for a CPU model, so thoughts are cut.
        time_scale: 0.25,
        server: Some(server.url()),
        dialect: "llamacpp".into(),
        trace: Some(trace.clone()),
        ..EpisodeOptions::default()
    };
    let s = episode::run(&a).unwrap_or_else(|e| panic!("episode: {e}\n{}", server.log_tail(20)));
    let text = std::fs::read_to_string(&trace).unwrap();
    let _ = std::fs::remove_file(&trace);
    let _ = std::fs::remove_file(&method);
    assert!(
        ["step limit", "goal", "proposals exhausted"].contains(&s.end.as_str()),
        "ended with {:?}: {s:?}",
        s.end
    );
    let recs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let answered: Vec<&serde_json::Value> = recs
        .iter()
        .filter(|r| r["kind"] == "proposal" || r["kind"] == "rejected")
        .collect();
    assert!(!answered.is_empty(), "no thought finished");
    // Real tokens streamed, and every thought stopped at its hard budget or was cut.
    assert!(answered.iter().any(|r| r["tokens"].as_u64().unwrap() > 0));
    for r in &answered {
        assert!(
            r["tokens"].as_u64().unwrap() <= r["hard"].as_u64().unwrap(),
            "over the hard budget: {r}"
        );
        assert!(!r["answer"].as_str().unwrap().is_empty() || r["kind"] == "rejected");
    }
    assert!(
        answered.iter().any(|r| r["cut"] == true),
        "no thought was cut: {answered:?}"
    );
    assert_eq!(recs.last().unwrap()["kind"], "summary");
    eprintln!(
        "llama-server episode: end {}, {} steps, {} invalid, {} deadline cuts, cut total p99 {:.0} us",
        s.end, s.steps, s.invalid, s.deadline_cuts, s.cut_total_us.p99
    );
}
