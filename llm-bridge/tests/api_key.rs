//! The API key travels as `Authorization: Bearer` and never shows in `Debug` output.
//! Its own test binary with one test: it sets a process environment variable.

mod common;

use common::{Target, TestOracle};
use pace_llm_bridge::synthetic::{SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{Dialect, ServerConfig, Session};
use std::sync::Arc;

#[test]
fn api_key_from_env_is_sent_as_bearer_and_never_printed() {
    let var = "PACE_BRIDGE_TEST_API_KEY";
    // SAFETY: this test binary has this single test, so no other thread reads or writes
    // the environment concurrently.
    unsafe { std::env::set_var(var, "sekrit-123") };
    let cfg = SyntheticConfig {
        tokens_per_s: 0.0,
        api_key: Some("sekrit-123".into()),
        ..SyntheticConfig::default()
    };
    let server = SyntheticServer::start(cfg, Arc::new(TestOracle)).expect("start");
    let t = Target {
        url: server.url(),
        endpoint: pace_llm_bridge::Endpoint::Completions,
        dialect: Dialect::Vllm,
        extra: Default::default(),
    };
    let mut sc = ServerConfig::new(server.url(), Dialect::Vllm);
    sc.api_key_env = Some(var.into());
    let mut s = Session::new(sc).expect("session");
    let out = s.think(&t.request(8)).expect("authorised think");
    assert_eq!(out.thinking_tokens, 8);
    s.health().expect("health with key");
    let dbg = format!("{s:?} {out:?}");
    assert!(!dbg.contains("sekrit"), "key leaked into Debug output");
    assert!(dbg.contains("<redacted>"));
}
