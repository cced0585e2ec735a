//! `pace supervise --metrics 127.0.0.1:PORT`: a Prometheus text endpoint on loopback
//! (`GET /metrics`, OpenMetrics text from `prometheus-client`). The figures are
//! aggregated on the supervisor's thread from what the episodes already report (each
//! goal's summary when it ends, the status counters), never on the execution thread,
//! which neither allocates nor waits for them. A small server thread answers scrapes.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

use crate::run::{HistogramDump, Summary};

type Labels = Vec<(&'static str, String)>;

/// Why the endpoint could not start.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Only loopback addresses are served (the endpoint has no authentication).
    #[error("--metrics {0}: only a loopback address (127.0.0.1 or ::1) is served")]
    NotLoopback(SocketAddr),
    /// The address could not be bound.
    #[error("--metrics {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The error.
        source: std::io::Error,
    },
}

/// The supervisor's metrics (cheap to clone: every metric is shared).
#[derive(Debug, Clone)]
pub struct Metrics {
    registry: Arc<Registry>,
    goals: Family<Labels, Counter>,
    rejected: Family<Labels, Counter>,
    steps: Counter,
    gap_misses: Family<Labels, Counter>,
    cuts: Family<Labels, Counter>,
    server_errors: Counter,
    server_switches: Counter,
    stage_restarts: Counter,
    server_outages: Counter,
    cycle_overruns: Counter,
    actuator_late_ends: Counter,
    wake_up: Histogram,
    queue_len: Gauge,
    state: Family<Labels, Gauge>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// Every metric registered, at zero.
    pub fn new() -> Self {
        let mut r = Registry::with_prefix("pace");
        let m = Metrics {
            registry: Arc::new(Registry::default()),
            goals: Family::default(),
            rejected: Family::default(),
            steps: Counter::default(),
            gap_misses: Family::default(),
            cuts: Family::default(),
            server_errors: Counter::default(),
            server_switches: Counter::default(),
            stage_restarts: Counter::default(),
            server_outages: Counter::default(),
            cycle_overruns: Counter::default(),
            actuator_late_ends: Counter::default(),
            // 1 us .. 8.4 s in doublings: the execution thread's wake-ups here range
            // from microseconds to tens of milliseconds under load.
            wake_up: Histogram::new(exponential_buckets(1e-6, 2.0, 24)),
            queue_len: Gauge::default(),
            state: Family::default(),
        };
        r.register(
            "goals",
            "Goals ended, by outcome (succeeded, failed, error, cancelled)",
            m.goals.clone(),
        );
        r.register(
            "goals_rejected",
            "Goals rejected, by verdict",
            m.rejected.clone(),
        );
        r.register("steps", "Steps executed by ended goals", m.steps.clone());
        r.register(
            "gap_misses",
            "Steps whose next action was late, by cause",
            m.gap_misses.clone(),
        );
        r.register(
            "cuts",
            "Thoughts cut by the watchdog, by kind",
            m.cuts.clone(),
        );
        r.register(
            "server_errors",
            "Reasoning requests that failed at the server",
            m.server_errors.clone(),
        );
        r.register(
            "server_switches",
            "Changes of reasoning server (to a fallback or back)",
            m.server_switches.clone(),
        );
        r.register(
            "stage_restarts",
            "Stage threads (reasoning, watchdog) restarted after a panic mid-episode",
            m.stage_restarts.clone(),
        );
        r.register(
            "server_outages",
            "Runs of failed reasoning requests during a goal",
            m.server_outages.clone(),
        );
        r.register(
            "cycle_overruns",
            "Execution cycles that overran their period",
            m.cycle_overruns.clone(),
        );
        r.register(
            "actuator_late_ends",
            "Actions that ended more than a cycle late",
            m.actuator_late_ends.clone(),
        );
        r.register(
            "wake_up_latency_seconds",
            "Execution-thread wake-up latency of ended goals (every cycle)",
            m.wake_up.clone(),
        );
        r.register("queue_length", "Goals waiting", m.queue_len.clone());
        r.register(
            "state",
            "1 for the supervisor's current state",
            m.state.clone(),
        );
        Metrics {
            registry: Arc::new(r),
            ..m
        }
    }

    /// A goal ended with `outcome`.
    pub fn goal_ended(&self, outcome: &str) {
        self.goals
            .get_or_create(&vec![("outcome", outcome.to_owned())])
            .inc();
    }

    /// The figures of an episode that ran.
    pub fn episode(&self, s: &Summary) {
        self.steps.inc_by(u64::from(s.steps));
        for r in &s.records {
            if let Some(c) = r.gap_cause {
                self.gap_misses
                    .get_or_create(&vec![("cause", c.as_str().to_owned())])
                    .inc();
            }
        }
        for (kind, n) in [
            ("deadline", s.deadline_cuts),
            ("superseded", s.superseded_cuts),
        ] {
            self.cuts
                .get_or_create(&vec![("kind", kind.to_owned())])
                .inc_by(n);
        }
        self.server_errors.inc_by(u64::from(s.server_errors));
        self.server_switches.inc_by(u64::from(s.server_switches));
        self.stage_restarts.inc_by(u64::from(s.stage_restarts));
        self.cycle_overruns.inc_by(s.cycle_overruns);
        self.actuator_late_ends
            .inc_by(u64::from(s.actuator_late_ends));
        observe_dump(&self.wake_up, &s.histograms.wake_up);
    }

    /// A goal was rejected with `verdict`.
    pub fn rejected(&self, verdict: &str) {
        self.rejected
            .get_or_create(&vec![("verdict", verdict.to_owned())])
            .inc();
    }

    /// A goal's reasoning server began to fail.
    pub fn outage(&self) {
        self.server_outages.inc();
    }

    /// The state and the queue, as the status says.
    pub fn status(&self, state: &str, queue_len: usize) {
        self.queue_len
            .set(i64::try_from(queue_len).unwrap_or(i64::MAX));
        for s in ["idle", "running", "degraded", "safe_stop", "shutting_down"] {
            self.state
                .get_or_create(&vec![("state", s.to_owned())])
                .set(i64::from(s == state));
        }
    }

    /// The OpenMetrics text of every metric.
    pub fn text(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = encode(&mut out, &self.registry);
        out
    }
}

/// Each bucket's samples observed at the bucket's midpoint (the dump keeps counts per
/// log-linear bucket, finer than the exported buckets).
fn observe_dump(h: &Histogram, d: &HistogramDump) {
    for &(index, count) in &d.buckets {
        let Some((lo, hi)) =
            pace_drivers::histogram::LatencyHistogram::bucket_bounds(index as usize)
        else {
            continue;
        };
        let mid = (lo.0 as f64 + hi.0 as f64) / 2.0 / 1e9;
        for _ in 0..count {
            h.observe(mid);
        }
    }
}

/// The endpoint's server thread; stopped and joined on drop.
#[derive(Debug)]
pub struct MetricsServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl MetricsServer {
    /// Binds `addr` (loopback only; port 0 picks one) and serves `metrics`.
    pub fn start(addr: SocketAddr, metrics: Metrics) -> Result<Self, MetricsError> {
        if !addr.ip().is_loopback() {
            return Err(MetricsError::NotLoopback(addr));
        }
        let bind = |source| MetricsError::Bind { addr, source };
        let listener = TcpListener::bind(addr).map_err(bind)?;
        let bound = listener.local_addr().map_err(bind)?;
        listener.set_nonblocking(true).map_err(bind)?;
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("pace-metrics".into())
            .spawn(move || {
                while !s.load(Ordering::Acquire) {
                    match listener.accept() {
                        Ok((conn, _)) => answer(conn, &metrics),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        Err(e) => {
                            tracing::warn!("metrics endpoint: {e}");
                            std::thread::sleep(Duration::from_millis(20));
                        }
                    }
                }
            })
            .map_err(bind)?;
        Ok(MetricsServer {
            addr: bound,
            stop,
            thread: Some(thread),
        })
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for MetricsServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One request on `conn`: `GET /metrics` gets the text, anything else a 404 (405 for
/// another method on `/metrics`).
fn answer(mut conn: TcpStream, metrics: &Metrics) {
    let _ = conn.set_nonblocking(false);
    let _ = conn.set_read_timeout(Some(Duration::from_secs(2)));
    let mut head = [0u8; 2048];
    let mut n = 0;
    // Up to the end of the request head (or what fits; the rest is ignored).
    while n < head.len() {
        match conn.read(&mut head[n..]) {
            Ok(0) | Err(_) => break,
            Ok(k) => {
                n += k;
                if head[..n].windows(4).any(|w| w == b"\r\n\r\n") {
                    break;
                }
            }
        }
    }
    let line = String::from_utf8_lossy(&head[..n]);
    let mut parts = line.split_whitespace();
    let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    let (status, ctype, body) = match (method, path.split('?').next().unwrap_or("")) {
        ("GET", "/metrics") => (
            "200 OK",
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
            metrics.text(),
        ),
        (_, "/metrics") => ("405 Method Not Allowed", "text/plain", "GET only\n".into()),
        _ => ("404 Not Found", "text/plain", "see /metrics\n".into()),
    };
    let _ = write!(
        conn,
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_goal_summary_becomes_counters_and_a_histogram() {
        let m = Metrics::new();
        m.status("running", 2);
        m.rejected("unknown_task");
        m.goal_ended("error");
        let text = m.text();
        assert!(
            text.contains("pace_goals_total{outcome=\"error\"} 1"),
            "{text}"
        );
        assert!(
            text.contains("pace_goals_rejected_total{verdict=\"unknown_task\"} 1"),
            "{text}"
        );
        assert!(text.contains("pace_state{state=\"running\"} 1"), "{text}");
        assert!(text.contains("pace_state{state=\"idle\"} 0"), "{text}");
        assert!(text.contains("pace_queue_length 2"), "{text}");
        assert!(
            text.contains("pace_wake_up_latency_seconds_count 0"),
            "{text}"
        );
        assert!(text.ends_with("# EOF\n"), "{text}");
    }

    #[test]
    fn a_dump_is_observed_bucket_by_bucket() {
        let mut h = pace_drivers::histogram::LatencyHistogram::new();
        for us in [5u64, 5, 120, 3_000] {
            h.record(pace_drivers::time::Nanos::from_micros(us));
        }
        let p = Histogram::new(exponential_buckets(1e-6, 2.0, 24));
        observe_dump(&p, &HistogramDump::of(&h));
        let mut r = Registry::default();
        r.register("w", "w", p);
        let mut t = String::new();
        encode(&mut t, &r).unwrap();
        assert!(t.contains("w_count 4"), "{t}");
        // 5 us twice: in the 8 us bucket (le 8.0e-6) with nothing else.
        assert!(t.contains("w_bucket{le=\"0.000008\"} 2"), "{t}");
        assert!(t.contains("w_bucket{le=\"0.000128\"} 3"), "{t}");
    }

    #[test]
    fn only_loopback_is_served_and_scrapes_get_the_text() {
        let e = MetricsServer::start("0.0.0.0:0".parse().unwrap(), Metrics::new()).unwrap_err();
        assert!(matches!(e, MetricsError::NotLoopback(_)), "{e}");
        let m = Metrics::new();
        m.goal_ended("succeeded");
        let s = MetricsServer::start("127.0.0.1:0".parse().unwrap(), m).unwrap();
        let get = |req: &str| {
            let mut c = TcpStream::connect(s.addr()).unwrap();
            c.write_all(req.as_bytes()).unwrap();
            let mut out = String::new();
            c.read_to_string(&mut out).unwrap();
            out
        };
        let ok = get("GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n");
        assert!(ok.starts_with("HTTP/1.1 200 OK"), "{ok}");
        assert!(
            ok.contains("pace_goals_total{outcome=\"succeeded\"} 1"),
            "{ok}"
        );
        assert!(get("GET / HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 404"));
        assert!(get("POST /metrics HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 405"));
    }
}
