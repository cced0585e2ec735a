//! The synthetic server's HTTP/1.1 side on the wire (raw sockets, no bridge): malformed
//! requests, bind failures, keep-alive, chunked event streams that arrive as they are
//! generated, the client's disconnect stopping generation, the `drop_after` fault's
//! incomplete chunk, and `stop` closing idle connections.

mod common;

use common::{TestOracle, server, user_message};
use pace_llm_bridge::ServeError;
use pace_llm_bridge::synthetic::{SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{Delimiters, Template};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn connect(s: &SyntheticServer) -> TcpStream {
    let c = TcpStream::connect(s.addr()).expect("connect");
    // A hang guard only.
    c.set_read_timeout(Some(Duration::from_secs(20)))
        .expect("timeout");
    c
}

/// A streamed completions request for a thought on the test prompt.
fn stream_request(max_tokens: u32, extra_headers: &str) -> String {
    let prompt = Template::ChatMl.apply(None, &user_message(1), &Delimiters::default());
    let body =
        serde_json::json!({"prompt": prompt, "max_tokens": max_tokens, "stream": true}).to_string();
    format!(
        "POST /v1/completions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n{extra_headers}\r\n{body}",
        body.len()
    )
}

/// One response read off the wire.
#[derive(Debug)]
struct Reply {
    status: u16,
    /// Header names in lower case.
    headers: Vec<(String, String)>,
    body: Vec<u8>,
    /// When each chunk of a chunked body arrived.
    chunk_times: Vec<Instant>,
}

impl Reply {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// Reads one response: its head, then a `Content-Length` or chunked body.
fn read_reply(r: &mut BufReader<TcpStream>) -> Reply {
    let mut line = String::new();
    r.read_line(&mut line).expect("status line");
    let status = line
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("bad status line {line:?}"));
    let mut headers = Vec::new();
    loop {
        line.clear();
        r.read_line(&mut line).expect("header");
        let t = line.trim_end();
        if t.is_empty() {
            break;
        }
        let (k, v) = t.split_once(':').expect("header line");
        headers.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
    }
    let mut reply = Reply {
        status,
        headers,
        body: Vec::new(),
        chunk_times: Vec::new(),
    };
    if let Some(n) = reply.header("content-length") {
        let mut body = vec![0; n.parse().expect("length")];
        r.read_exact(&mut body).expect("body");
        reply.body = body;
    } else if reply.header("transfer-encoding") == Some("chunked") {
        loop {
            line.clear();
            r.read_line(&mut line).expect("chunk size");
            let n = usize::from_str_radix(line.trim_end(), 16).expect("hex chunk size");
            let mut chunk = vec![0; n + 2];
            r.read_exact(&mut chunk).expect("chunk");
            assert_eq!(&chunk[n..], b"\r\n", "chunk not ended by CRLF");
            if n == 0 {
                break;
            }
            reply.chunk_times.push(Instant::now());
            reply.body.extend_from_slice(&chunk[..n]);
        }
    }
    reply
}

#[test]
fn a_malformed_request_is_answered_400_and_the_server_goes_on() {
    let s = server(|c| c.tokens_per_s = 0.0);
    for bad in [
        "GARBAGE\r\n\r\n".to_string(),
        "GET /health HTTP/1.1\r\nHost x\r\n\r\n".to_string(),
        "POST /v1/completions HTTP/1.1\r\nHost: x\r\nContent-Length: nine\r\n\r\n{}".to_string(),
    ] {
        let mut c = connect(&s);
        c.write_all(bad.as_bytes()).expect("send");
        let mut resp = String::new();
        // The connection is closed after the 400 (or reset, when the rest of the request
        // was left unread): what was read by then must be the 400.
        let _ = c.read_to_string(&mut resp);
        assert!(resp.starts_with("HTTP/1.1 400 "), "{bad:?}: {resp:?}");
    }
    let mut c = connect(&s);
    c.write_all(b"GET /health HTTP/1.1\r\nHost: x\r\n\r\n")
        .expect("send");
    let reply = read_reply(&mut BufReader::new(c));
    assert_eq!(reply.status, 200);
    assert_eq!(reply.body, br#"{"status":"ok"}"#);
}

#[test]
fn a_bind_failure_is_a_serve_error() {
    let s = server(|_| {});
    for addr in [s.addr().to_string(), "not an address".to_string()] {
        let cfg = SyntheticConfig {
            addr: addr.clone(),
            ..SyntheticConfig::default()
        };
        match SyntheticServer::start(cfg, Arc::new(TestOracle)) {
            Err(ServeError::Bind { addr: a, .. }) => assert_eq!(a, addr),
            other => panic!("expected a bind error for {addr}, got {other:?}"),
        }
    }
}

#[test]
fn one_keep_alive_connection_carries_several_streams() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let c = connect(&s);
    let mut w = c.try_clone().expect("clone");
    let mut r = BufReader::new(c);
    for _ in 0..2 {
        w.write_all(stream_request(6, "").as_bytes()).expect("send");
        let reply = read_reply(&mut r);
        assert_eq!(reply.status, 200);
        assert_eq!(reply.header("content-type"), Some("text/event-stream"));
        assert_eq!(reply.header("transfer-encoding"), Some("chunked"));
        let text = String::from_utf8(reply.body).expect("utf-8");
        // Six token events, the final one, [DONE].
        assert_eq!(text.matches("data: ").count(), 8, "{text}");
        assert!(text.ends_with("data: [DONE]\n\n"), "{text}");
    }
    w.write_all(b"GET /v1/models HTTP/1.1\r\nHost: x\r\n\r\n")
        .expect("send");
    let reply = read_reply(&mut r);
    assert_eq!(reply.status, 200);
    assert!(String::from_utf8_lossy(&reply.body).contains("pace-synthetic"));
    assert_eq!(s.stats().requests, 3);
}

#[test]
fn each_token_event_reaches_the_client_when_it_is_generated() {
    // 20 tokens/s: eight tokens over 350 ms. Buffered, they would arrive together at the
    // end; the check is only that the first arrives well before the last.
    let s = server(|c| c.tokens_per_s = 20.0);
    let mut c = connect(&s);
    c.write_all(stream_request(8, "Connection: close\r\n").as_bytes())
        .expect("send");
    let reply = read_reply(&mut BufReader::new(c));
    assert_eq!(reply.status, 200);
    // Eight token chunks, then one with the final event and [DONE].
    assert_eq!(reply.chunk_times.len(), 9, "{reply:?}");
    let spread = reply.chunk_times[8] - reply.chunk_times[0];
    assert!(spread >= Duration::from_millis(200), "spread {spread:?}");
}

#[test]
fn a_client_disconnect_stops_generation() {
    let s = server(|c| {
        c.think_median_tokens = 100_000.0;
        c.think_sigma = 0.0;
    });
    let c = connect(&s);
    let mut w = c.try_clone().expect("clone");
    w.write_all(stream_request(100_000, "").as_bytes())
        .expect("send");
    let mut r = BufReader::new(c);
    let mut line = String::new();
    while !line.starts_with("data: ") {
        line.clear();
        r.read_line(&mut line).expect("read");
    }
    drop(r);
    drop(w);
    let until = Instant::now() + Duration::from_secs(20);
    let st = loop {
        let st = s.stats();
        if st.aborted >= 1 {
            break st;
        }
        assert!(Instant::now() < until, "generation went on: {st:?}");
        std::thread::sleep(Duration::from_millis(2));
    };
    let rec = &st.log[0];
    assert!(rec.aborted, "{rec:?}");
    assert_eq!(rec.finish, "client_disconnected");
    // Stopped long before the planned thought (32 768 tokens, 82 s) was over.
    assert!(rec.generated < rec.planned_thinking, "{rec:?}");
}

#[test]
fn the_drop_fault_leaves_an_incomplete_chunk_and_closes_the_connection() {
    for rate in [0.0, 400.0] {
        let s = server(|c| {
            c.tokens_per_s = rate;
            c.faults.drop_after = Some(3);
        });
        let mut c = connect(&s);
        c.write_all(stream_request(50, "").as_bytes())
            .expect("send");
        let mut raw = Vec::new();
        // End of file (the server shut the socket; a keep-alive connection stays open).
        c.read_to_end(&mut raw).expect("read to the end");
        let text = String::from_utf8_lossy(&raw);
        let body = &text[text.find("\r\n\r\n").expect("head") + 4..];
        assert_eq!(body.matches("data: {").count(), 3, "{text}");
        assert!(body.ends_with("\r\n5\r\ndata:"), "{text}");
        // The request is logged when its generator ends, which may be just after the
        // socket was shut: wait for it (a hang guard, not a timing bound).
        let until = Instant::now() + Duration::from_secs(20);
        let log = loop {
            let st = s.stats();
            if !st.log.is_empty() {
                break st.log;
            }
            assert!(Instant::now() < until, "the request was never logged");
            std::thread::sleep(Duration::from_millis(2));
        };
        assert_eq!(log[0].finish, "fault:drop");
    }
}

#[test]
fn stop_closes_idle_connections_and_ends_streams() {
    let mut s = server(|_| {});
    let idle = connect(&s);
    let mut w = idle.try_clone().expect("clone");
    w.write_all(b"GET /health HTTP/1.1\r\nHost: x\r\n\r\n")
        .expect("send");
    let mut idle = BufReader::new(idle);
    assert_eq!(read_reply(&mut idle).status, 200);
    let mut busy = connect(&s);
    busy.write_all(stream_request(100_000, "").as_bytes())
        .expect("send");
    let mut first = [0u8; 64];
    let n = busy.read(&mut first).expect("head");
    assert!(first[..n].starts_with(b"HTTP/1.1 200"));
    s.stop();
    // The idle connection is closed: end of file, not the hang guard's timeout.
    let mut rest = Vec::new();
    match idle.read_to_end(&mut rest) {
        Ok(_) => assert!(rest.is_empty(), "{rest:?}"),
        Err(e) => assert_eq!(e.kind(), std::io::ErrorKind::ConnectionReset, "{e}"),
    }
    // The stream ends without the end of the chunked body.
    let mut tail = Vec::new();
    match busy.read_to_end(&mut tail) {
        Ok(_) => assert!(!tail.ends_with(b"0\r\n\r\n"), "clean end after stop"),
        Err(e) => assert_eq!(e.kind(), std::io::ErrorKind::ConnectionReset, "{e}"),
    }
    assert!(TcpStream::connect(s.addr()).is_err(), "still accepting");
}

/// One request on a fresh connection.
fn request(s: &SyntheticServer, method: &str, path: &str, body: &str) -> Reply {
    let mut c = connect(s);
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    c.write_all(req.as_bytes()).expect("send");
    read_reply(&mut BufReader::new(c))
}

#[test]
fn admin_faults_switch_the_faults_of_a_running_server() {
    let s = server(|c| {
        c.tokens_per_s = 0.0;
        c.admin = true;
    });
    let completion = |s: &SyntheticServer| {
        let mut c = connect(s);
        c.write_all(stream_request(8, "").as_bytes()).expect("send");
        read_reply(&mut BufReader::new(c)).status
    };
    assert_eq!(completion(&s), 200);
    let r = request(&s, "POST", "/admin/faults", r#"{"http_status": 503}"#);
    assert_eq!(r.status, 200, "{:?}", String::from_utf8_lossy(&r.body));
    assert_eq!(completion(&s), 503);
    // An erroring server is not healthy.
    assert_eq!(request(&s, "GET", "/health", "").status, 503);
    // Bad specs are refused with the reason and change nothing.
    for (bad, why) in [
        (r#"{"http_status": 200}"#, "not an error status"),
        (r#"{"stall_ms": 5}"#, "go together"),
        (r#"{"stal_ms": 5}"#, "unknown field"),
        ("{oops", "key must be a string"),
    ] {
        let r = request(&s, "POST", "/admin/faults", bad);
        let body = String::from_utf8_lossy(&r.body).into_owned();
        assert_eq!(r.status, 400, "{bad}: {body}");
        assert!(body.contains(why), "{bad}: {body}");
    }
    assert_eq!(completion(&s), 503);
    assert_eq!(request(&s, "POST", "/admin/faults", "{}").status, 200);
    assert_eq!(completion(&s), 200);
    assert_eq!(request(&s, "GET", "/health", "").status, 200);
}

#[test]
fn admin_faults_are_not_served_unless_enabled() {
    let s = server(|c| c.tokens_per_s = 0.0);
    let r = request(&s, "POST", "/admin/faults", r#"{"http_status": 500}"#);
    assert_eq!(r.status, 404);
}
