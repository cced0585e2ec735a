//! Cut latency over many cuts: a thread calls `Cutter::cut()` at a random moment while the
//! synthetic server streams at 150 tokens/s; the bridge reports the time from `cut()` to
//! the stream being abandoned (`cut_latency_us`) and to the first answer token. Then as
//! many deadline cuts (the session's own `deadline`, 10-30 ms into the thought): how late
//! the thought ended after its deadline. (The bridge tests check that these cuts happen;
//! how soon is measured here.)
//!
//! `cargo run --release -p pace-bench --bin bridge_cut [-- CUTS]`

use pace_llm_bridge::synthetic::{PromptListOracle, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{
    Delimiters, Dialect, ServerConfig, Session, StopReason, Template, ThinkRequest,
};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn pct(v: &[f64], p: f64) -> f64 {
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i]
}

fn main() {
    let cuts: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1000);
    let cfg = SyntheticConfig {
        tokens_per_s: 150.0,
        ttft_base: Duration::from_millis(5),
        think_median_tokens: 1e6,
        think_sigma: 0.0,
        think_max_tokens: 1e6,
        ..SyntheticConfig::default()
    };
    let server = SyntheticServer::start(cfg, Arc::new(PromptListOracle)).expect("server");
    let mut session =
        Session::new(ServerConfig::new(server.url(), Dialect::Vllm)).expect("session");
    let cutter = session.cutter();
    let user = "Valid Actions:\nmove(robot1, table1)\npick(robot1, lettuce1)\n\nAnswer with `Action: <action>`.";
    let prompt = Template::ChatMl.apply(None, user, &Delimiters::default());
    let (tx, rx) = std::sync::mpsc::channel::<Duration>();
    let c2 = cutter.clone();
    let cutter_thread = std::thread::spawn(move || {
        while let Ok(delay) = rx.recv() {
            while !c2.is_thinking() {
                std::thread::yield_now();
            }
            std::thread::sleep(delay);
            c2.cut();
        }
    });
    let mut lat = Vec::with_capacity(cuts);
    let mut to_answer = Vec::with_capacity(cuts);
    let mut seed = 0x1234_5678_u64;
    let t0 = Instant::now();
    for _ in 0..cuts {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay = Duration::from_micros(10_000 + (seed >> 33) % 20_000);
        tx.send(delay).expect("send");
        let mut req = ThinkRequest::new(prompt.clone(), 100_000);
        req.c_output = 4;
        let out = session.think(&req).expect("think");
        assert_eq!(out.stop_reason, StopReason::Cut);
        lat.push(out.timings.cut_latency_us.expect("latency"));
        to_answer.push(out.timings.cut_to_first_answer_token_ms.expect("to answer"));
    }
    drop(tx);
    let _ = cutter_thread.join();
    let mut late = Vec::with_capacity(cuts);
    let mut deadline_lat = Vec::with_capacity(cuts);
    for _ in 0..cuts {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay = Duration::from_micros(10_000 + (seed >> 33) % 20_000);
        let mut req = ThinkRequest::new(prompt.clone(), 100_000);
        req.c_output = 4;
        req.deadline = Some(Instant::now() + delay);
        let out = session.think(&req).expect("think");
        assert_eq!(out.stop_reason, StopReason::DeadlineCut);
        late.push(out.timings.thinking_ms * 1e3 - delay.as_secs_f64() * 1e6);
        deadline_lat.push(out.timings.cut_latency_us.expect("latency"));
    }
    late.sort_by(f64::total_cmp);
    deadline_lat.sort_by(f64::total_cmp);
    lat.sort_by(f64::total_cmp);
    to_answer.sort_by(f64::total_cmp);
    let out = serde_json::json!({
        "bench": "bridge_cut",
        "cuts": cuts,
        "server": "synthetic, 150 tok/s, loopback",
        "cut_latency_us": {"p50": pct(&lat, 0.5), "p90": pct(&lat, 0.9), "p99": pct(&lat, 0.99), "max": lat[lat.len() - 1]},
        "cut_to_first_answer_token_ms": {"p50": pct(&to_answer, 0.5), "p99": pct(&to_answer, 0.99)},
        "deadline_cuts": cuts,
        "deadline_to_thought_end_us": {"p50": pct(&late, 0.5), "p90": pct(&late, 0.9), "p99": pct(&late, 0.99), "max": late[late.len() - 1]},
        "deadline_cut_latency_us": {"p50": pct(&deadline_lat, 0.5), "p99": pct(&deadline_lat, 0.99), "max": deadline_lat[deadline_lat.len() - 1]},
        "wall_s": t0.elapsed().as_secs_f64(),
        "server_streams_aborted_on_disconnect": server.stats().aborted,
    });
    println!("{out}");
}
