//! Stream semantics (issue 14, item 3): what the bridge makes of the lines of an event
//! stream, of error events and error responses, and how it sends sampling parameters.
//!
//! Most tests talk to a small raw-TCP fake server in this file that plays hand-written
//! byte streams (errors mid-stream, the legacy llama.cpp `error:` line, keep-alives, a
//! `[DONE]` without its blank line); the last ones talk to the in-repo synthetic server.

use pace_llm_bridge::synthetic::{
    PromptListOracle, SyntheticConfig, SyntheticServer, VirtualModel,
};
use pace_llm_bridge::{
    ApiError, Delimiters, Dialect, ErrorCode, Phase, ServerConfig, Session, StopReason,
    StreamErrorForm, Template, ThinkError, ThinkRequest,
};
use parking_lot::Mutex;
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::time::Duration;

/// One scripted HTTP response.
struct Reply {
    status: u16,
    content_type: &'static str,
    /// Body pieces, each sent as one HTTP chunk (and one write).
    pieces: Vec<Vec<u8>>,
    /// Keep the connection open after the pieces (no terminating chunk) until the client
    /// goes away.
    hold: bool,
}

impl Reply {
    fn sse(pieces: &[&str]) -> Self {
        Reply {
            status: 200,
            content_type: "text/event-stream",
            pieces: pieces.iter().map(|p| p.as_bytes().to_vec()).collect(),
            hold: false,
        }
    }

    fn held(mut self) -> Self {
        self.hold = true;
        self
    }

    fn status(status: u16, content_type: &'static str, body: &str) -> Self {
        Reply {
            status,
            content_type,
            pieces: vec![body.as_bytes().to_vec()],
            hold: false,
        }
    }
}

/// A fake server that answers each new connection with the next scripted reply and
/// records the request bodies.
struct Fake {
    url: String,
    bodies: Arc<Mutex<Vec<String>>>,
}

fn fake(replies: Vec<Reply>) -> Fake {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let url = format!("http://{}", listener.local_addr().expect("addr"));
    let bodies = Arc::new(Mutex::new(Vec::new()));
    let script = Arc::new(Mutex::new(VecDeque::from(replies)));
    let recorded = bodies.clone();
    std::thread::spawn(move || {
        for conn in listener.incoming() {
            let Ok(conn) = conn else { return };
            let (script, recorded) = (script.clone(), recorded.clone());
            std::thread::spawn(move || serve(conn, &script, &recorded));
        }
    });
    Fake { url, bodies }
}

fn serve(conn: TcpStream, script: &Mutex<VecDeque<Reply>>, recorded: &Mutex<Vec<String>>) {
    let _ = conn.set_read_timeout(Some(Duration::from_secs(60)));
    let Ok(mut w) = conn.try_clone() else { return };
    let mut r = BufReader::new(conn);
    let mut len = 0usize;
    loop {
        let mut line = String::new();
        if r.read_line(&mut line).unwrap_or(0) == 0 {
            return;
        }
        let t = line.trim_end();
        if t.is_empty() {
            break;
        }
        if let Some((k, v)) = t.split_once(':')
            && k.eq_ignore_ascii_case("content-length")
        {
            len = v.trim().parse().unwrap_or(0);
        }
    }
    let mut body = vec![0u8; len];
    if r.read_exact(&mut body).is_err() {
        return;
    }
    recorded
        .lock()
        .push(String::from_utf8_lossy(&body).into_owned());
    let reply = script.lock().pop_front().unwrap_or_else(|| {
        Reply::status(500, "application/json", r#"{"error":"no reply scripted"}"#)
    });
    let head = format!(
        "HTTP/1.1 {} X\r\nContent-Type: {}\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n",
        reply.status, reply.content_type
    );
    if w.write_all(head.as_bytes()).is_err() {
        return;
    }
    for p in &reply.pieces {
        let mut chunk = format!("{:x}\r\n", p.len()).into_bytes();
        chunk.extend_from_slice(p);
        chunk.extend_from_slice(b"\r\n");
        if w.write_all(&chunk).and_then(|()| w.flush()).is_err() {
            return;
        }
    }
    if reply.hold {
        // Until the client closes (or the read timeout).
        let mut sink = [0u8; 256];
        while matches!(r.read(&mut sink), Ok(n) if n > 0) {}
        return;
    }
    let _ = w.write_all(b"0\r\n\r\n");
    let _ = w.flush();
}

fn text(t: &str) -> String {
    format!(
        "data: {{\"id\":\"cmpl-1\",\"choices\":[{{\"index\":0,\"text\":{},\"finish_reason\":null}}]}}\n\n",
        serde_json::to_string(t).unwrap()
    )
}

fn finish(reason: &str) -> String {
    format!(
        "data: {{\"id\":\"cmpl-1\",\"choices\":[{{\"index\":0,\"text\":\"\",\"finish_reason\":\"{reason}\"}}]}}\n\n"
    )
}

fn session(url: &str) -> Session {
    let mut cfg = ServerConfig::new(url, Dialect::OpenAi);
    // Generous, so a slow machine never trips them; a test that is broken by a missing
    // end of stream fails on them instead of hanging.
    cfg.first_token_timeout = Duration::from_secs(20);
    cfg.stall_timeout = Duration::from_secs(20);
    Session::new(cfg).expect("session")
}

fn request(hard: u32) -> ThinkRequest {
    let mut r = ThinkRequest::new("<|im_start|>assistant\n<think>\n", hard);
    r.c_output = 8;
    r
}

#[test]
fn an_error_event_mid_stream_is_a_typed_server_error() {
    let f = fake(vec![Reply::sse(&[
        &text(" a"),
        &text(" b"),
        "data: {\"error\":{\"object\":\"error\",\"message\":\"out of KV cache blocks\",\"type\":\"InternalServerError\",\"param\":null,\"code\":500}}\n\n",
        "data: [DONE]\n\n",
    ])]);
    let err = session(&f.url)
        .think(&request(50))
        .expect_err("error event");
    assert_eq!(
        err,
        ThinkError::ServerError {
            phase: Phase::Thinking,
            form: StreamErrorForm::DataEvent,
            error: ApiError {
                code: Some(ErrorCode::Number(500)),
                kind: Some("InternalServerError".into()),
                message: "out of KV cache blocks".into(),
            },
        }
    );
    assert!(!err.is_transient());
    assert!(err.to_string().contains("out of KV cache blocks"), "{err}");
}

#[test]
fn an_error_event_in_the_answer_keeps_a_string_code_as_given() {
    let f = fake(vec![
        Reply::sse(&[&text(" a"), &finish("stop"), "data: [DONE]\n\n"]),
        Reply::sse(&[
            "data: {\"error\":{\"message\":\"too long\",\"type\":\"invalid_request_error\",\"code\":\"context_length_exceeded\"}}\n\n",
            "data: [DONE]\n\n",
        ]),
    ]);
    let err = session(&f.url)
        .think(&request(50))
        .expect_err("error event");
    match err {
        ThinkError::ServerError {
            phase: Phase::Answer,
            form: StreamErrorForm::DataEvent,
            error:
                ApiError {
                    code: Some(ErrorCode::Text(ref code)),
                    kind: Some(ref kind),
                    ref message,
                },
        } => {
            assert_eq!(code, "context_length_exceeded");
            assert_eq!(kind, "invalid_request_error");
            assert_eq!(message, "too long");
        }
        other => panic!("expected a server error in the answer phase, got {other:?}"),
    }
}

#[test]
fn the_legacy_error_line_is_a_typed_server_error() {
    let f = fake(vec![Reply::sse(&[
        &text(" a"),
        "error: {\"code\":503,\"message\":\"Loading model\",\"type\":\"unavailable_error\"}\n\n",
    ])]);
    let err = session(&f.url).think(&request(50)).expect_err("error line");
    assert_eq!(
        err,
        ThinkError::ServerError {
            phase: Phase::Thinking,
            form: StreamErrorForm::LegacyErrorLine,
            error: ApiError {
                code: Some(ErrorCode::Number(503)),
                kind: Some("unavailable_error".into()),
                message: "Loading model".into(),
            },
        }
    );
    assert!(err.is_transient(), "503: worth a retry");
}

#[test]
fn keep_alives_unknown_fields_and_a_final_done_without_blank_line() {
    let f = fake(vec![
        Reply::sse(&[
            ": ping\n\n",
            "event: completion\nid: 1\nretry: 3000\n",
            &text(" a"),
            "x-vendor-field: whatever\nnocolon\n:\n",
            &text(" b"),
            ": ping\n\n",
            &finish("length"),
            "data: [DONE]",
        ]),
        Reply::sse(&[&text("Action: go"), ": ping\n\n", "data: [DONE]"]),
    ]);
    let out = session(&f.url).think(&request(2)).expect("think");
    assert_eq!(out.thinking, " a b");
    assert_eq!(out.thinking_chunks, 2);
    assert_eq!(out.stop_reason, StopReason::HardBudget);
    assert_eq!(out.answer, "Action: go");
}

#[test]
fn a_done_without_blank_line_ends_the_stream_on_an_open_connection() {
    // The server sends `data: [DONE]` with no blank line and keeps the connection open:
    // waiting for the blank line would end in a stall timeout.
    let f = fake(vec![
        Reply::sse(&[&text(" a"), &finish("stop"), "data: [DONE]\n"]).held(),
        Reply::sse(&[&text("Action: go"), "data: [DONE]\n"]).held(),
    ]);
    let mut cfg = ServerConfig::new(&f.url, Dialect::OpenAi);
    cfg.stall_timeout = Duration::from_secs(3);
    let out = Session::new(cfg)
        .expect("session")
        .think(&request(50))
        .expect("think");
    assert_eq!(out.thinking, " a");
    assert_eq!(out.stop_reason, StopReason::Natural);
    assert_eq!(out.answer, "Action: go");
}

#[test]
fn bad_json_in_a_data_line_is_still_a_malformed_stream() {
    let f = fake(vec![Reply::sse(&[&text(" a"), "data: {oops\n\n"])]);
    let err = session(&f.url).think(&request(50)).expect_err("malformed");
    match err {
        ThinkError::MalformedSse {
            phase: Phase::Thinking,
            line,
            ref excerpt,
            ref reason,
        } => {
            assert!(line >= 3, "at or after the data line: {err:?}");
            assert_eq!(excerpt, "{oops");
            assert!(reason.starts_with("bad JSON"), "{err:?}");
        }
        other => panic!("expected MalformedSse, got {other:?}"),
    }
}

#[test]
fn a_body_without_any_event_is_a_malformed_stream() {
    let f = fake(vec![Reply::status(
        200,
        "text/html",
        "<html><body>502 Bad Gateway</body></html>\n",
    )]);
    let err = session(&f.url).think(&request(50)).expect_err("malformed");
    match err {
        ThinkError::MalformedSse {
            phase: Phase::Thinking,
            line: 1,
            ref excerpt,
            ref reason,
        } => {
            assert!(excerpt.starts_with("<html>"), "{err:?}");
            assert!(reason.contains("no SSE event"), "{err:?}");
        }
        other => panic!("expected MalformedSse, got {other:?}"),
    }
}

/// The JSON text of `key`'s number in `body`.
fn number_text<'a>(body: &'a str, key: &str) -> &'a str {
    let at = body
        .find(&format!("\"{key}\":"))
        .unwrap_or_else(|| panic!("no {key} in {body}"))
        + key.len()
        + 3;
    let rest = &body[at..];
    &rest[..rest.find([',', '}']).expect("end of number")]
}

#[test]
fn sampling_parameters_go_out_as_the_decimals_given() {
    let f = fake(vec![
        Reply::sse(&[&text(" a"), &finish("stop"), "data: [DONE]\n\n"]),
        Reply::sse(&[&text("Action: go"), "data: [DONE]\n\n"]),
        Reply::sse(&[&text("Action: go"), "data: [DONE]\n\n"]),
    ]);
    let mut s = session(&f.url);
    s.think(&request(50)).expect("think");
    let mut req = request(50);
    req.thinking = false;
    req.sampling.temperature = 0.7;
    req.sampling.top_p = 0.8;
    s.think(&req).expect("think");
    let bodies = f.bodies.lock().clone();
    assert_eq!(bodies.len(), 3, "thinking, answer, answer");
    for b in &bodies[..2] {
        assert_eq!(number_text(b, "temperature"), "0.6", "{b}");
        assert_eq!(number_text(b, "top_p"), "0.95", "{b}");
    }
    assert_eq!(number_text(&bodies[2], "temperature"), "0.7");
    assert_eq!(number_text(&bodies[2], "top_p"), "0.8");
}

#[test]
fn http_400_is_a_bad_request_with_the_servers_reason() {
    let f = fake(vec![
        // vLLM's flat error object.
        Reply::status(
            400,
            "application/json",
            r#"{"object":"error","message":"This model's maximum context length is 2048 tokens","type":"BadRequestError","param":null,"code":400}"#,
        ),
        Reply::status(400, "text/plain", "bad prompt\n"),
    ]);
    let mut s = session(&f.url);
    let err = s.think(&request(50)).expect_err("400");
    assert_eq!(
        err,
        ThinkError::BadRequest {
            phase: Phase::Thinking,
            error: ApiError {
                code: Some(ErrorCode::Number(400)),
                kind: Some("BadRequestError".into()),
                message: "This model's maximum context length is 2048 tokens".into(),
            },
        }
    );
    assert!(!err.is_transient());
    // A body that is no error object: its text is the message.
    match s.think(&request(50)).expect_err("400") {
        ThinkError::BadRequest {
            error:
                ApiError {
                    code: None,
                    kind: None,
                    ref message,
                },
            ..
        } => assert_eq!(message, "bad prompt"),
        other => panic!("expected BadRequest, got {other:?}"),
    }
}

const UNREADABLE: &str = "Tell me a joke.";

fn synthetic() -> SyntheticServer {
    let cfg = SyntheticConfig {
        tokens_per_s: 0.0,
        ..SyntheticConfig::default()
    };
    SyntheticServer::start(cfg, Arc::new(PromptListOracle)).expect("start")
}

#[test]
fn the_synthetic_server_answers_an_unreadable_prompt_400_with_the_reason() {
    let server = synthetic();
    let body =
        serde_json::json!({"prompt": UNREADABLE, "max_tokens": 5, "stream": true}).to_string();
    let mut c = TcpStream::connect(server.addr()).expect("connect");
    write!(
        c,
        "POST /v1/completions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .expect("send");
    let mut resp = String::new();
    c.read_to_string(&mut resp).expect("read");
    assert!(resp.starts_with("HTTP/1.1 400 "), "{resp}");
    let json = &resp[resp.find("\r\n\r\n").expect("head") + 4..];
    let v: serde_json::Value = serde_json::from_str(json).expect("JSON body");
    assert_eq!(v["error"]["type"], "invalid_request_error");
    assert_eq!(v["error"]["code"], 400);
    let msg = v["error"]["message"].as_str().expect("message");
    assert!(msg.contains("Valid Actions:"), "{msg}");
}

#[test]
fn the_client_maps_the_synthetic_400_to_a_bad_request_naming_the_reason() {
    let server = synthetic();
    let mut s = Session::new(ServerConfig::new(server.url(), Dialect::Vllm)).expect("session");
    let prompt = Template::ChatMl.apply(None, UNREADABLE, &Delimiters::default());
    let expect = |phase| ThinkError::BadRequest {
        phase,
        error: ApiError {
            code: Some(ErrorCode::Number(400)),
            kind: Some("invalid_request_error".into()),
            message: "the oracle cannot read the prompt: no `Valid Actions:` block in the prompt"
                .into(),
        },
    };
    let mut req = ThinkRequest::new(prompt, 20);
    assert_eq!(s.think(&req).expect_err("400"), expect(Phase::Thinking));
    req.thinking = false;
    assert_eq!(s.think(&req).expect_err("400"), expect(Phase::Answer));
    // The in-process model says the same.
    let cfg = SyntheticConfig {
        tokens_per_s: 0.0,
        ..SyntheticConfig::default()
    };
    let mut vm = VirtualModel::new(cfg, Arc::new(PromptListOracle)).expect("model");
    req.thinking = true;
    assert_eq!(
        vm.think(&req, None).expect_err("400"),
        expect(Phase::Thinking)
    );
}
