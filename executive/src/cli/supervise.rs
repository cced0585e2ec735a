//! `pace supervise` (the long-running supervisor), `pace goal` (submit a goal, wait for
//! its result) and `pace status` (read the supervisor's status). Protocol:
//! `executive/SUPERVISOR.md`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Args;
use pace_drivers::time::{Clock, MonotonicClock};

use crate::supervise::client::{Client, ClientError, liveness};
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
    /// Serve Prometheus metrics on this loopback address (`GET /metrics`; port 0 picks
    /// one, printed at start). Overrides the configuration's `metrics`.
    #[arg(long, value_name = "127.0.0.1:PORT")]
    pub metrics: Option<std::net::SocketAddr>,
}

/// Runs `pace supervise`.
pub fn supervise(a: SuperviseArgs) -> ExitCode {
    let cfg = match &a.config {
        Some(p) => SuperviseConfig::load(p),
        None => Ok(SuperviseConfig::default()),
    };
    let cfg = cfg.and_then(|mut c| {
        if a.metrics.is_some() {
            c.metrics = a.metrics;
            c.validate()?;
        }
        Ok(c)
    });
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
    if let Some(addr) = sup.metrics_addr() {
        eprintln!("pace supervise: metrics on http://{addr}/metrics");
    }
    // The readiness line (tests and scripts wait for it): goals are taken from here on.
    eprintln!(
        "pace supervise: serving goals on {} (traces in {}; stale iceoryx2 resources of {} dead nodes removed)",
        a.prefix,
        sup.run_dir().display(),
        sup.dead_nodes_removed()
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
enum CliError {
    #[error(transparent)]
    Client(#[from] ClientError),
    #[error("{0}")]
    Usage(String),
}

impl From<ServiceError> for CliError {
    fn from(e: ServiceError) -> Self {
        CliError::Client(e.into())
    }
}

impl From<crate::supervise::proto::DecodeError> for CliError {
    fn from(e: crate::supervise::proto::DecodeError) -> Self {
        CliError::Client(e.into())
    }
}

impl CliError {
    fn code(&self) -> ExitCode {
        match self {
            CliError::Client(
                ClientError::Services(ServiceError::NoSupervisor { .. })
                | ClientError::NoAnswer { .. }
                | ClientError::Gone { .. },
            ) => ExitCode::from(EXIT_NO_SUPERVISOR),
            CliError::Client(ClientError::Interrupted) => {
                ExitCode::from(crate::cli::run::EXIT_INTERRUPTED)
            }
            _ => ExitCode::FAILURE,
        }
    }
}

fn seconds(what: &str, s: f64) -> Result<Duration, CliError> {
    if s.is_finite() && s > 0.0 && s < 1e9 {
        Ok(Duration::from_secs_f64(s))
    } else {
        Err(CliError::Usage(format!("{what} must be > 0, not {s}")))
    }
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

fn submit(a: &GoalArgs) -> Result<ExitCode, CliError> {
    let timeout = seconds("--timeout", a.timeout)?;
    let pid = std::process::id();
    let goal = Goal {
        task: a.task.clone(),
        seed: a.seed,
        method: a.method.clone(),
        dataset: a.dataset.clone(),
        client_ref: u64::from(pid),
    };
    // Refused before any service is opened: a text that does not fit is a usage error.
    GoalRequest::encode(&goal).map_err(|e| CliError::Usage(e.to_string()))?;
    // Subscribed to results before the submission, so the result cannot pass unseen.
    let mut client = Client::open(&a.prefix, &format!("pace-goal-{pid}"))?;
    let answer = client.submit(&goal, timeout)?;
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
    if !a.wait {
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
    }
    if !a.json {
        eprintln!(
            "pace goal: accepted goal {} ({} ahead of it); waiting for its result",
            answer.goal_id, answer.ahead
        );
    }
    let result = client.wait_result(answer.goal_id, Duration::from_millis(2), || false)?;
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

fn watch_status(a: &StatusArgs) -> Result<(), CliError> {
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
            return Err(CliError::Client(if seen {
                ClientError::Gone {
                    prefix: a.prefix.clone(),
                    secs: last.elapsed().as_secs_f64(),
                }
            } else {
                ClientError::NoAnswer {
                    prefix: a.prefix.clone(),
                    secs: a.timeout,
                }
            }));
        }
        if svc.node.wait(Duration::from_millis(5)).is_err() {
            return Err(ClientError::Interrupted.into());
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
