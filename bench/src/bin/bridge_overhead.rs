//! Per-token overhead of the bridge versus a plain socket reading the same stream, both
//! against the in-process synthetic server running flat out (no pacing). Optionally the
//! Python `openai` client as a peer (`--python VENV_PYTHON SCRIPT`).
//!
//! `cargo run --release -p pace-bench --bin bridge_overhead [-- TOKENS REPS [--python PY SCRIPT]]`

use pace_llm_bridge::synthetic::{PromptListOracle, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{
    Delimiters, Dialect, ServerConfig, Session, StopReason, Template, ThinkRequest,
};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::time::Instant;

const USER: &str = "Valid Actions:\nmove(robot1, table1)\npick(robot1, lettuce1)\n\nAnswer with `Action: <action>`.";

fn prompt() -> String {
    Template::ChatMl.apply(None, USER, &Delimiters::default())
}

/// Reads one streamed completion with nothing but a socket: time to the end of the body.
fn plain(addr: std::net::SocketAddr, tokens: u32) -> f64 {
    let body = serde_json::json!({"prompt": prompt(), "max_tokens": tokens, "stream": true,
        "stream_options": {"include_usage": true, "continuous_usage_stats": true}})
    .to_string();
    let req = format!(
        "POST /v1/completions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let t = Instant::now();
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_nodelay(true).expect("nodelay");
    s.write_all(req.as_bytes()).expect("write");
    let mut buf = vec![0u8; 16 * 1024];
    let mut total = 0usize;
    loop {
        let n = s.read(&mut buf).expect("read");
        if n == 0 {
            break;
        }
        total += n;
    }
    assert!(total > tokens as usize * 100);
    t.elapsed().as_secs_f64()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let tokens: u32 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(20_000);
    let reps: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(7);
    let python = args
        .iter()
        .position(|a| a == "--python")
        .map(|i| (args[i + 1].clone(), args[i + 2].clone()));

    let cfg = SyntheticConfig {
        tokens_per_s: 0.0,
        ttft_base: std::time::Duration::ZERO,
        prefill_tokens_per_s: 0.0,
        think_median_tokens: 1e9,
        think_sigma: 0.0,
        think_max_tokens: 1e9,
        ..SyntheticConfig::default()
    };
    let server = SyntheticServer::start(cfg, Arc::new(PromptListOracle)).expect("server");
    let addr = server.addr();
    let mut session =
        Session::new(ServerConfig::new(server.url(), Dialect::Vllm)).expect("session");

    let mut t_plain = Vec::new();
    let mut t_bridge = Vec::new();
    for i in 0..reps + 1 {
        let p = plain(addr, tokens);
        let mut req = ThinkRequest::new(prompt(), tokens);
        req.c_output = 4;
        let out = session.think(&req).expect("think");
        assert_eq!(out.stop_reason, StopReason::HardBudget);
        assert_eq!(out.thinking_tokens, tokens);
        if i > 0 {
            // first round is warm-up
            t_plain.push(p);
            t_bridge.push(out.timings.thinking_ms / 1e3);
        }
    }
    let plain_s = median(&mut t_plain);
    let bridge_s = median(&mut t_bridge);
    let per_tok_plain_us = plain_s * 1e6 / f64::from(tokens);
    let per_tok_bridge_us = bridge_s * 1e6 / f64::from(tokens);
    let mut out = serde_json::json!({
        "bench": "bridge_overhead",
        "tokens": tokens,
        "reps": reps,
        "plain_socket_us_per_token": per_tok_plain_us,
        "bridge_us_per_token": per_tok_bridge_us,
        "bridge_overhead_us_per_token": per_tok_bridge_us - per_tok_plain_us,
    });
    if let Some((py, script)) = python {
        let o = std::process::Command::new(&py)
            .arg(&script)
            .arg(server.url())
            .arg(tokens.to_string())
            .arg(reps.to_string())
            .arg(prompt())
            .output()
            .expect("run python peer");
        assert!(
            o.status.success(),
            "python peer failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("python json");
        let py_us = v["median_s"].as_f64().unwrap_or(f64::NAN) * 1e6 / f64::from(tokens);
        let py_over = py_us - per_tok_plain_us;
        out["python_openai_us_per_token"] = py_us.into();
        out["python_openai_overhead_us_per_token"] = py_over.into();
        out["python_openai_version"] = v["openai_version"].clone();
        out["overhead_ratio_python_over_bridge"] =
            (py_over / (per_tok_bridge_us - per_tok_plain_us)).into();
    }
    println!("{out}");
}
