//! SSE parsing throughput of the bridge: a recorded-shape vLLM stream (one token per event,
//! usage per chunk) parsed from memory in 16 KiB reads, SSE framing alone and SSE + JSON
//! chunk decoding. `cargo run --release -p pace-bench --bin bridge_parse [-- EVENTS]`.

use pace_llm_bridge::dialect::{Dialect, decode_chunk};
use pace_llm_bridge::sse::{SseItem, SseParser};
use std::time::Instant;

fn stream(events: usize) -> Vec<u8> {
    let words = [
        " the", " robot", " must", " first", " pick", " lettuce", " then", "\n", " cut", " it",
    ];
    let mut s = Vec::with_capacity(events * 260);
    for i in 0..events {
        let text = serde_json::to_string(words[i % words.len()]).unwrap_or_default();
        s.extend_from_slice(
            format!(
                "data: {{\"id\":\"cmpl-8f3a\",\"object\":\"text_completion\",\"created\":1734000000,\"model\":\"Qwen/Qwen3-8B\",\"choices\":[{{\"index\":0,\"text\":{text},\"logprobs\":null,\"finish_reason\":null,\"stop_reason\":null}}],\"usage\":{{\"prompt_tokens\":812,\"total_tokens\":{},\"completion_tokens\":{}}}}}\n\n",
                812 + i + 1,
                i + 1
            )
            .as_bytes(),
        );
    }
    s.extend_from_slice(b"data: [DONE]\n\n");
    s
}

fn main() {
    let events: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(400_000);
    let data = stream(events);
    let mb = data.len() as f64 / 1e6;
    let reps = 5;
    let mut best_sse = f64::MAX;
    let mut best_full = f64::MAX;
    let mut check = 0usize;
    for _ in 0..reps {
        // SSE framing only.
        let t = Instant::now();
        let mut p = SseParser::new();
        let mut n = 0usize;
        for c in data.chunks(16 * 1024) {
            p.feed(c, &mut |it| {
                if let SseItem::Data(d) = it {
                    n += d.len();
                }
            })
            .expect("valid stream");
        }
        best_sse = best_sse.min(t.elapsed().as_secs_f64());
        check ^= n;
        // SSE + JSON decoding into owned deltas (what the reader thread does).
        let t = Instant::now();
        let mut p = SseParser::new();
        let mut toks = 0u32;
        for c in data.chunks(16 * 1024) {
            p.feed(c, &mut |it| {
                if let SseItem::Data(d) = it {
                    let delta = decode_chunk(Dialect::Vllm, d).expect("valid chunk");
                    toks = delta.completion_tokens.unwrap_or(toks);
                }
            })
            .expect("valid stream");
        }
        best_full = best_full.min(t.elapsed().as_secs_f64());
        assert_eq!(toks as usize, events);
    }
    let out = serde_json::json!({
        "bench": "bridge_parse",
        "events": events,
        "bytes": data.len(),
        "bytes_per_event": data.len() as f64 / events as f64,
        "sse_only_mb_per_s": mb / best_sse,
        "sse_plus_json_mb_per_s": mb / best_full,
        "sse_plus_json_ns_per_event": best_full * 1e9 / events as f64,
        "best_of": reps,
        "checksum": check,
    });
    println!("{out}");
}
