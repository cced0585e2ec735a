//! `pace supervise` (the long-running supervisor), `pace goal` (submit a goal, wait for
//! its result) and `pace status` (read the supervisor's status). Protocol:
//! `executive/SUPERVISOR.md`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Args;
use pace_drivers::time::{Clock, MonotonicClock};

use crate::supervise::config::SuperviseConfig;
use crate::supervise::proto::{
    Goal, GoalRequest, GoalResult, Outcome, ServiceError, Services, Status, Verdict,
};
use crate::supervise::{DEFAULT_PREFIX, Exit, Supervisor};

/// `pace goal` / `pace status`: the goal was rejected.
pub const EXIT_REJECTED: u8 = 3;
/// `pace goal` / `pace status`: no supervisor answered under the prefix (none running,
/// no answer within the timeout, or it stopped publishing its heartbeat).
pub const EXIT_NO_SUPERVISOR: u8 = 4;
/// `pace goal --wait`: the goal did not run (its episode could not start, or the
/// supervisor shut down while it was queued).
pub const EXIT_NOT_RUN: u8 = 5;

/// Run the supervisor: take goals over iceoryx2, run one episode at a time.
#[derive(Debug, Args)]
pub struct SuperviseArgs {
    /// TOML configuration (executive/SUPERVISOR.md; default: every default).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Service prefix of the supervisor's goal, result and status services.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
}

/// Runs `pace supervise`.
pub fn supervise(a: SuperviseArgs) -> ExitCode {
    let cfg = match &a.config {
        Some(p) => SuperviseConfig::load(p),
        None => Ok(SuperviseConfig::default()),
    };
    let sup = match cfg
        .map_err(Into::into)
        .and_then(|c| Supervisor::new(c, &a.prefix))
    {
        Ok(s) => s,
        Err(e) => {
            eprintln!("pace supervise: {e}");
            return ExitCode::FAILURE;
        }
    };
    // The readiness line (tests and scripts wait for it): goals are taken from here on.
    eprintln!(
        "pace supervise: serving goals on {} (traces in {})",
        a.prefix,
        sup.run_dir().display()
    );
    match sup.run() {
        Exit::Terminated => ExitCode::SUCCESS,
        Exit::Interrupted => ExitCode::from(crate::cli::run::EXIT_INTERRUPTED),
    }
}

/// Submit a goal to a running supervisor (and wait for its result with --wait).
#[derive(Debug, Args)]
pub struct GoalArgs {
    /// The supervisor's service prefix.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
    /// Robotouille task (`synchronous/0_cheese_sandwich`, `0_cheese_sandwich` or `0`).
    #[arg(long)]
    pub task: String,
    /// Instance seed.
    #[arg(long)]
    pub seed: u64,
    /// Method preset (default: the supervisor's).
    #[arg(long)]
    pub method: Option<String>,
    /// Dataset: synchronous or asynchronous (default: from the task, else synchronous).
    #[arg(long)]
    pub dataset: Option<String>,
    /// Wait for the goal's result and print its episode summary.
    #[arg(long)]
    pub wait: bool,
    /// Print one JSON object (the verdict; with --wait the episode summary's fields as
    /// `pace run --json` prints them, plus `goal_id`, `outcome` and `trace`).
    #[arg(long)]
    pub json: bool,
    /// Seconds to wait for the supervisor's answer to the submission.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
}

/// Why `pace goal` or `pace status` could not get an answer.
#[derive(Debug, thiserror::Error)]
enum ClientError {
    #[error(transparent)]
    Services(#[from] ServiceError),
    #[error("{0}")]
    Usage(String),
    #[error("no answer from the supervisor under {prefix:?} within {secs} s")]
    NoAnswer { prefix: String, secs: f64 },
    #[error("the supervisor under {prefix:?} stopped publishing its status for {secs:.1} s")]
    Gone { prefix: String, secs: f64 },
    #[error("iceoryx2: {0}")]
    Port(String),
    #[error("malformed message from the supervisor: {0}")]
    Decode(#[from] crate::supervise::proto::DecodeError),
    #[error("interrupted")]
    Interrupted,
}

impl ClientError {
    fn code(&self) -> ExitCode {
        match self {
            ClientError::Services(ServiceError::NoSupervisor { .. })
            | ClientError::NoAnswer { .. }
            | ClientError::Gone { .. } => ExitCode::from(EXIT_NO_SUPERVISOR),
            ClientError::Interrupted => ExitCode::from(crate::cli::run::EXIT_INTERRUPTED),
            _ => ExitCode::FAILURE,
        }
    }
}

fn seconds(what: &str, s: f64) -> Result<Duration, ClientError> {
    if s.is_finite() && s > 0.0 && s < 1e9 {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(ClientError::Usage(format!("{what} must be > 0, not {s}")))
    }
}

/// How long without a status message before a waiting client calls the supervisor gone:
/// ten heartbeat periods, at least 2 s.
fn liveness(period_s: f64) -> Duration {
    Duration::from_secs_f64((10.0 * period_s).max(2.0))
}

/// Runs `pace goal`.
pub fn goal(a: GoalArgs) -> ExitCode {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    match submit(&a) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pace goal: {e}");
            e.code()
        }
    }
}

fn submit(a: &GoalArgs) -> Result<ExitCode, ClientError> {
    let timeout = seconds("--timeout", a.timeout)?;
    let pid = std::process::id();
    let req = GoalRequest::encode(&Goal {
        task: a.task.clone(),
        seed: a.seed,
        method: a.method.clone(),
        dataset: a.dataset.clone(),
        client_ref: u64::from(pid),
    })
    .map_err(|e| ClientError::Usage(e.to_string()))?;
    let svc = Services::open(&a.prefix, &format!("pace-goal-{pid}"))?;
    // Subscribed before the submission, so the result cannot pass unseen.
    let (results, status) = if a.wait {
        let r = svc.result_sub()?;
        let s = svc.status_sub()?;
        (Some(r), Some(s))
    } else {
        (None, None)
    };
    let client = svc
        .goal
        .client_builder()
        .create()
        .map_err(|e| ClientError::Port(format!("goal client: {e:?}")))?;
    let pending = client
        .send_copy(req)
        .map_err(|e| ClientError::Port(format!("goal request: {e:?}")))?;
    let until = Instant::now() + timeout;
    let answer = loop {
        match pending.receive() {
            Ok(Some(r)) => break r.payload().decode()?,
            Ok(None) => {}
            Err(e) => return Err(ClientError::Port(format!("goal response: {e:?}"))),
        }
        if Instant::now() >= until {
            return Err(ClientError::NoAnswer {
                prefix: a.prefix.clone(),
                secs: a.timeout,
            });
        }
        if svc.node.wait(Duration::from_millis(1)).is_err() {
            return Err(ClientError::Interrupted);
        }
    };
    drop(pending);
    if answer.verdict != Verdict::Accepted {
        if a.json {
            println!(
                "{}",
                serde_json::json!({"verdict": answer.verdict, "detail": answer.detail})
            );
        }
        eprintln!(
            "pace goal: rejected ({}): {}",
            answer.verdict, answer.detail
        );
        return Ok(ExitCode::from(EXIT_REJECTED));
    }
    let (Some(results), Some(status)) = (results, status) else {
        if a.json {
            println!(
                "{}",
                serde_json::json!({"verdict": answer.verdict, "goal_id": answer.goal_id,
                                   "ahead": answer.ahead, "pid": answer.pid})
            );
        } else {
            println!(
                "accepted goal {} ({} ahead of it)",
                answer.goal_id, answer.ahead
            );
        }
        return Ok(ExitCode::SUCCESS);
    };
    if !a.json {
        eprintln!(
            "pace goal: accepted goal {} ({} ahead of it); waiting for its result",
            answer.goal_id, answer.ahead
        );
    }
    let mut last_beat = Instant::now();
    let mut alive = liveness(0.2);
    let result = loop {
        while let Ok(Some(s)) = status.receive() {
            last_beat = Instant::now();
            if let Ok(st) = s.payload().decode() {
                alive = liveness(st.period_s);
            }
        }
        let mut found = None;
        while let Ok(Some(r)) = results.receive() {
            if r.payload().goal_id == answer.goal_id {
                found = Some(r.payload().decode()?);
            }
        }
        if let Some(r) = found {
            break r;
        }
        if last_beat.elapsed() > alive {
            return Err(ClientError::Gone {
                prefix: a.prefix.clone(),
                secs: last_beat.elapsed().as_secs_f64(),
            });
        }
        if svc.node.wait(Duration::from_millis(2)).is_err() {
            return Err(ClientError::Interrupted);
        }
    };
    Ok(print_result(&result, a.json))
}

fn print_result(r: &GoalResult, json: bool) -> ExitCode {
    let mut v: serde_json::Value = if r.summary.is_empty() {
        serde_json::json!({})
    } else {
        serde_json::from_str(&r.summary).unwrap_or_else(|_| serde_json::json!({}))
    };
    if let Some(o) = v.as_object_mut() {
        o.insert("goal_id".into(), r.goal_id.into());
        o.insert("outcome".into(), r.outcome.as_str().into());
        o.insert("trace".into(), r.trace.clone().into());
        if r.summary.is_empty() {
            o.insert("detail".into(), r.detail.clone().into());
        }
    }
    if r.records_omitted > 0 {
        eprintln!(
            "pace goal: {} step records did not fit the result message; the trace {} has them",
            r.records_omitted, r.trace
        );
    }
    if json {
        println!("{v}");
    } else {
        println!("goal                {}", r.goal_id);
        println!("outcome             {}", r.outcome);
        if let Some(end) = r.end {
            println!("end                 {end} ({} steps)", r.steps);
        }
        if !r.detail.is_empty() {
            println!("detail              {}", r.detail);
        }
        for (k, label) in [
            ("instance", "instance"),
            ("method", "method"),
            ("pipeline_measured_s", "pipeline measured"),
            ("hiding_rate", "hiding rate"),
            ("gap_misses", "gap misses"),
            ("prefix", "services"),
        ] {
            if let Some(x) = v.get(k) {
                println!("{label:<19} {x}");
            }
        }
        println!("trace               {}", r.trace);
    }
    match r.outcome {
        Outcome::Succeeded => ExitCode::SUCCESS,
        Outcome::Failed => ExitCode::from(crate::cli::run::EXIT_FAILED_EPISODE),
        Outcome::CouldNotRun | Outcome::Cancelled => ExitCode::from(EXIT_NOT_RUN),
    }
}

/// Print the supervisor's status (state, running goal and step, queue, counters).
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The supervisor's service prefix.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
    /// Print the status as one JSON object (one per line with --watch).
    #[arg(long)]
    pub json: bool,
    /// Keep printing every status published (until Ctrl-C or the supervisor stops).
    #[arg(long)]
    pub watch: bool,
    /// Seconds to wait for a status message.
    #[arg(long, default_value_t = 2.0)]
    pub timeout: f64,
}

/// Runs `pace status`.
pub fn status(a: StatusArgs) -> ExitCode {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    match watch_status(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pace status: {e}");
            e.code()
        }
    }
}

fn watch_status(a: &StatusArgs) -> Result<(), ClientError> {
    let timeout = seconds("--timeout", a.timeout)?;
    let svc = Services::open(&a.prefix, &format!("pace-status-{}", std::process::id()))?;
    let sub = svc.status_sub()?;
    let mut last = Instant::now();
    let mut alive = timeout;
    let mut seen = false;
    loop {
        let mut newest = None;
        while let Ok(Some(s)) = sub.receive() {
            newest = Some(*s.payload());
        }
        if let Some(m) = newest {
            let s = m.decode()?;
            seen = true;
            last = Instant::now();
            alive = timeout.max(liveness(s.period_s));
            let age_s = MonotonicClock.now().0.saturating_sub(m.sent_ns) as f64 / 1e9;
            print_status(&s, a.json, age_s);
            if !a.watch {
                return Ok(());
            }
        }
        if last.elapsed() > alive {
            return Err(if seen {
                ClientError::Gone {
                    prefix: a.prefix.clone(),
                    secs: last.elapsed().as_secs_f64(),
                }
            } else {
                ClientError::NoAnswer {
                    prefix: a.prefix.clone(),
                    secs: a.timeout,
                }
            });
        }
        if svc.node.wait(Duration::from_millis(5)).is_err() {
            return Err(ClientError::Interrupted);
        }
    }
}

fn print_status(s: &Status, json: bool, age_s: f64) {
    if json {
        let mut v = serde_json::to_value(s).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("age_s".into(), age_s.into());
        }
        println!("{v}");
        return;
    }
    println!(
        "supervisor          pid {}, up {:.1} s, {} (status {:.0} ms old)",
        s.pid,
        s.uptime_s,
        s.state,
        age_s * 1e3
    );
    if s.goal_id != 0 {
        println!(
            "goal                {}: {} ({}), step {}",
            s.goal_id, s.task, s.method, s.step
        );
        println!(
            "episode services    {} (pace monitor --prefix {})",
            s.episode_prefix, s.episode_prefix
        );
    }
    println!("queue               {} / {}", s.queue_len, s.queue_capacity);
    println!(
        "goals               {} done, {} failed, {} rejected",
        s.done, s.failed, s.rejected
    );
    if !s.detail.is_empty() {
        println!("detail              {}", s.detail);
    }
}
