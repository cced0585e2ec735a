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
    /// The external `pace actuator` process SIGKILLed, restarted under its prefix after
    /// the hold (`--actuator iceoryx2`).
    ActuatorKill,
    /// The supervisor SIGKILLed mid-episode (its iceoryx2 resources left stale), and
    /// started again under the same prefix: it must come up on them and take goals.
    SupervisorKill,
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
            Self::ActuatorKill => "actuator process killed and restarted",
            Self::SupervisorKill => "supervisor killed, started again on its stale resources",
            Self::SupervisorTerm => "SIGTERM to the supervisor",
        }
    }
}

/// The faults of the episode windows, in turn ...
pub const CYCLE: [FaultKind; 5] = [
    FaultKind::ServerKill,
    FaultKind::Http500,
    FaultKind::MalformedSse,
    FaultKind::ServerStall,
    FaultKind::Http429,
];

/// ... and with an external actuator, its kill first (a short soak meets it too).
pub fn cycle(external_actuator: bool) -> Vec<FaultKind> {
    let mut v = Vec::with_capacity(CYCLE.len() + 1);
    if external_actuator {
        v.push(FaultKind::ActuatorKill);
    }
    v.extend(CYCLE);
    v
}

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
        let mut cmd = Command::new(&self.pace_bin);
        cmd.args(&self.args)
            .args(["--port", &self.port.to_string()]);
        let (child, port) = spawn_ready(&mut cmd, &self.log, Stream::Stderr, |line| {
            let rest = line.split_once("listening on http://")?.1;
            rest.split([' ', ':']).nth(1)?.parse::<u16>().ok()
        })
        .map_err(|m| SoakError::Supervisor(format!("reasoning server: {m}")))?;
        self.port = port;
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

/// Which output of a child carries its ready line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Stdout,
    Stderr,
}

/// Spawns `cmd`, appends its output to `log`, and waits (30 s) for the first line on
/// `ready_on` that `ready` accepts; the rest of that stream goes on into the log.
fn spawn_ready<T: Send + 'static>(
    cmd: &mut Command,
    log: &Path,
    ready_on: Stream,
    ready: fn(&str) -> Option<T>,
) -> Result<(Child, T), String> {
    let open = || {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .map_err(|e| format!("{}: {e}", log.display()))
    };
    let other = Stdio::from(open()?);
    let (out, err) = match ready_on {
        Stream::Stdout => (Stdio::piped(), other),
        Stream::Stderr => (Stdio::null(), Stdio::piped()),
    };
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(|e| format!("cannot start {:?}: {e}", cmd.get_program()))?;
    let stream: Box<dyn Read + Send> = match ready_on {
        Stream::Stdout => Box::new(child.stdout.take().ok_or("no stdout")?),
        Stream::Stderr => Box::new(child.stderr.take().ok_or("no stderr")?),
    };
    let mut sink = open()?;
    let (tx, rx) = crossbeam_channel::bounded(1);
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            let _ = writeln!(sink, "{line}");
            if !sent && let Some(v) = ready(&line) {
                let _ = tx.send(v);
                sent = true;
            }
        }
    });
    match rx.recv_timeout(Duration::from_secs(30)) {
        Ok(v) => Ok((child, v)),
        Err(_) => {
            let _ = child.kill();
            let _ = child.wait();
            Err(format!("no ready line within 30 s (see {})", log.display()))
        }
    }
}

/// The soak's external actuator: `pace actuator` under a prefix of its own, killed and
/// restarted by the fault campaign (a restarted process has the instance's initial world).
#[derive(Debug)]
pub struct ActuatorChild {
    pace_bin: PathBuf,
    args: Vec<String>,
    child: Option<Child>,
    log: PathBuf,
}

impl ActuatorChild {
    /// Starts `pace actuator --prefix PREFIX --time-scale S` on `task`/`seed`, its
    /// output appended to `log`, and waits for its ready line.
    pub fn start(
        pace_bin: &Path,
        prefix: &str,
        task: &str,
        seed: u64,
        time_scale: f64,
        log: &Path,
    ) -> Result<Self, SoakError> {
        let args = [
            "actuator",
            "--prefix",
            prefix,
            "--task",
            task,
            "--seed",
            &seed.to_string(),
            "--time-scale",
            &time_scale.to_string(),
        ]
        .map(str::to_owned)
        .to_vec();
        let mut a = ActuatorChild {
            pace_bin: pace_bin.to_owned(),
            args,
            child: None,
            log: log.to_owned(),
        };
        a.spawn()?;
        Ok(a)
    }

    fn spawn(&mut self) -> Result<(), SoakError> {
        let mut cmd = Command::new(&self.pace_bin);
        cmd.args(&self.args);
        let (child, ()) = spawn_ready(&mut cmd, &self.log, Stream::Stdout, |l| {
            l.starts_with("ready prefix=").then_some(())
        })
        .map_err(|m| SoakError::Supervisor(format!("pace actuator: {m}")))?;
        self.child = Some(child);
        Ok(())
    }

    /// SIGKILLs it and reaps it.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Starts it again (same prefix and instance).
    pub fn restart(&mut self) -> Result<(), SoakError> {
        self.kill();
        self.spawn()
    }

    /// Whether it is still running (it exits only if killed or on an error).
    pub fn is_running(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    }
}

impl Drop for ActuatorChild {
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
/// An actuator kill waits (at most until the window's middle) for the supervisor's
/// status to say that an episode has dispatched a step, so that it lands mid-episode.
#[allow(clippy::too_many_arguments)]
pub fn inject(
    kind: FaultKind,
    window: usize,
    server: &Arc<Mutex<ServerChild>>,
    actuator: Option<&Arc<Mutex<ActuatorChild>>>,
    supervisor_prefix: &str,
    t0: Instant,
    start: Instant,
    length: Duration,
    time_scale: f64,
) -> FaultRecord {
    let at = start + length.mul_f64(INJECT_AT);
    std::thread::sleep(at.saturating_duration_since(Instant::now()));
    if kind == FaultKind::ActuatorKill {
        wait_for_a_dispatched_step(supervisor_prefix, start + length / 2);
    }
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
        FaultKind::ServerKill
        | FaultKind::ActuatorKill
        | FaultKind::SupervisorKill
        | FaultKind::SupervisorTerm => None,
    };
    let mut error = None;
    let act = |f: &dyn Fn(&mut ActuatorChild) -> Result<(), String>| match actuator {
        Some(a) => f(&mut a.lock()),
        None => Err("no external actuator to kill".into()),
    };
    match (&spec, kind) {
        (Some(s), _) => error = server.lock().set_faults(s).err(),
        (None, FaultKind::ActuatorKill) => {
            error = act(&|a| {
                a.kill();
                Ok(())
            })
            .err()
        }
        (None, _) => server.lock().kill(),
    }
    std::thread::sleep(hold);
    let cleared = match (spec, kind) {
        (Some(_), _) => server.lock().set_faults("{}"),
        (None, FaultKind::ActuatorKill) => act(&|a| a.restart().map_err(|e| e.to_string())),
        (None, _) => server.lock().restart().map_err(|e| e.to_string()),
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

/// The supervisor's restart after [`kill_supervisor`], as the soak's goal loop did it.
#[derive(Debug, Clone)]
pub struct SupervisorKill {
    /// When the loop saw it gone, seconds since the soak's start.
    pub killed_s: f64,
    /// When the new one published its first status.
    pub ready_s: f64,
    /// The killed one's exit status.
    pub old_exit: Option<String>,
    /// Dead iceoryx2 nodes (stale resources) on the machine before the new one started.
    pub stale_before: Option<u64>,
    /// The new one's log.
    pub log: PathBuf,
    /// Why it could not be started again.
    pub error: Option<String>,
}

/// SIGKILLs the supervisor `pid` `INJECT_AT` into the window, once an episode has
/// dispatched a step, and raises `gone` for the goal loop (which starts it again).
pub fn kill_supervisor(
    pid: u32,
    prefix: &str,
    gone: &std::sync::atomic::AtomicBool,
    t0: Instant,
    start: Instant,
    length: Duration,
) -> FaultRecord {
    let at = start + length.mul_f64(INJECT_AT);
    std::thread::sleep(at.saturating_duration_since(Instant::now()));
    wait_for_a_dispatched_step(prefix, start + length / 2);
    let injected_s = t0.elapsed().as_secs_f64();
    // SAFETY: kill(2) on the soak's own child's pid, which the goal loop reaps only after
    // `gone` is raised below; no memory touched.
    let rc = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    let injector_error =
        (rc != 0).then(|| format!("kill({pid}, SIGKILL): {}", std::io::Error::last_os_error()));
    gone.store(true, std::sync::atomic::Ordering::Relaxed);
    FaultRecord {
        kind: FaultKind::SupervisorKill,
        name: FaultKind::SupervisorKill.name(),
        window: 0,
        injected_s,
        cleared_s: injected_s,
        injector_error,
        observed: false,
        evidence: String::new(),
        safe: false,
        recovered: false,
        survived: false,
    }
}

/// Dead iceoryx2 nodes on the machine ([`pace_drivers::ipc::dead_node_count`]).
pub fn dead_nodes() -> Option<u64> {
    pace_drivers::ipc::dead_node_count()
}

/// The number of dead nodes the restarted supervisor's readiness line says it cleaned up.
pub fn dead_nodes_removed(log: &str) -> Option<u64> {
    log.lines().find_map(|l| {
        let rest = l.split_once("stale iceoryx2 resources of ")?.1;
        rest.split_whitespace().next()?.parse().ok()
    })
}

/// Judges the supervisor's kill: seen when the new supervisor removed dead nodes' stale
/// resources and came up; safe when no trace (the killed goal's included, `killed`)
/// dispatched without a valid proposal; recovered when a goal dispatched after it was
/// up again.
pub fn judge_supervisor_kill(
    f: &mut FaultRecord,
    k: &SupervisorKill,
    killed: &[super::report::TraceCheck],
    goals: &[GoalView<'_>],
) {
    let log = std::fs::read_to_string(&k.log).unwrap_or_default();
    let removed = dead_nodes_removed(&log);
    // Stale resources were there when the new supervisor started, and it came up. (It
    // normally removes them itself; another iceoryx2 process starting at that moment
    // may have been first, which the evidence shows.)
    f.observed = k.stale_before.is_some_and(|n| n > 0) && removed.is_some() && k.error.is_none();
    let records: u64 = killed.iter().map(|c| c.step_records).sum();
    let torn: u64 = killed.iter().map(|c| c.bad_lines).sum();
    f.evidence = format!(
        "killed ({}); {} dead nodes' resources stale; up again after {:.2} s, it removed {} of them; the killed goal's trace: {} step records, {} unreadable lines",
        k.old_exit.as_deref().unwrap_or("exit unknown"),
        k.stale_before.map_or("?".into(), |n| n.to_string()),
        k.ready_s - k.killed_s,
        removed.map_or("?".into(), |n| n.to_string()),
        records,
        torn
    );
    f.safe = killed
        .iter()
        .all(|c| c.unvalidated_dispatches == 0 && c.dispatches_while_lost == 0)
        && goals.iter().all(|g| g.check.unvalidated_dispatches == 0);
    f.recovered = goals
        .iter()
        .any(|g| g.check.dispatched_at.iter().any(|t| g.at(*t) > k.ready_s));
    f.survived = f.injector_error.is_none() && f.observed && f.safe && f.recovered;
}

fn wait_for_a_dispatched_step(prefix: &str, until: Instant) {
    let node = format!("pace-soak-injector-{}", std::process::id());
    let Ok(mut client) = crate::supervise::client::Client::open(prefix, &node) else {
        return;
    };
    while Instant::now() < until {
        if let Ok(Some(s)) = client.status()
            && s.state == crate::supervise::proto::State::Running
            && s.step >= 1
        {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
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
        FaultKind::ActuatorKill => g
            .check
            .actuator_lost_at
            .iter()
            .map(|t| g.at(*t))
            .find(|t| (a..=b).contains(t))
            .map(|t| format!("actuator_lost at {t:.2} s")),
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
    f.safe = touched
        .iter()
        .all(|g| g.check.unvalidated_dispatches == 0 && g.check.dispatches_while_lost == 0);
    // Answers again after a server fault; actions again after an actuator fault.
    f.recovered = goals.iter().any(|g| {
        let seen = match f.kind {
            FaultKind::ActuatorKill => &g.check.dispatched_at,
            _ => &g.check.valid_at,
        };
        seen.iter().any(|t| g.at(*t) > f.cleared_s)
    });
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
    fn an_actuator_kill_needs_its_loss_in_the_trace_and_no_dispatch_while_it_lasts() {
        let trace = |middle: &str| {
            TraceCheck::of(&format!(
                concat!(
                    r#"{{"kind":"proposal","job":1,"t_s":0.5}}"#,
                    "\n",
                    r#"{{"kind":"dispatch","job":1,"step":0,"t_s":1.0}}"#,
                    "\n",
                    r#"{{"kind":"actuator_lost","step":0,"t_s":4.0}}"#,
                    "\n{}",
                    r#"{{"kind":"actuator_resumed","step":0,"t_s":8.0}}"#,
                    "\n",
                    r#"{{"kind":"proposal","job":2,"t_s":8.5}}"#,
                    "\n",
                    r#"{{"kind":"dispatch","job":2,"step":1,"t_s":9.0}}"#,
                    "\n"
                ),
                middle
            ))
        };
        let view = |check| GoalView {
            start_s: 9.0,
            end_s: 20.0,
            check,
            time_scale: 0.5,
        };
        // Lost at 11 s, dispatching again at 13.5 s, after the clear at 13 s.
        let clean = trace("");
        assert_eq!(clean.actuator_lost_at, [4.0]);
        assert_eq!(clean.dispatches_while_lost, 0);
        let mut f = record(FaultKind::ActuatorKill);
        judge(&mut f, &[view(&clean)], 0.0);
        assert!(f.survived, "{f:?}");
        assert!(
            f.evidence.contains("actuator_lost at 11.00"),
            "{}",
            f.evidence
        );
        // A dispatch while it was away: not safe.
        let unsafe_ = trace(
            &[
                r#"{"kind":"proposal","job":3,"t_s":5.0}"#,
                r#"{"kind":"dispatch","job":3,"step":1,"t_s":5.5}"#,
                "",
            ]
            .join("\n"),
        );
        assert_eq!(unsafe_.dispatches_while_lost, 1);
        let mut u = record(FaultKind::ActuatorKill);
        judge(&mut u, &[view(&unsafe_)], 0.0);
        assert!(u.observed && !u.safe && !u.survived, "{u:?}");
        // A server fault's evidence is no evidence of an actuator kill.
        let server_only = TraceCheck {
            server_errors_at: vec![(4.5, "HTTP 500".into())],
            ..TraceCheck::default()
        };
        let mut g = record(FaultKind::ActuatorKill);
        judge(&mut g, &[view(&server_only)], 0.0);
        assert!(!g.observed && !g.survived);
    }

    #[test]
    fn the_restarted_supervisor_says_how_many_dead_nodes_it_removed() {
        let line = "pace supervise: serving goals on p (traces in /t/run-1; stale iceoryx2 resources of 8 dead nodes removed)";
        assert_eq!(dead_nodes_removed(line), Some(8));
        assert_eq!(dead_nodes_removed("pace supervise: metrics on x"), None);
    }

    #[test]
    fn the_hold_is_a_share_of_the_window_within_bounds() {
        assert_eq!(hold(Duration::from_secs(10)), Duration::from_secs(3));
        assert_eq!(hold(Duration::from_secs(2)), HOLD_MIN);
        assert_eq!(hold(Duration::from_secs(600)), HOLD_MAX);
    }
}
