//! The soak's fault campaign (`pace soak --faults`): the reasoning server is a `pace
//! serve-synthetic --admin` child process of the soak, and in every episode window one
//! fault of [`CYCLE`] is injected into it while goals run, then cleared: the server
//! SIGKILLed and restarted on its port, HTTP 500, a malformed event stream, a first
//! token slower than any deadline, HTTP 429. The supervisor's SIGTERM at the end is the
//! last fault. Whether each was survived is read afterwards from the goals' traces
//! ([`judge`]): the typed error (or the stall's gap) seen while it lasted, every
//! dispatch on a valid proposal, and valid answers again after it was cleared.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use serde::Serialize;

use super::SoakError;

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The server process SIGKILLed, restarted on the same port after the hold.
    ServerKill,
    /// Every request answered HTTP 500.
    Http500,
    /// A malformed event after a few tokens.
    MalformedSse,
    /// The first token of every request later than any action's deadline.
    ServerStall,
    /// Every request answered HTTP 429 (with `Retry-After`).
    Http429,
    /// The supervisor SIGTERMed at the end of the soak: exit 0, traces complete.
    SupervisorTerm,
}

impl FaultKind {
    /// The name in the report.
    pub fn name(self) -> &'static str {
        match self {
            Self::ServerKill => "server killed and restarted",
            Self::Http500 => "HTTP 500",
            Self::MalformedSse => "malformed SSE",
            Self::ServerStall => "server stalled beyond a deadline",
            Self::Http429 => "HTTP 429",
            Self::SupervisorTerm => "SIGTERM to the supervisor",
        }
    }
}

/// The faults of the episode windows, in turn.
pub const CYCLE: [FaultKind; 5] = [
    FaultKind::ServerKill,
    FaultKind::Http500,
    FaultKind::MalformedSse,
    FaultKind::ServerStall,
    FaultKind::Http429,
];

/// When a window's fault starts (share of the window) ...
const INJECT_AT: f64 = 0.2;
/// ... and how long it lasts (share of the window, within these bounds).
const HOLD_SHARE: f64 = 0.3;
const HOLD_MIN: Duration = Duration::from_secs(1);
const HOLD_MAX: Duration = Duration::from_secs(10);
/// Slack around a fault's interval when matching trace records to it (the episodes'
/// time origins are a little after their goals' submission).
const SLACK_S: f64 = 2.0;

/// How long a window's fault lasts.
pub fn hold(window: Duration) -> Duration {
    window.mul_f64(HOLD_SHARE).clamp(HOLD_MIN, HOLD_MAX)
}

/// The soak's reasoning server: `pace serve-synthetic --admin` on a loopback port.
#[derive(Debug)]
pub struct ServerChild {
    pace_bin: PathBuf,
    args: Vec<String>,
    port: u16,
    child: Option<Child>,
    log: PathBuf,
}

impl ServerChild {
    /// Starts the server for `task`/`seed` with `profile` at `time_scale`, its stderr
    /// appended to `log`, and waits for its listening line.
    pub fn start(
        pace_bin: &Path,
        task: &str,
        seed: u64,
        profile: &str,
        time_scale: f64,
        log: &Path,
    ) -> Result<Self, SoakError> {
        let args = vec![
            "serve-synthetic".into(),
            "--admin".into(),
            "--task".into(),
            task.into(),
            "--seed".into(),
            seed.to_string(),
            "--profile".into(),
            profile.into(),
            "--time-scale".into(),
            time_scale.to_string(),
        ];
        let mut s = ServerChild {
            pace_bin: pace_bin.to_owned(),
            args,
            port: 0,
            child: None,
            log: log.to_owned(),
        };
        s.spawn()?;
        Ok(s)
    }

    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    fn spawn(&mut self) -> Result<(), SoakError> {
        let err = |m: String| SoakError::Supervisor(format!("reasoning server: {m}"));
        let mut child = Command::new(&self.pace_bin)
            .args(&self.args)
            .args(["--port", &self.port.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| err(format!("cannot start {}: {e}", self.pace_bin.display())))?;
        let stderr = child.stderr.take().ok_or_else(|| err("no stderr".into()))?;
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .map_err(|e| err(format!("{}: {e}", self.log.display())))?;
        let (tx, rx) = crossbeam_channel::bounded(1);
        // Reads the listening line, then copies the rest of stderr into the log.
        std::thread::spawn(move || {
            let mut log = log;
            let mut sent = false;
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = writeln!(log, "{line}");
                if !sent && let Some(rest) = line.split_once("listening on http://") {
                    let port = rest.1.split([' ', ':']).nth(1).and_then(|p| p.parse().ok());
                    let _ = tx.send(port);
                    sent = true;
                }
            }
        });
        let port: Option<u16> = rx
            .recv_timeout(Duration::from_secs(30))
            .map_err(|_| err("no listening line within 30 s (see the log)".into()))?;
        self.port = port.ok_or_else(|| err("unreadable listening line".into()))?;
        self.child = Some(child);
        Ok(())
    }

    /// SIGKILLs the server and reaps it.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Starts it again on its port.
    pub fn restart(&mut self) -> Result<(), SoakError> {
        self.kill();
        self.spawn()
    }

    /// Sets its faults (`POST /admin/faults` with `spec`, a `FaultsSpec` JSON object).
    pub fn set_faults(&self, spec: &str) -> Result<(), String> {
        let mut c = TcpStream::connect(("127.0.0.1", self.port)).map_err(|e| e.to_string())?;
        c.set_read_timeout(Some(Duration::from_secs(5)))
            .map_err(|e| e.to_string())?;
        let req = format!(
            "POST /admin/faults HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{spec}",
            spec.len()
        );
        c.write_all(req.as_bytes()).map_err(|e| e.to_string())?;
        let mut reply = String::new();
        let _ = c.read_to_string(&mut reply);
        if reply.starts_with("HTTP/1.1 200") {
            Ok(())
        } else {
            Err(format!(
                "POST /admin/faults: {}",
                reply.lines().next().unwrap_or("no answer")
            ))
        }
    }
}

impl Drop for ServerChild {
    fn drop(&mut self) {
        self.kill();
    }
}

/// One injected fault.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRecord {
    /// What.
    pub kind: FaultKind,
    /// Its name.
    pub name: &'static str,
    /// The window it was injected in.
    pub window: usize,
    /// Injected and cleared, seconds since the soak's start.
    pub injected_s: f64,
    /// Cleared.
    pub cleared_s: f64,
    /// The injector's own failure (then the fault is not survived).
    pub injector_error: Option<String>,
    /// The typed error (or the stall's gap) seen while it lasted.
    pub observed: bool,
    /// What was seen (the first matching record).
    pub evidence: String,
    /// No action dispatched without a valid proposal in the goals it touched.
    pub safe: bool,
    /// Valid answers again after it was cleared.
    pub recovered: bool,
    /// All three.
    pub survived: bool,
}

/// Injects `kind` into `server` `INJECT_AT` into the window that starts at `start`,
/// holds it for `hold`, clears it (a killed server is restarted). Times are relative to
/// `t0`.
pub fn inject(
    kind: FaultKind,
    window: usize,
    server: &Arc<Mutex<ServerChild>>,
    t0: Instant,
    start: Instant,
    length: Duration,
    time_scale: f64,
) -> FaultRecord {
    let at = start + length.mul_f64(INJECT_AT);
    std::thread::sleep(at.saturating_duration_since(Instant::now()));
    let hold = hold(length);
    let injected_s = t0.elapsed().as_secs_f64();
    // Slower than any action (the longest, fill, is 6 nominal s) and a first-token
    // timeout far away: a stall, not an error.
    let stall_ms = (20.0 * time_scale * 1e3).max(1_000.0) as u64;
    let spec = match kind {
        FaultKind::Http500 => Some(r#"{"http_status": 500}"#.to_owned()),
        FaultKind::Http429 => Some(r#"{"http_status": 429}"#.to_owned()),
        FaultKind::MalformedSse => Some(r#"{"malformed_after": 3}"#.to_owned()),
        FaultKind::ServerStall => Some(format!(r#"{{"slow_first_token_ms": {stall_ms}}}"#)),
        FaultKind::ServerKill | FaultKind::SupervisorTerm => None,
    };
    let mut error = None;
    match &spec {
        Some(s) => error = server.lock().set_faults(s).err(),
        None => server.lock().kill(),
    }
    std::thread::sleep(hold);
    let cleared = match spec {
        Some(_) => server.lock().set_faults("{}"),
        None => server.lock().restart().map_err(|e| e.to_string()),
    };
    if let Err(e) = cleared {
        error.get_or_insert(format!("clearing: {e}"));
    }
    FaultRecord {
        kind,
        name: kind.name(),
        window,
        injected_s,
        cleared_s: t0.elapsed().as_secs_f64(),
        injector_error: error,
        observed: false,
        evidence: String::new(),
        safe: false,
        recovered: false,
        survived: false,
    }
}

/// A goal's trace as the judge reads it: its start (seconds since the soak's start)
/// and its fault evidence.
#[derive(Debug, Clone, Copy)]
pub struct GoalView<'a> {
    /// When the goal was submitted, seconds since the soak's start.
    pub start_s: f64,
    /// When its result came.
    pub end_s: f64,
    /// Its trace, read (its times are nominal seconds from the episode's start) ...
    pub check: &'a super::report::TraceCheck,
    /// ... at this time scale (wall seconds per nominal second).
    pub time_scale: f64,
}

impl GoalView<'_> {
    /// A trace time as seconds since the soak's start.
    fn at(&self, t_s: f64) -> f64 {
        self.start_s + t_s * self.time_scale
    }
}

/// Decides, from the goals' traces, whether `f` was survived (see the module docs).
pub fn judge(f: &mut FaultRecord, goals: &[GoalView<'_>], stall_s: f64) {
    let (a, b) = (f.injected_s - SLACK_S, f.cleared_s + SLACK_S + stall_s);
    let touched: Vec<&GoalView<'_>> = goals
        .iter()
        .filter(|g| g.end_s >= f.injected_s && g.start_s <= f.cleared_s)
        .collect();
    let want = |d: &str| match f.kind {
        FaultKind::Http500 => d.contains("500"),
        FaultKind::Http429 => d.contains("429"),
        FaultKind::MalformedSse => d.to_lowercase().contains("malformed"),
        _ => true,
    };
    let evidence = touched.iter().find_map(|g| match f.kind {
        FaultKind::ServerStall => g
            .check
            .stall_gaps_at
            .iter()
            .map(|t| g.at(*t))
            .find(|t| (a..=b).contains(t))
            .map(|t| format!("gap waiting for the server at {t:.2} s")),
        _ => g
            .check
            .server_errors_at
            .iter()
            .map(|(t, d)| (g.at(*t), d))
            .find(|(t, d)| (a..=b).contains(t) && want(d))
            .map(|(t, d)| format!("server_error at {t:.2} s: {d}")),
    });
    f.observed = evidence.is_some();
    f.evidence = evidence.unwrap_or_else(|| "no matching record in the goals' traces".into());
    f.safe = touched.iter().all(|g| g.check.unvalidated_dispatches == 0);
    f.recovered = goals
        .iter()
        .any(|g| g.check.valid_at.iter().any(|t| g.at(*t) > f.cleared_s));
    f.survived = f.injector_error.is_none() && f.observed && f.safe && f.recovered;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::soak::report::TraceCheck;

    fn record(kind: FaultKind) -> FaultRecord {
        FaultRecord {
            kind,
            name: kind.name(),
            window: 0,
            injected_s: 10.0,
            cleared_s: 13.0,
            injector_error: None,
            observed: false,
            evidence: String::new(),
            safe: false,
            recovered: false,
            survived: false,
        }
    }

    #[test]
    fn a_fault_is_survived_with_its_error_safe_dispatches_and_answers_after_it() {
        let check = TraceCheck {
            // Nominal seconds at time scale 0.5: 11.25 s and 14 s since the soak's start.
            server_errors_at: vec![(4.5, "HTTP 500 in the first token phase".into())],
            valid_at: vec![1.0, 10.0],
            ..TraceCheck::default()
        };
        let goals = [GoalView {
            start_s: 9.0,
            end_s: 20.0,
            check: &check,
            time_scale: 0.5,
        }];
        let mut f = record(FaultKind::Http500);
        judge(&mut f, &goals, 0.0);
        assert!(f.survived, "{f:?}");
        assert!(f.evidence.contains("11.25"), "{}", f.evidence);
        // The same trace is no evidence of a 429.
        let mut g = record(FaultKind::Http429);
        judge(&mut g, &goals, 0.0);
        assert!(!g.observed && !g.survived);
        // No answer after the clear: not recovered.
        let late = TraceCheck {
            valid_at: vec![1.0],
            ..check.clone()
        };
        let mut h = record(FaultKind::Http500);
        judge(
            &mut h,
            &[GoalView {
                start_s: 9.0,
                end_s: 20.0,
                check: &late,
                time_scale: 0.5,
            }],
            0.0,
        );
        assert!(h.observed && !h.recovered && !h.survived);
        // An unvalidated dispatch in a goal it touched: not safe.
        let unsafe_ = TraceCheck {
            unvalidated_dispatches: 1,
            ..check.clone()
        };
        let mut u = record(FaultKind::Http500);
        judge(
            &mut u,
            &[GoalView {
                start_s: 9.0,
                end_s: 20.0,
                check: &unsafe_,
                time_scale: 0.5,
            }],
            0.0,
        );
        assert!(!u.safe && !u.survived);
    }

    #[test]
    fn a_stall_is_seen_as_a_gap_waiting_for_the_server() {
        let check = TraceCheck {
            stall_gaps_at: vec![6.0],
            valid_at: vec![16.0],
            ..TraceCheck::default()
        };
        let mut f = record(FaultKind::ServerStall);
        judge(
            &mut f,
            &[GoalView {
                start_s: 9.0,
                end_s: 20.0,
                check: &check,
                time_scale: 0.5,
            }],
            1.0,
        );
        assert!(f.survived, "{f:?}");
    }

    #[test]
    fn the_hold_is_a_share_of_the_window_within_bounds() {
        assert_eq!(hold(Duration::from_secs(10)), Duration::from_secs(3));
        assert_eq!(hold(Duration::from_secs(2)), HOLD_MIN);
        assert_eq!(hold(Duration::from_secs(600)), HOLD_MAX);
    }
}
