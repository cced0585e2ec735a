//! Cut-to-first-answer-token on a real llama-server (SmolLM2-135M, CPU): the portable
//! method (close the stream, second request with the early-stopping sentence and
//! `</think>`) versus llama.cpp's live `reasoning_end` control (the server forces the
//! sentence and `</think>` into the running stream), and on the chat endpoint (a second
//! llama-server with `--jinja` and `llm-bridge/tests/real-server/think.jinja`, so the
//! thought streams as `reasoning_content`) the assistant-prefix continuation
//! (`continue_final_message`) versus the portable fallback (a fresh request carrying the
//! thought). Needs the provisioned server (`llm-bridge/tests/real-server/provision.sh`).
//!
//! `cargo run --release -p pace-bench --bin bridge_llama_cut [-- CUTS_PER_METHOD]`

use pace_llm_bridge::real_server::LlamaServer;
use pace_llm_bridge::{
    ChatAnswer, Delimiters, Dialect, EndedBy, Endpoint, EventKind, ServerConfig, Session,
    StopReason, Template, ThinkEnd, ThinkRequest,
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
    let template = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../llm-bridge/tests/real-server/think.jinja"
    );
    let chat_server = LlamaServer::start(2, 4096, &["--jinja", "--chat-template-file", template])
        .unwrap_or_else(|e| panic!("{e}"));
    let user = "You are a robot in a kitchen.\nValid Actions:\nmove(robot1, table1, stove1)\npick(robot1, lettuce1)\n\nThink, then answer with one line `Action: <one valid action>`.";
    let mut out = serde_json::Map::new();
    for (name, end, endpoint, answer) in [
        (
            "portable",
            ThinkEnd::Portable,
            Endpoint::Completions,
            ChatAnswer::Auto,
        ),
        (
            "live_control",
            ThinkEnd::LiveControl,
            Endpoint::Completions,
            ChatAnswer::Auto,
        ),
        (
            "chat_continue",
            ThinkEnd::Portable,
            Endpoint::Chat,
            ChatAnswer::Continue,
        ),
        (
            "chat_fallback",
            ThinkEnd::Portable,
            Endpoint::Chat,
            ChatAnswer::Fallback,
        ),
    ] {
        let url = match endpoint {
            Endpoint::Completions => server.url(),
            Endpoint::Chat => chat_server.url(),
        };
        let mut cfg = ServerConfig::new(url, Dialect::LlamaCpp);
        cfg.think_end = end;
        cfg.endpoint = endpoint;
        cfg.chat_answer = answer;
        let mut s = Session::new(cfg).expect("session");
        let mut req =
            ThinkRequest::from_template(Template::ChatMl, None, user, &Delimiters::default(), 4000);
        req.c_output = 8;
        req.sampling.temperature = 0.0;
        req.sampling.extra.insert("ignore_eos".into(), true.into());
        let mut warm = req.clone();
        warm.hard_budget = 1;
        s.think(&warm).expect("warm-up");
        let (mut first, mut lat, mut thinking_tok) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            // A new step each time: no cut is answered from the prefix cache of the one
            // before (the same thought would be, on the chat endpoint, in another slot).
            let step = format!("Step {}. {user}", i + 1);
            let mut req = req.clone();
            req.prompt = Template::ChatMl.apply(None, &step, &Delimiters::default());
            if let Some(c) = req.chat.as_mut() {
                c.user = step;
            }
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
            if endpoint == Endpoint::Chat {
                assert_eq!(o.chat_answer, Some(answer), "{o:?}");
            }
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
