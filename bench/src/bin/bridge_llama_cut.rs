//! Cut-to-first-answer-token on a real llama-server (SmolLM2-135M, CPU): the portable
//! method (close the stream, second request with the early-stopping sentence and
//! `</think>`) versus llama.cpp's live `reasoning_end` control (the server forces the
//! sentence and `</think>` into the running stream). Needs the provisioned server
//! (`llm-bridge/tests/real-server/provision.sh`).
//!
//! `cargo run --release -p pace-bench --bin bridge_llama_cut [-- CUTS_PER_METHOD]`

use pace_llm_bridge::real_server::LlamaServer;
use pace_llm_bridge::{
    Delimiters, Dialect, EndedBy, EventKind, ServerConfig, Session, StopReason, Template, ThinkEnd,
    ThinkRequest,
};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    let server = LlamaServer::start(2, 4096, &[]).unwrap_or_else(|e| panic!("{e}"));
    let user = "You are a robot in a kitchen.\nValid Actions:\nmove(robot1, table1, stove1)\npick(robot1, lettuce1)\n\nThink, then answer with one line `Action: <one valid action>`.";
    let prompt = Template::ChatMl.apply(None, user, &Delimiters::default());
    let mut out = serde_json::Map::new();
    for (name, end) in [
        ("portable", ThinkEnd::Portable),
        ("live_control", ThinkEnd::LiveControl),
    ] {
        let mut cfg = ServerConfig::new(server.url(), Dialect::LlamaCpp);
        cfg.think_end = end;
        let mut s = Session::new(cfg).expect("session");
        let mut req = ThinkRequest::new(prompt.clone(), 4000);
        req.c_output = 8;
        req.sampling.temperature = 0.0;
        req.sampling.extra.insert("ignore_eos".into(), true.into());
        let mut warm = req.clone();
        warm.hard_budget = 1;
        s.think(&warm).expect("warm-up");
        let (mut first, mut lat, mut thinking_tok) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..n {
            // Cut from another thread once 8 thinking tokens have streamed (mid-decode,
            // whatever the CPU load does to prefill time).
            let cutter = s.cutter();
            let (tx, rx) = std::sync::mpsc::channel::<()>();
            let h = std::thread::spawn(move || {
                if rx.recv().is_ok() {
                    cutter.cut();
                }
            });
            let mut tx = Some(tx);
            let o = s
                .think_with(&req, &mut |ev| {
                    if ev.kind == EventKind::Thinking
                        && ev.tokens >= 8
                        && let Some(tx) = tx.take()
                    {
                        let _ = tx.send(());
                    }
                })
                .expect("think");
            drop(tx);
            h.join().expect("cutter");
            assert_eq!(o.stop_reason, StopReason::Cut);
            if end == ThinkEnd::LiveControl {
                assert_eq!(
                    o.ended_by,
                    EndedBy::Server,
                    "live control must end the thought: {o:?}"
                );
            }
            first.push(o.timings.cut_to_first_answer_token_ms.expect("answer"));
            lat.push(o.timings.cut_latency_us.expect("latency") / 1e3);
            thinking_tok.push(f64::from(o.thinking_tokens));
        }
        out.insert(
            name.into(),
            serde_json::json!({
                "cuts": n,
                "cut_to_first_answer_token_ms_median": median(&mut first),
                "cut_to_first_answer_token_ms_max": first.iter().cloned().fold(0.0, f64::max),
                "cut_ack_ms_median": median(&mut lat),
                "thinking_tokens_median": median(&mut thinking_tok),
            }),
        );
    }
    println!(
        "{}",
        serde_json::json!({"bench": "bridge_llama_cut", "server": "llama-server SmolLM2-135M Q4_1, 2 threads", "methods": out})
    );
}
