//! A real `llama-server` process for tests and benchmarks: finds the binary and the model
//! that `llm-bridge/tests/real-server/provision.sh` cached, starts the server on a loopback
//! port it picks itself (`--port 0`: no race with other processes for a "free" port),
//! waits until the model is loaded, and kills it on drop. [`ClosedPort`] is a loopback
//! port on which nobody listens, for tests of a server that is down.

use std::io::Read;
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The model file the provision script extracts.
pub const MODEL_FILE: &str = "SmolLM2-135M-Instruct.Q4_1.gguf";

/// Where the provisioned binary and model are.
#[derive(Debug, Clone)]
pub struct LlamaPaths {
    /// `.../llama-server`.
    pub server: PathBuf,
    /// `.../SmolLM2-135M-Instruct.Q4_1.gguf`.
    pub model: PathBuf,
}

impl LlamaPaths {
    /// The cache folder: `$PACE_LLAMA_CACHE`, else `<workspace>/.cache/llama`.
    pub fn cache_dir() -> PathBuf {
        if let Some(p) = std::env::var_os("PACE_LLAMA_CACHE") {
            return PathBuf::from(p);
        }
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(".cache")
            .join("llama")
    }

    /// Finds both files, or says how to get them.
    pub fn find() -> Result<Self, String> {
        let dir = Self::cache_dir();
        let server = dir.join("bin").join("llama-server");
        let model = dir.join("models").join(MODEL_FILE);
        let hint = "run llm-bridge/tests/real-server/provision.sh first (it builds llama-server and extracts the model into .cache/llama/)";
        if !server.is_file() {
            return Err(format!(
                "llama-server not found at {}: {hint}",
                server.display()
            ));
        }
        if !model.is_file() {
            return Err(format!("model not found at {}: {hint}", model.display()));
        }
        Ok(Self { server, model })
    }
}

/// A running `llama-server`; killed when dropped.
#[derive(Debug)]
pub struct LlamaServer {
    child: Option<Child>,
    addr: SocketAddr,
    log: PathBuf,
}

impl LlamaServer {
    /// Starts the provisioned server with the model on a free loopback port, with `threads`
    /// CPU threads and a context of `ctx` tokens, plus `extra` arguments; waits up to
    /// 120 s for `/health` to answer 200.
    pub fn start(threads: u32, ctx: u32, extra: &[&str]) -> Result<Self, String> {
        static STARTED: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let paths = LlamaPaths::find()?;
        let n = STARTED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let log =
            std::env::temp_dir().join(format!("pace-llama-server-{}-{n}.log", std::process::id()));
        let logf = std::fs::File::create(&log)
            .map_err(|e| format!("cannot create {}: {e}", log.display()))?;
        let logf2 = logf.try_clone().map_err(|e| e.to_string())?;
        let child = Command::new(&paths.server)
            .arg("-m")
            .arg(&paths.model)
            .args(["--host", "127.0.0.1", "--port", "0"])
            .args(["-t", &threads.to_string(), "-c", &ctx.to_string()])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(logf)
            .stderr(logf2)
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", paths.server.display()))?;
        let mut me = Self {
            child: Some(child),
            addr: ([127, 0, 0, 1], 0).into(),
            log,
        };
        let t0 = Instant::now();
        loop {
            if let Some(c) = me.child.as_mut()
                && let Ok(Some(status)) = c.try_wait()
            {
                return Err(format!(
                    "llama-server exited with {status} during start-up:\n{}",
                    me.log_tail(2000)
                ));
            }
            // The server logs the port it bound ("listening on http://127.0.0.1:PORT")
            // before it loads the model; /health answers 200 once the model is loaded.
            if me.addr.port() == 0
                && let Some(port) =
                    listening_port(&std::fs::read_to_string(&me.log).unwrap_or_default())
            {
                me.addr.set_port(port);
            }
            if me.addr.port() != 0 && health_ok(me.addr) {
                return Ok(me);
            }
            if t0.elapsed() > Duration::from_secs(120) {
                return Err(format!(
                    "llama-server not healthy after 120 s:\n{}",
                    me.log_tail(2000)
                ));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The listening address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Kills the process now (SIGKILL) and waits for it.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// The last `max` bytes of the server's log.
    pub fn log_tail(&self, max: usize) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        let start = s.len().saturating_sub(max);
        let start = (start..s.len())
            .find(|&i| s.is_char_boundary(i))
            .unwrap_or(s.len());
        s[start..].to_string()
    }
}

impl Drop for LlamaServer {
    fn drop(&mut self) {
        self.kill();
        let _ = std::fs::remove_file(&self.log);
    }
}

/// The port in llama-server's "listening on http://HOST:PORT" log line.
fn listening_port(log: &str) -> Option<u16> {
    let rest = &log[log.find("listening on http://")? + "listening on http://".len()..];
    let hostport = rest.split_whitespace().next()?;
    hostport
        .rsplit(':')
        .next()?
        .trim_end_matches('/')
        .parse()
        .ok()
}

/// A loopback TCP port that is bound but never listened on, for as long as this value
/// lives: a connection to it is refused at once, and no other process can take the port
/// meanwhile (unlike a port that was merely free a moment ago).
#[derive(Debug)]
pub struct ClosedPort {
    _socket: socket2::Socket,
    port: u16,
}

impl ClosedPort {
    /// Binds a fresh port on 127.0.0.1 without listening.
    pub fn bind() -> std::io::Result<Self> {
        let socket = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None)?;
        socket.bind(&SocketAddr::from(([127, 0, 0, 1], 0)).into())?;
        let port = socket
            .local_addr()?
            .as_socket()
            .map(|a| a.port())
            .ok_or_else(|| std::io::Error::other("not an IP socket"))?;
        Ok(Self {
            _socket: socket,
            port,
        })
    }

    /// The port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }
}

fn health_ok(addr: SocketAddr) -> bool {
    use std::io::Write;
    let Ok(mut s) = TcpStream::connect_timeout(&addr, Duration::from_millis(200)) else {
        return false;
    };
    let _ = s.set_read_timeout(Some(Duration::from_millis(500)));
    if s.write_all(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        .is_err()
    {
        return false;
    }
    let mut buf = [0u8; 64];
    match s.read(&mut buf) {
        Ok(n) => buf[..n].starts_with(b"HTTP/1.1 200"),
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_port_comes_from_the_log_line() {
        let log = "main: loading model\n0.00.462.384 I srv  llama_server: listening on http://127.0.0.1:39251\n";
        assert_eq!(listening_port(log), Some(39251));
        assert_eq!(listening_port("main: loading model\n"), None);
    }

    #[test]
    fn a_closed_port_refuses_connections() {
        let p = ClosedPort::bind().unwrap();
        let e = TcpStream::connect(("127.0.0.1", p.port())).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::ConnectionRefused);
    }
}
